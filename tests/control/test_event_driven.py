"""Event-driven scans on the simulated clock change nothing but the speed."""

from __future__ import annotations

from plcnet.clock import Scheduler, SimClock
from plcnet.runtime.launch import build_run


def firings(event_driven: bool, channel: str) -> list[tuple[float, str, str, str | None]]:
    run, _ = build_run("cells/robot_cell.yaml", clock="sim", bus=f"virtual:{channel}",
                       event_driven=event_driven)
    with run:
        run.run(workpieces=2, until=100)
        assert run.workpieces_out == 2
        return [(round(f.time, 6), f.node, f.transition, f.gid) for f in run.log.firings]


def test_on_demand_scans_give_the_run_of_scanning_every_cycle():
    every_cycle = firings(False, "fixed-cycle")
    on_demand = firings(True, "on-demand")
    assert len(every_cycle) > 50
    assert on_demand == every_cycle


def test_a_task_woken_by_a_later_task_of_the_same_instant_runs_next_cycle():
    """In fixed task order, a task that comes earlier already had its scan of this instant."""
    scheduler = Scheduler(SimClock())
    runs: list[tuple[str, float]] = []
    first = scheduler.cyclic(0.01, lambda: runs.append(("first", scheduler.now())) or False, "first")
    second = scheduler.cyclic(0.01, lambda: runs.append(("second", scheduler.now())) or False, "second")
    scheduler.run(until=0.005)
    assert runs == [("first", 0.0), ("second", 0.0)]
    runs.clear()

    def poke() -> None:
        # Both were created before `third`, which is running: at 0.02 their turn has passed.
        first.wake()
        second.wake()

    third = scheduler.cyclic(0.01, lambda: poke() or False, "third", start=0.02)
    scheduler.run(until=0.035)
    assert ("first", 0.03) in runs and ("second", 0.03) in runs
    assert all(t != 0.02 for _, t in runs)
    third.cancel()


def test_a_woken_task_after_the_running_one_runs_at_this_instant():
    scheduler = Scheduler(SimClock())
    runs: list[float] = []
    waker = scheduler.cyclic(0.01, lambda: False, "waker")
    late = scheduler.cyclic(0.01, lambda: runs.append(scheduler.now()) or False, "late")
    scheduler.run(until=0.001)
    runs.clear()
    scheduler.at(0.02, lambda: None)
    waker.callback = lambda: late.wake() or False
    waker.wake()
    scheduler.run(until=0.015)
    assert runs == [0.01]  # woken by `waker` at 0.01, and `late` comes after it in task order


def test_a_deadline_runs_the_task_at_the_first_grid_point_at_or_after_it():
    scheduler = Scheduler(SimClock())
    runs: list[float] = []
    task = scheduler.cyclic(0.01, lambda: runs.append(round(scheduler.now(), 6)) or False, "checks")
    scheduler.run(until=0.001)
    task.wake_at(0.055)
    task.wake_at(0.08)  # a later deadline does not move the earlier one
    scheduler.run(until=0.2)
    assert runs == [0.0, 0.06]


def test_a_wake_up_before_a_deadline_runs_first_and_a_deadline_moved_later_is_kept():
    """A node asks for its next check after every scan; when news wakes it before the check is
    due, it scans then, and the check moved later (its device heard again) still comes."""
    scheduler = Scheduler(SimClock())
    runs: list[float] = []
    task = None

    def scan() -> bool:
        now = round(scheduler.now(), 6)
        runs.append(now)
        task.wake_at(now + 0.05)  # the device's silence, from this scan
        return False

    task = scheduler.cyclic(0.01, scan, "machine")
    for at in (0.02, 0.04):  # news at 0.02 and 0.04
        scheduler.at(at + 0.001, task.wake)
    scheduler.run(until=0.2)
    assert runs == [0.0, 0.03, 0.05, 0.1, 0.15, 0.2]
