"""The paper's cell on vcan0 with generated C controllers, verified with the Python controllers.

Why: a generated controller is only interchangeable with the designed one if, on a real kernel CAN
stack, it makes the run the Python controller would have made. One run here (module fixture):
`plcnet codegen` and `make` for the quick copy of the cell, `plcnet emulate` recording the bus,
then every controller (CV1, R, MC, CV2, system) as its own C process on vcan0 writing its
transcript, until WORKPIECES workpieces are out (after the first, the operator's reset: SIGUSR1 to
the system controller); SIGTERM stops the controllers, then the emulator.
`plcnet replay BUS --verify --transcript NODE=FILE ...` must pass: every step of every transcript
re-executed by the Python controller gives the same outputs, and every frame sent and read is the
bus record's (plcnet.runtime.replay_transcript). Two workpieces, not ten: the guest is one slow
CPU, and this run (build, start-up, run, verify) must stay within about a minute in CI;
`PLCNET_C_WORKPIECES=10` runs the issue's ten by hand.
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest
from vcancell import LAST_GLOBAL, MACHINES, BusWatch, Daemon, plcnet_emulate, quick_cell, wait_for

from plcnet.cli import main

WORKPIECES = int(os.environ.get("PLCNET_C_WORKPIECES", "2"))
CONTROLLERS = (*MACHINES, "system")
STARTUP_S = 120.0  # the emulator is a Python process: 5-40 s to start in the guest
RUN_S = 45.0 * WORKPIECES
QUIET_S = 1.0
STOP_S = 10.0


@dataclass
class CRun:
    folder: Path
    bus: Path
    transcripts: dict[str, Path]
    codes: dict[str, int]
    errors: dict[str, str]
    fired: list[int]
    emulate: Daemon

    def arguments(self, transcripts: dict[str, Path] | None = None) -> list[str]:
        given = self.transcripts if transcripts is None else transcripts
        return ["replay", str(self.bus), "--verify",
                *(f"--transcript={node}={path}" for node, path in given.items())]


def build(cell: Path, folder: Path) -> Path:
    out = folder / "gen"
    assert main(["codegen", str(cell), "-o", str(out)]) == 0
    make = shutil.which("make")
    assert make is not None, "make is needed to build the generated controllers"
    done = subprocess.run([make, "-s", "-C", str(out)], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    return out


@pytest.fixture(scope="module")
def c_run(tmp_path_factory: pytest.TempPathFactory) -> CRun:
    folder = tmp_path_factory.mktemp("ccell")
    cell, dbc = quick_cell(folder)
    programs = build(cell, folder)
    watch = BusWatch(dbc)
    emulate = plcnet_emulate(cell, folder)
    nodes: dict[str, subprocess.Popen[bytes]] = {}
    transcripts = {node: folder / f"{node}.transcript" for node in CONTROLLERS}
    codes: dict[str, int] = {}
    try:
        wait_for(lambda: all(watch.seen(f"{m}_Status") for m in MACHINES), STARTUP_S,
                 "the emulated machines' Status", [emulate])
        emulate.promote()
        for node in CONTROLLERS:
            with open(folder / f"{node}.err", "wb") as err:
                nodes[node] = subprocess.Popen(
                    [str(programs / node), "--channel", "vcan0", "--transcript", str(transcripts[node])],
                    stdout=subprocess.DEVNULL, stderr=err, stdin=subprocess.DEVNULL)
        wait_for(lambda: len(watch.fired(LAST_GLOBAL)) >= 1, RUN_S, "the first workpiece out", [emulate])
        nodes["system"].send_signal(signal.SIGUSR1)  # the operator's reset, with nothing held
        wait_for(lambda: len(watch.fired(LAST_GLOBAL)) >= WORKPIECES, RUN_S, f"{WORKPIECES} workpieces out",
                 [emulate])
        for group in (["system"], list(MACHINES)):
            for node in group:
                nodes[node].send_signal(signal.SIGTERM)
            for node in group:
                codes[node] = nodes[node].wait(timeout=STOP_S)
        wait_for(lambda: watch.quiet_for(QUIET_S), RUN_S, "the machines to come to rest", [emulate])
        emulate.signal(signal.SIGTERM)
        codes["emulate"] = emulate.wait()
        fired = watch.fired(LAST_GLOBAL)
    finally:
        for process in nodes.values():
            if process.poll() is None:
                process.kill()
                process.wait()
        emulate.kill()
        watch.close()
    errors = {node: (folder / f"{node}.err").read_text(errors="replace") for node in CONTROLLERS}
    return CRun(folder, folder / "emulate.mcap", transcripts, codes, errors, fired, emulate)


def test_every_c_controller_ran_its_part_and_stopped_cleanly_on_sigterm(c_run: CRun) -> None:
    assert len(c_run.fired) >= WORKPIECES
    assert c_run.codes == dict.fromkeys([*CONTROLLERS, "emulate"], 0), (c_run.codes, c_run.errors)
    for node in CONTROLLERS:
        assert f"{node}: stopped after" in c_run.errors[node] and " 0 sends failed" in c_run.errors[node], \
            c_run.errors[node]
        lines = c_run.transcripts[node].read_text().splitlines()
        assert lines[0].startswith(f"plcnet-transcript 1 {node} monotonic=") and "realtime=" in lines[0]
        assert lines[-1].startswith("# stopped"), lines[-1]
        resets = [line for line in lines if line.startswith("< scan ") and " reset" in line]
        assert len(resets) == (1 if node == "system" else 0), resets


def test_the_run_verifies_with_the_python_controllers(
    c_run: CRun, capsys: pytest.CaptureFixture[str]
) -> None:
    code = main(c_run.arguments())
    out, err = capsys.readouterr()
    assert code == 0, err
    print(out, file=sys.stderr)  # the figures, for the log
    lines = out.splitlines()
    assert len(lines) == len(CONTROLLERS) + 1, out
    for node, line in zip(CONTROLLERS, lines, strict=False):
        assert line.startswith(f"{node} (") and "outputs identical" in line and "in order" in line, line
    assert lines[-1].startswith("one clock:"), lines[-1]
    assert sum(int(line.split(" outputs identical (")[1].split(" ")[0]) for line in lines[:-1]) > 0


def test_a_frame_the_c_controller_did_not_send_is_caught(
    c_run: CRun, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """One byte of one frame R sent changed in its transcript: the re-execution disagrees."""
    lines = c_run.transcripts["R"].read_text().splitlines(keepends=True)
    index = next(i for i, line in enumerate(lines) if line.startswith("> (") and "can0 303#" in line)
    line = lines[index].rstrip("\n")
    lines[index] = line[:-1] + ("0" if line[-1] != "0" else "1") + "\n"
    altered = tmp_path / "R.transcript"
    altered.write_text("".join(lines))
    assert main(c_run.arguments({"R": altered})) == 1
    err = capsys.readouterr().err
    assert f"divergence: R {altered}: line {index + 1}" in err and "the Python controller says" in err, err
