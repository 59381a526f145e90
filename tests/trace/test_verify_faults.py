"""`plcnet replay --verify` of runs where something went wrong: a watchdog trip, a crashed
controller that resumes, a changed scan timing.

Why: the recording is what an engineer looks at after a fault, so a run that tripped its watchdog
or lost a controller must replay to the same fault and the same hold, part by part of a rotated
recording and across the parts (a hold, or a silent controller, at a snapshot); and a scan timing
that is not what the controller saw must not pass.
"""

from __future__ import annotations

import json
import re
from collections.abc import Callable
from pathlib import Path

import pytest
from rotated_runs import CELL, fast_cell, record_rotated, stall

from plcnet.cli import main
from plcnet.clock import Task
from plcnet.control.node import ControllerNode
from plcnet.runtime.cellrun import CellRun
from plcnet.runtime.launch import Recording
from plcnet.runtime.replay import verify_recording
from plcnet.testing.tamper import tamper
from plcnet.trace.reader import TraceReader
from plcnet.trace.records import CellEvent, ControlInputs, Snapshot

LINE = re.compile(r"divergence at t=(?P<t>[0-9.]+) s (?P<node>\S+) (?P<topic>/\S+): expected ")
STALL_S = 0.8  # the scheduler blocked this long: over every node's watchdog (0.5 s for 10 ms scans)


def _watchdog(run: CellRun) -> float:
    limits = {node.watchdog_s for node in run.controllers.values()}
    assert max(limits) < STALL_S
    return max(limits)


@pytest.fixture(scope="module")
def tripped(tmp_path_factory: pytest.TempPathFactory) -> list[Path]:
    """The fast cell on the real clock, a new part every second; 1.2 s after the start the host
    freezes for 0.8 s (every scan due meanwhile starts late beyond the watchdog) and 1.2 s later
    the operator resets the cell."""
    folder = tmp_path_factory.mktemp("watchdog")
    cell = fast_cell(folder)

    def faults(run: CellRun, _recording: Recording) -> None:
        _watchdog(run)
        now = run.scheduler.now()
        stall(run, now + 1.2, STALL_S)
        run.scheduler.at(now + 2.4, run.reset, "test.reset")

    return record_rotated(cell, folder / "run.mcap", "real", "1s", 3.6, faults)


def _late_scans(part: Path) -> list[ControlInputs]:
    return [r for r in TraceReader(part).records(ControlInputs) if r.lateness > STALL_S * 0.9]


def _tripped_part(parts: list[Path]) -> Path:
    found = [part for part in parts if _late_scans(part)]
    assert len(found) == 1, found
    return found[0]


