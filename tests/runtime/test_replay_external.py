"""`plcnet replay --verify --external NODE=PROGRAM`: a recording re-executed by other programs
over the lockstep protocol, compared as the replay compares its own controllers.

Why: a controller that is not plcnet's Python (a generated C controller) is trusted only as far as
a recording proves it, so the reference program (plcnet's own controller behind the protocol) must
pass every controller of every cell, faults included (lost, doubled and corrupted frames, a
controller that falls silent, the hold and the operator's reset), which proves the protocol
carries everything the comparison needs; one altered output must fail where it happened; and a
program that breaks the protocol must be a one-line error naming it, never a traceback or a hang.

Each recording is made once (simulated clock, one or two workpieces) and replayed with every
controller external at once, each its own program.
"""

from __future__ import annotations

import re
import sys
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from plcnet.cli import main
from plcnet.control.lockstep import format_time
from plcnet.control.observer import NullObserver
from plcnet.errors import InputError
from plcnet.rulebook import load
from plcnet.runtime.lockstep import on_grid
from plcnet.runtime.plan import plan_for_design
from plcnet.runtime.replay_external import ExternalController
from plcnet.testing.recorded import LOSSY_FIRMWARE, record_faults_hold_and_reset
from plcnet.trace.reader import TraceReader
from plcnet.trace.records import CanRejected, CellEvent, ControlInputs
from plcnet.trace.replay import RecordedRun

ROOT = Path(__file__).resolve().parents[2]
CELLS = ROOT / "cells"
PAPER = CELLS / "robot_cell.yaml"
LINE = re.compile(r"plcnet replay: (?P<file>\S+): divergence at t=(?P<t>[0-9.]+) s (?P<node>\S+) "
                  r"(?P<topic>/\S+): expected (?P<expected>.+), found (?P<found>.+)")


def reference(cell: Path, node: str) -> str:
    return f"{sys.executable} -m plcnet.runtime.lockstep {cell} {node}"


def every_external(path: Path, cell: Path) -> list[str]:
    return [f"--external={node}={reference(cell, node)}" for node in RecordedRun(path).nodes]


