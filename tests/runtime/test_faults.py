"""Faults on the paper's cell, simulated clock: a stall, a controller falling silent, lost,
repeated and damaged frames, a babbling node. The cell holds visibly or finishes; a global
transition never fires partially or twice; no workpiece is made, lost or doubled."""

from __future__ import annotations

from collections import Counter
from pathlib import Path

import can
import pytest
from runtime_cells import PAPER_PATH, ROBOT_CELL

from plcnet.control.node import NodeState
from plcnet.control.plan import SYSTEM
from plcnet.testing.hil import (
    HilCell,
    global_firing_problems,
    in_flight,
    inject_port_faults,
    path_problems,
)
from plcnet.trace.reader import TraceReader

MACHINES = ("CV1", "R", "MC", "CV2")


def involving(cell: HilCell, machine: str) -> set[str]:
    return {g.gid for g in cell.plan.globals if machine in g.participants}


def fired_since(cell: HilCell, firings: int, events: int) -> list[tuple[float, str]]:
    """The global transitions the coordinator fired after the log had that many entries."""
    own = [(f.time, f.gid) for f in cell.log.firings[firings:] if f.node == SYSTEM and f.gid]
    bare = [(e.time, dict(e.fields)["gid"]) for e in cell.log.events[events:] if e.kind == "global"]
    return sorted(own + bare)


def test_a_robot_stall_holds_the_cell_with_the_fault_on_record(hil_cell, tmp_path: Path) -> None:
    record = tmp_path / "stall.mcap"
    cell: HilCell = hil_cell(ROBOT_CELL, faults={"R": {"stall": ["grip"]}}, record=record)
    assert cell.run_until(cell.holding, timeout=30.0)
    robot = cell.run.machine("R")
    assert robot.state is NodeState.FAULT
    assert [e.fields for e in cell.log.events_of("fault")] == [(("code", "stall"),)]
    (fault,) = cell.log.events_of("fault")
    assert fault.node == "R" and "grip" in fault.text
    (hold,) = cell.holds()
    assert "R" in hold[1] and hold[0] >= fault.time
    # The robot is stuck at CV1 with the part not gripped; nothing moves while the cell holds.
    fired = len(cell.log.firings)
    cell.run_for(5.0)
    assert len(cell.log.firings) == fired
    assert cell.where() == {1: "S12"}
    cell.close()
    events = [m.data for m in TraceReader(record).messages(["/cell/events"])]
    assert [(e["kind"], e["node"]) for e in events if e["kind"] in ("fault", "hold")] == [
        ("fault", "R"), ("hold", "system")]


@pytest.mark.parametrize("crash_at", [1.0, 3.607, 6.2, 9.0])
def test_a_controller_that_falls_silent_holds_the_cell_within_three_heartbeats(
    hil_cell, crash_at: float
) -> None:
    cell: HilCell = hil_cell(ROBOT_CELL)
    robot = cell.run.machine("R")
    # Crash when R has promised nothing (no report out): then nothing of R may fire any more.
    # (An idle robot has reports out; see the test of a promise made before the crash.)
    assert cell.run_until(lambda: cell.now >= crash_at and not robot.participant.pending,
                          crash_at + 10.0)
    before, noted = len(cell.log.firings), len(cell.log.events)
    crashed = cell.crash("R")
    assert cell.run_until(cell.holding, timeout=2.0)
    ((held, reason),) = cell.holds()
    assert reason.startswith("R silent")
    # The coordinator counts silence from the scan that read the last heartbeat, so the hold
    # comes within 3 periods of it, at most one system scan after 3 periods from the crash.
    heartbeat = cell.plan.heartbeat_s
    scan = cell.plan.controller("system").cycle_s
    assert held - crashed <= 3 * heartbeat + 2 * scan + 1e-9
    cell.run_for(3.0)
    assert [gid for _, gid in fired_since(cell, before, noted) if gid in involving(cell, "R")] == []
    assert [f for f in cell.log.firings[before:] if f.node == "R"] == []
    # Parts of a global fired just before the crash still fire in the others' scans.
    assert global_firing_problems(cell.log, cell.plan, within=0.0) == []


def test_resume_and_reset_after_a_silent_controller_lose_and_double_nothing(hil_cell) -> None:
    cell: HilCell = hil_cell(ROBOT_CELL)
    cell.run_for(3.0)
    cell.crash("R")
    assert cell.run_until(cell.holding, timeout=2.0)
    cell.run_for(2.0)
    inside = dict(cell.where())
    cell.resume("R")
    cell.reset()
    assert cell.run_until(lambda: not cell.holding(), timeout=2.0)
    assert [e.kind for e in cell.log.events if e.kind in ("hold", "back", "resume")] == [
        "hold", "back", "resume"]
    assert cell.run_workpieces(5, timeout=120.0)
    assert cell.settle()
    assert cell.faults() == []
    assert path_problems(cell.plant, PAPER_PATH) == []
    assert set(inside) <= set(cell.plant.retired) | set(cell.where())  # the parts held on
    assert global_firing_problems(cell.log, cell.plan, within=0.0) == []