def test_a_watchdog_trip_verifies_and_shows_the_hold(
    tripped: list[Path], capsys: pytest.CaptureFixture[str]
) -> None:
    assert len(tripped) >= 3
    part = _tripped_part(tripped)
    every = {"system", "CV1", "R", "MC", "CV2"}
    assert {r.node for r in _late_scans(part)} == every  # every scan task started late
    assert main(["replay", "--verify", str(part)]) == 0
    capsys.readouterr()
    assert main(["trace", str(part), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    late = re.compile(r"scan started [0-9.]+ ms late")
    tripped_nodes = {f["node"] for f in summary["faults"] if late.fullmatch(f["text"])}
    assert tripped_nodes == every
    assert any("fault scan_overrun" in h["text"] for h in summary["holds"])
    report = verify_recording(part)
    assert report.ok and report.counts["system"].heartbeats > 0


def test_a_rotated_recording_with_a_watchdog_trip_verifies_as_a_chain(
    tripped: list[Path], capsys: pytest.CaptureFixture[str]
) -> None:
    for part in tripped:
        assert main(["replay", "--verify", str(part)]) == 0, capsys.readouterr().err
    capsys.readouterr()
    assert main(["replay", "--verify", str(tripped[0].parent)]) == 0
    assert capsys.readouterr().out.splitlines()[-1].startswith(f"chain of {len(tripped)} file(s)")


def _one_divergence(path: Path, capsys: pytest.CaptureFixture[str]) -> re.Match[str]:
    capsys.readouterr()
    assert main(["replay", "--verify", str(path)]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    found = LINE.search(err[0])
    assert found is not None, err[0]
    return found


def test_a_lateness_changed_to_under_the_watchdog_is_caught(
    tripped: list[Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """The scan that tripped R's watchdog, on record as if it had started in time to run: the
    replay does not trip, and the fault the recording holds is not what it finds."""
    part = _tripped_part(tripped)
    target = tmp_path / "tampered.mcap"
    done = tamper(part, target, "/control/inputs", lambda m: {**m, "lateness": 0.3},
                  where=lambda m: m["node"] == "R" and m.get("lateness", 0) > STALL_S * 0.9)
    found = _one_divergence(target, capsys)
    assert found["node"] == "R" and found["t"] == f"{done.time_ns / 1e9:.6f}"


def test_a_worst_lateness_changed_is_caught(
    tripped: list[Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A scan's lateness on record (a new maximum: what R's heartbeat reports) made larger: the
    replay's heartbeat says another worst lateness than the recorded one, or the later lateness on
    record is no new maximum any more."""
    part = tripped[0]
    target = tmp_path / "tampered.mcap"
    done = tamper(part, target, "/control/inputs", lambda m: {**m, "lateness": m["lateness"] + 0.2},
                  where=lambda m: m["node"] == "R" and m.get("lateness", 0) > 0)
    found = _one_divergence(target, capsys)
    assert found["node"] == "R" and float(found["t"]) >= done.time_ns / 1e9 - 1e-6


def test_a_lateness_where_none_mattered_is_caught(
    tripped: list[Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A lateness put on a scan that was on record for its frames only: no controller records
    a lateness that is neither a new maximum nor over the watchdog."""
    part = tripped[0]
    target = tmp_path / "tampered.mcap"
    done = tamper(part, target, "/control/inputs", lambda m: {**m, "lateness": 1e-9},
                  where=lambda m: m["node"] == "MC" and "lateness" not in m and m["frames"], nth=10)
    found = _one_divergence(target, capsys)
    assert found["node"] == "MC" and found["topic"] == "/control/inputs"
    assert found["t"] == f"{done.time_ns / 1e9:.6f}"


# -- a controller that crashes and resumes ----------------------------------------------------


def _crash_and_resume(machine: str, crash_after: float, down_after_rotation: float
                      ) -> Callable[[CellRun, Recording], None]:
    """`machine`'s controller falls silent `crash_after` s after the start, and runs again
    `down_after_rotation` s after the next part began (so a part begins while it is silent); the
    operator resets the cell a little later."""

    def faults(run: CellRun, recording: Recording) -> None:
        node: ControllerNode = run.machine(machine)
        run.scheduler.after(crash_after, node.crash, "test.crash")
        parts = len(recording.paths)
        poll: list[Task] = []

        def resume_after_a_rotation() -> None:
            if node.suspended and len(recording.paths) > parts:
                poll[0].cancel()
                run.scheduler.after(down_after_rotation, node.resume, "test.resume")
                run.scheduler.after(down_after_rotation * 1.1, run.reset, "test.reset")

        poll.append(run.scheduler.every(crash_after / 20, resume_after_a_rotation, "test.poll"))

    return faults


@pytest.mark.parametrize("clock", ["sim", "real"])
def test_a_crash_and_resume_across_a_rotation_verifies(
    clock: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """R falls silent, the cell holds, a new part begins while R is down, R runs again, the
    operator resets: each part and the chain verify, the silence is in the snapshot."""
    scale = 1.0 if clock == "sim" else 0.2
    cell = CELL if clock == "sim" else fast_cell(tmp_path)
    # The system controller takes a reset 4 heartbeats after the operator gave it: time enough.
    parts = record_rotated(cell, tmp_path / "run.mcap", clock, f"{3 * scale:g}s", 10 * scale + 1.0,
                           _crash_and_resume("R", 2.5 * scale, 1.5 * scale))
    events = [e for part in parts for e in TraceReader(part).records(CellEvent)]
    crash = [e.time_ns for e in events if (e.kind.value, e.node) == ("crash", "R")]
    recover = [e.time_ns for e in events if (e.kind.value, e.node) == ("recover", "R")]
    assert len(crash) == 1 and len(recover) == 1
    silent = [e for e in events if e.kind.value == "hold" and e.text.startswith("R silent")]
    assert silent and crash[0] < silent[0].time_ns < recover[0]  # the cell held for it
    after = [e.kind.value for e in events if e.time_ns >= recover[0] and e.node == "system"]
    assert "back" in after and "resume" in after[after.index("back"):]  # R back, the reset taken
    snapshots = [s for part in parts for s in TraceReader(part).records(Snapshot)]
    down = [s for s in snapshots if crash[0] < s.time_ns < recover[0]]
    assert down and all(s.live["R"]["suspended"] for s in down)  # a part began while R was silent
    stale = 0
    for part in parts:
        report = verify_recording(part)
        assert report.ok, report.lines()
        stale += report.views.stale
    assert stale > 0  # what arrived while R was down was drained unread as it resumed
    capsys.readouterr()
    assert main(["replay", "--verify", *map(str, parts)]) == 0
    assert capsys.readouterr().out.splitlines()[-1].startswith(f"chain of {len(parts)} file(s)")
