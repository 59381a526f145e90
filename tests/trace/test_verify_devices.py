"""`replay --verify` re-executes the emulated devices with the fault plans they ran with.

A test's fault plan overrides the cell file's; the recording keeps the plans as they ran (metadata
`emulation`), so the replayed robot duplicates and holds back the very frames the run's did, from
the same random stream. Given the cell file's plans instead, the replay diverges on the robot's
frames no later than its first duplicated one.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest

from plcnet.cli import main
from plcnet.devices.emulator import EMULATION
from plcnet.devices.faults import FaultPlan, machine_faults
from plcnet.runtime import replay_devices
from plcnet.runtime.replay import ReplayContext
from plcnet.testing.hilcell import start_cell
from plcnet.trace.reader import TraceReader
from plcnet.trace.records import CanFrame
from plcnet.trace.replay import RecordedRun

CELL = Path(__file__).resolve().parents[2] / "cells" / "robot_cell.yaml"
FAULTS = {"R": {"duplicate": 0.3, "delay": {"p": 0.2, "s": 0.003}, "seed": 5}}
LINE = "divergence at t={:.6f} s R_DEV /can/frames: expected "


@pytest.fixture(scope="module")
def faulted(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, int]]:
    """One workpiece of the paper's cell with the robot's frames duplicated and delayed."""
    record = tmp_path_factory.mktemp("faulted") / "faulted.mcap"
    with start_cell(CELL, faults=FAULTS, record=record) as cell:
        assert cell.run_workpieces(1, timeout=120.0)
        injected = dict(cell.run.emulator.nodes["R"].frame_faults)  # type: ignore[union-attr]
    return record, injected


def test_the_plans_as_they_ran_are_on_record(faulted: tuple[Path, dict[str, int]]) -> None:
    record, injected = faulted
    assert injected.get("duplicated", 0) > 0 and injected.get("delayed", 0) > 0
    recipe = json.loads(RecordedRun(record).metadata[EMULATION])
    robot = FaultPlan.from_json(recipe["faults"]["R"])
    assert (robot.duplicate, robot.delay, robot.delay_s, robot.seed) == (0.3, 0.2, 0.003, 5)
    assert FaultPlan.from_json(recipe["faults"]["MC"]) == FaultPlan()


def test_the_devices_re_execute_their_faults(
    faulted: tuple[Path, dict[str, int]], capsys: pytest.CaptureFixture[str]
) -> None:
    capsys.readouterr()
    assert main(["replay", str(faulted[0]), "--verify"]) == 0
    out = capsys.readouterr().out
    assert "R_DEV" in out and "_DEV re-executed: " in out


def _first_duplicate_ns(record: Path) -> int:
    """The first time the robot sent one frame twice in a row (a duplicate the fault made)."""
    last: tuple[int, bytes] | None = None
    for frame in TraceReader(record).records(CanFrame):
        if frame.node != "R_DEV" or frame.direction != "tx":
            continue
        now = (frame.time_ns, frame.frame.data)
        if now == last:
            return frame.time_ns
        last = now
    raise AssertionError("no duplicated frame of the robot on record")


def test_the_cell_files_plans_instead_diverge_at_the_robots_frames(
    faulted: tuple[Path, dict[str, int]], monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    record = faulted[0]
    recorded = replay_devices.emulation

    def as_the_cell_file_says(context: ReplayContext) -> dict[str, Any] | None:
        recipe = recorded(context)
        assert recipe is not None
        machines = {m.name: m for m in context.cell.machines}
        recipe["faults"] = {name: machine_faults(context.cell, machines[name]) for name in recipe["faults"]}
        return recipe

    monkeypatch.setattr(replay_devices, "emulation", as_the_cell_file_says)
    capsys.readouterr()
    assert main(["replay", str(record), "--verify"]) == 1
    (err,) = capsys.readouterr().err.strip().splitlines()
    found = err.split("divergence at t=")[1].split(" s ")[0]
    assert LINE.format(float(found)) in err, err
    assert float(found) * 1e9 <= _first_duplicate_ns(record) + 1, err


def test_frames_of_one_instant_arbitrate_together_in_the_replay_too(tmp_path: Path) -> None:
    """Generated cell 312 (two robots, a timed wire): a command and two heartbeats are sent at one
    instant, and the command wins the wire. The replay puts each on its wire only up to the send,
    so the instant's frames meet at arbitration as in the run (the device then answers at the
    time on record, not a cycle later)."""
    from plcnet.testing.cells import generate_cell, write_cell

    cell = write_cell(generate_cell(312), tmp_path)
    record = tmp_path / "run.mcap"
    assert main(["run", str(cell), "--clock", "sim", "--workpieces", "2", "--record", str(record),
                 "--quiet"]) == 0
    assert main(["replay", str(record), "--verify"]) == 0


def test_a_stalled_command_and_the_reset_after_it_verify(tmp_path: Path) -> None:
    """The robot's second grip stalls, the cell holds, the operator resets: once the robot has
    done the reset the controller gives it the grip again (the reset's own done is not the grip's,
    so the net does not move on without it), the cell runs on with no other fault, and the replay
    re-executes it all."""
    record = tmp_path / "stall.mcap"
    with start_cell(CELL, faults={"R": {"stall": {"grip": 2}}}, record=record) as cell:
        cell.run_for(12)
        assert cell.holds(), "the stall did not hold the cell"
        out = cell.run.workpieces_out
        cell.reset()
        assert cell.run_workpieces(out + 2, timeout=60.0), "the cell did not run on after the reset"
        assert len(cell.faults()) == 1, cell.faults()
    assert main(["replay", str(record), "--verify"]) == 0