@pytest.fixture(scope="module")
def faulty(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The paper's cell with MC's firmware losing, doubling and corrupting frames; CV2's controller
    falls silent 3 s after the start (the cell holds) and runs again a second later, and the
    operator resets the cell half a second after that."""
    path = tmp_path_factory.mktemp("external") / "faulty.mcap"
    return record_faults_hold_and_reset(PAPER, path, firmware_faults={"MC": LOSSY_FIRMWARE}, silent="CV2")


def _recorded(tmp_path_factory: pytest.TempPathFactory, cell: Path) -> Path:
    path = tmp_path_factory.mktemp("external") / f"{cell.stem}.mcap"
    assert main(["run", str(cell), "--clock", "sim", "--workpieces", "1", "--record", str(path),
                 "--quiet"]) == 0
    return path


def test_the_reference_program_verifies_every_controller_of_a_run_with_faults(
    faulty: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    reader = TraceReader(faulty)
    reasons = {r.reason for r in reader.records(CanRejected)}
    assert {"bad_crc", "repeated_counter"} <= reasons  # corrupted and doubled frames, rejected
    kinds = [(e.kind.value, e.node) for e in reader.records(CellEvent)]
    for seen in [("crash", "CV2"), ("hold", "system"), ("recover", "CV2"), ("resume", "system")]:
        assert seen in kinds
    assert any(r.stale for r in reader.records(ControlInputs))  # dropped unread at the resume
    capsys.readouterr()
    assert main(["replay", "--verify", str(faulty), *every_external(faulty, PAPER)]) == 0
    out = capsys.readouterr().out.splitlines()
    assert re.search(r"[1-9][0-9]* rejections recomputed", out[0]), out[0]
    assert out[-1].endswith("match the recording")
    assert "(system, CV1, R, MC, CV2 by external programs)" in out[-1]


def test_the_reference_program_verifies_every_controller_of_another_cell(
    tmp_path_factory: pytest.TempPathFactory, capsys: pytest.CaptureFixture[str]
) -> None:
    cell = "two_robot_cell.yaml"  # two robots in one hop; the C programs take the third cell too
    path = _recorded(tmp_path_factory, CELLS / cell)
    nodes = RecordedRun(path).nodes
    assert len(nodes) >= 6
    capsys.readouterr()
    assert main(["replay", "--verify", str(path), *every_external(path, CELLS / cell)]) == 0
    last = capsys.readouterr().out.splitlines()[-1]
    assert last.endswith("match the recording") and f"({', '.join(nodes)} by external programs)" in last
    assert re.search(r" [1-9][0-9]* firings", last)


# -- programs that do not do what the controller did -------------------------------------------

ALTERING = """\
import sys
from plcnet.runtime import lockstep

MODE, WHICH = sys.argv[1], int(sys.argv[2])


class Altering:
    '''stdout with the WHICH-th frame line's last bit flipped, or the WHICH-th firing left out.'''

    def __init__(self, out):
        self.out, self.seen = out, 0

    def write(self, text):
        kind = "(" if MODE == "frame" else "fire "
        if text.startswith(kind):
            self.seen += 1
            if self.seen == WHICH:
                if MODE == "firing":
                    return len(text)
                head, data = text.rstrip("\\n").split("#")
                data = data[:-1] + format(int(data[-1], 16) ^ 1, "X")
                text = head + "#" + data + "\\n"
        return self.out.write(text)

    def flush(self):
        self.out.flush()


sys.stdout = Altering(sys.stdout)
sys.exit(lockstep.main(sys.argv[3:]))
"""


@pytest.mark.parametrize(("mode", "which"), [("frame", 7), ("firing", 2)])
def test_one_altered_output_is_a_divergence_there(
    mode: str, which: int, faulty: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    wrapper = tmp_path / "altering.py"
    wrapper.write_text(ALTERING, encoding="utf-8")
    program = f"{sys.executable} {wrapper} {mode} {which} {PAPER} R"
    capsys.readouterr()
    assert main(["replay", "--verify", str(faulty), "--external", f"R={program}"]) == 1
    said = capsys.readouterr()
    errors = said.err.splitlines()
    assert len(errors) == 1, said.err
    match = LINE.fullmatch(errors[0])
    assert match is not None, errors[0]
    assert match["node"] == "R" and match["file"] == str(faulty)
    if mode == "frame":
        assert match["topic"] == "/can/frames"
        assert match["expected"] != match["found"]
    assert said.out.splitlines()[-1].endswith("before it")


BROKEN = {
    "garbage": "print('plcnet-lockstep 1 R', flush=True)\n"
               "for line in sys.stdin:\n    print('hello', flush=True)\n",
    "early exit": "print('plcnet-lockstep 1 R', flush=True)\nsys.stdin.readline()\n"
                  "print('.', flush=True)\nsys.stdin.readline()\nsys.exit(0)\n",
    "wrong handshake": "print('plcnet-lockstep 1 MC', flush=True)\nfor line in sys.stdin:\n"
                       "    print('.', flush=True)\n",
    "error line": "print('plcnet-lockstep 1 R', flush=True)\nsys.stdin.readline()\n"
                  "print('.', flush=True)\nsys.stdin.readline()\nprint('error out of memory', flush=True)\n"
                  "sys.exit(1)\n",
}
SAID = {
    "garbage": "answering 'start 0.000000000': 'hello' is not an output",
    "early exit": r"answering '.*': it exited \(status 0\)",
    "wrong handshake": "in its first line: the handshake names controller 'MC', not 'R'",
    "error line": "answering '.*': error out of memory",
}


@pytest.mark.parametrize("kind", sorted(BROKEN))
def test_a_program_that_breaks_the_protocol_is_bad_input_in_one_line(
    kind: str, faulty: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    script = tmp_path / "broken.py"
    script.write_text("import sys\n" + BROKEN[kind], encoding="utf-8")
    program = f"{sys.executable} {script}"
    capsys.readouterr()
    assert main(["replay", "--verify", str(faulty), "--external", f"R={program}"]) == 2
    said = capsys.readouterr()
    errors = said.err.splitlines()
    assert len(errors) == 1, said.err
    assert errors[0].startswith(f"plcnet replay: external controller R ({program}) ")
    assert re.search(SAID[kind], errors[0]), errors[0]


def test_a_program_that_does_not_answer_is_an_error_after_the_line_timeout(tmp_path: Path) -> None:
    script = tmp_path / "silent.py"
    script.write_text("import sys, time\nprint('plcnet-lockstep 1 CV1', flush=True)\n"
                      "sys.stdin.readline()\nprint('.', flush=True)\ntime.sleep(60)\n", encoding="utf-8")
    loaded = load(PAPER)
    plan = plan_for_design(loaded.design)
    controller = ExternalController(plan, "CV1", loaded.database, NullObserver(),
                                    program=f"{sys.executable} {script}", line_timeout_s=0.3)
    try:
        with pytest.raises(InputError, match=r"answering 'scan 0.010000000': no answer within 0.3 s"):
            controller.scan(0.01)
    finally:
        controller.close()
    assert controller._process.returncode is not None  # ended, not left behind


# -- what external controllers do not verify -------------------------------------------------

def test_the_node_must_be_a_controller_of_the_recording(
    faulty: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    for spec, said in ((f"R1={reference(PAPER, 'R')}", "--external R1: not a controller of the recording"),
                       ("R", "--external 'R': not NODE=PROGRAM"),
                       (f"R={reference(PAPER, 'R')}", "--external R: given twice")):
        capsys.readouterr()
        twice = ["--external", spec] if said.endswith("twice") else []
        assert main(["replay", "--verify", str(faulty), "--external", spec, *twice]) == 2
        errors = capsys.readouterr().err.splitlines()
        assert len(errors) == 1 and said in errors[0], errors


def test_a_part_of_a_rotated_recording_is_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "rotated.mcap"
    assert main(["run", str(PAPER), "--clock", "sim", "--duration", "2", "--record", str(path),
                 "--record-rotate", "1s", "--quiet"]) == 0
    parts = sorted(tmp_path.glob("rotated*.mcap"))
    assert len(parts) >= 2
    later = max(parts, key=lambda p: int(RecordedRun(p).metadata["part"]))
    capsys.readouterr()
    assert main(["replay", "--verify", str(later), "--external", f"R={reference(PAPER, 'R')}"]) == 2
    errors = capsys.readouterr().err.splitlines()
    assert len(errors) == 1 and "external controllers verify whole recordings" in errors[0], errors
    assert main(["replay", "--verify", *map(str, parts), "--external", f"R={reference(PAPER, 'R')}"]) == 2
    errors = capsys.readouterr().err.splitlines()
    assert len(errors) == 1 and "not the parts of a rotated one" in errors[0], errors


@settings(max_examples=200, deadline=None)
@given(st.integers(min_value=0, max_value=10**11), st.sampled_from([0.002, 0.01, 0.02, 0.05, 0.1]),
       st.integers(min_value=0, max_value=10**6))
def test_a_deadline_written_with_nine_decimals_is_read_back_as_the_schedulers_float(
    origin_ns: int, period: float, k: int
) -> None:
    origin = origin_ns / 1e9
    deadline = origin + k * period  # as the scheduler computes it
    written = float(format_time(deadline))
    assert on_grid(written, origin, period) == deadline
    off = deadline + 1e-6  # not a deadline: left as it is
    assert on_grid(float(format_time(off)), origin, period) == float(format_time(off))
