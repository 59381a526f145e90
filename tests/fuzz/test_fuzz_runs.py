"""One fuzz run judged: a clean schedule passes, the invariants see what they must (a workpiece
lost, a hold that never came), a recorded run replays, and the same seed runs the same way."""

from __future__ import annotations

from pathlib import Path

import pytest
from fuzz_cells import PAPER_CELL

from plcnet.fuzz.invariants import hold_bound, hold_problems, run_problems
from plcnet.fuzz.runner import prepare, run_schedule
from plcnet.fuzz.schedule import Fault, Schedule
from plcnet.runtime.cellrun import CellRun
from plcnet.trace.reader import TraceReader


@pytest.fixture(scope="module")
def target():
    return prepare(PAPER_CELL)


def test_the_paper_cell_without_faults_passes_and_its_recording_replays(target, tmp_path: Path) -> None:
    record = tmp_path / "clean.mcap"
    outcome = run_schedule(target, Schedule(0, "mixed", target.horizon_s, ()), record)
    assert outcome.problems == ()
    assert outcome.workpieces >= target.workpieces and outcome.resets == 0
    assert outcome.verified is True and record.stat().st_size > 0
    assert outcome.faults_injected == 0


def test_the_same_schedule_runs_the_same_recorded_or_not(target, tmp_path: Path) -> None:
    schedule = Schedule(3, "mixed", target.horizon_s, (
        Fault("silent", "R", 4.0, 0.6), Fault("device_drop", "MC", rate=0.03),
        Fault("slow", "CV1", 2.0, 0.5, amount=0.02)))
    plain = run_schedule(target, schedule)
    recorded = run_schedule(target, schedule, tmp_path / "r.mcap")
    assert plain.problems == recorded.problems == ()
    assert (plain.simulated_s, plain.injected, plain.resets) == (
        recorded.simulated_s, recorded.injected, recorded.resets)
    assert dict(plain.injected)["silenced"] == 1 and dict(plain.injected)["late scans"] > 0
    assert plain.resets >= 1  # R's silence held the cell; the operator reset it
    assert recorded.verified is True
    events = TraceReader(tmp_path / "r.mcap").messages(["/cell/events"])
    holds = [m for m in events if m.data["kind"] == "hold"]
    assert holds and holds[0].data["text"].startswith("R silent")


def test_a_silent_controller_holds_the_cell_within_three_heartbeats(target) -> None:
    schedule = Schedule(1, "nodes", target.horizon_s, (Fault("silent", "MC", 5.0, 1.0),))
    outcome = run_schedule(target, schedule)
    assert outcome.problems == ()
    assert outcome.resets >= 1
    assert hold_bound(target.plan) == pytest.approx(3 * 0.1 + 2 * 0.01, abs=1e-6)


def test_the_invariants_see_a_lost_workpiece_and_a_hold_that_never_came(target) -> None:
    with CellRun(target.plan, bus=None, clock="sim", log_keep=None, event_keep=None) as run:
        run.run(workpieces=2, until=60.0)
        schedule = Schedule(0, "mixed", 1.0, ())
        assert run_problems(run, schedule, target.route, 2) == []
        plant = run.emulator.plant
        wid = next(iter(plant.parts))
        del plant.parts[wid]  # a workpiece vanishes from the plant
        problems = run_problems(run, schedule, target.route, 2)
        assert any(p.startswith("conservation") for p in problems), problems
        # The log says R fell silent (it did not: it goes on), and no hold follows for a second.
        run.observer.event(run.scheduler.now(), "crash", "R", "R fell silent")
        run.run(until=run.scheduler.now() + 1.0)
        assert hold_problems(run, schedule)[0].startswith("hold: R silent")
        assert any(p.startswith("liveness: 2 of 99") for p in run_problems(run, schedule, target.route, 99))