def test_a_report_promised_before_the_crash_is_completed_when_the_controller_is_back(
    hil_cell,
) -> None:
    """A report is a promise: the coordinator may fire on it before it sees the silence. The
    silent controller's part then fires when it is back (the coordinator sends the Fire again),
    so the firing is whole once every node runs, and nothing else of it fires meanwhile."""
    cell: HilCell = hil_cell(ROBOT_CELL)
    robot = cell.run.machine("R")
    assert cell.run_until(lambda: "G7" in robot.participant.pending, timeout=10.0)
    before = len(cell.log.firings)
    cell.crash("R")
    assert cell.run_until(cell.holding, timeout=2.0)
    assert in_flight(cell.log, cell.plan) == ["G7"]
    held = cell.holds()[0][0]
    cell.run_for(2.0)
    started = [f for f in cell.log.firings[before:] if f.gid in involving(cell, "R")]
    assert {(f.gid, f.node) for f in started} == {("G7", "CV1"), ("G7", "MC")}
    assert all(f.time < held for f in started)
    cell.resume("R")
    cell.reset()
    assert cell.settle()
    # R's heartbeat says it missed a Fire: the recent settled ones go again (G7 among them);
    # R acts on G7 only, the ones it had already acted on change nothing.
    assert "G7 sent again to R" in [e.text for e in cell.log.events_of("refire")]
    assert cell.run_workpieces(3, timeout=120.0)
    assert cell.settle()
    assert global_firing_problems(cell.log, cell.plan, within=None) == []
    assert path_problems(cell.plant, PAPER_PATH) == []
    assert cell.faults() == []


@pytest.mark.parametrize("kind", ["drop", "duplicate", "corrupt"])
def test_one_percent_of_frames_lost_repeated_or_damaged(hil_cell, kind: str) -> None:
    workpieces = 8
    cell: HilCell = hil_cell(ROBOT_CELL, faults={m: {kind: 0.01, "seed": 1} for m in MACHINES})
    ports = [inject_port_faults(node, seed=1, **{kind: 0.01}) for node in cell.run.controllers.values()]
    finished = cell.run_until(lambda: cell.run.workpieces_out >= workpieces or cell.holding(),
                              timeout=workpieces * 20.0)
    assert finished, cell.where()
    cell.settle()
    device_faults = sum((Counter(d.frame_faults) for d in cell.run.emulator.nodes.values()), Counter())
    controller_faults = sum((p.faults for p in ports), Counter())
    done = {"drop": "dropped", "duplicate": "duplicated", "corrupt": "corrupted"}[kind]
    assert device_faults[done] > 0 and controller_faults[done] > 0  # the faults did happen
    assert cell.holding() or cell.run.workpieces_out >= workpieces
    assert global_firing_problems(cell.log, cell.plan, within=None, allow_in_flight=cell.holding()) == []
    assert path_problems(cell.plant, PAPER_PATH) == []
    reasons = Counter(reason for (_, reason), n in cell.log.rejections.items() for _ in range(n))
    # A lost frame (dropped, or rejected for its CRC) leaves a gap in its sender's alive counter that
    # the receivers count as lost frames and step over (fieldbus.e2e.NODE_COUNTER_GAP): the next
    # good frame is taken, never rejected for the gap.
    expected = {"drop": set(), "duplicate": {"repeated_counter"}, "corrupt": {"bad_crc"}}[kind]
    assert set(reasons) == expected
    lost = sum(node.port.endpoint.lost for node in cell.run.controllers.values())
    assert (lost > 0) is (kind != "duplicate")


def test_garbage_frames_are_counted_and_ignored(hil_cell) -> None:
    quiet: HilCell = hil_cell(ROBOT_CELL)
    assert quiet.run_workpieces(2, timeout=60.0)
    babbled: HilCell = hil_cell(ROBOT_CELL, faults={"MC": {"babble": {"period_s": 0.002, "stop_s": 8.0}}})
    monitor = babbled.monitor()
    sent: list[can.Message] = []  # MC's frames as they went on the wire: Status and garbage
    mc = babbled.run.emulator.nodes["MC"]
    mc.taps.append(lambda _m, way, msg, _t: sent.append(msg) if way == "tx" else None)
    assert babbled.run_workpieces(2, timeout=60.0)
    garbage = babbled.run.emulator.nodes["MC"].frame_faults["babbled"]
    assert garbage >= 3000
    status_id = babbled.run.database.get_message_by_name("MC_Status").frame_id
    for name, node in babbled.run.controllers.items():
        # each controller checks (and refuses) the garbage its acceptance filter passes, no other
        reads = {f["can_id"] for f in node.port.filters}
        passed = sum(1 for msg in sent if msg.arbitration_id in reads and msg.arbitration_id != status_id)
        refused = sum(n for (node_name, _reason), n in babbled.log.rejections.items() if node_name == name)
        assert refused >= passed * 0.9 and refused <= passed + 5, (name, refused, passed)
    assert sum(monitor.rejected.values()) >= garbage * 0.9
    # Nothing acted on: the same firings at the same times as without the garbage.
    def run_of(cell: HilCell) -> list[tuple[float, str, str]]:
        return [(round(f.time, 6), f.node, f.transition) for f in cell.log.firings]
    assert run_of(babbled)[: len(run_of(quiet))] == run_of(quiet)
    assert babbled.faults() == [] and babbled.holds() == []
