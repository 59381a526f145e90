"""One fuzz run: a cell's real controllers and emulated devices on the simulated clock and the
simulated wire, a schedule's faults injected, then the faults over and the operator resetting
until the cell runs again, and every invariant judged (`plcnet.fuzz.invariants`).

A run has two phases: faults, up to the schedule's horizon; recovery, where whatever holds is
reset (at most `MAX_RESETS` times; a node's fault once the cell holds on it) and the cell must
bring its workpieces out within the time a clean run of them may take
(`plcnet.testing.cellcheck.time_limit`). With a recording, a run whose faults the replay can
re-execute (`Schedule.replayable`: every kind now) must pass `replay --verify`; the injectors put
on record what they did to each frame (`/can/fate`) and the state a restarted controller came
back with (a `/snapshot` of part 0), which the verify honours.
"""

from __future__ import annotations

import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from cantools.database.can import Database

from plcnet.cell.model import Cell
from plcnet.control.node import NodeState
from plcnet.control.plan import CellPlan, Via
from plcnet.fuzz.inject import Injection, device_faults
from plcnet.fuzz.invariants import hold_bound, run_problems
from plcnet.fuzz.promises import PromiseWatch
from plcnet.fuzz.schedule import Round, Schedule, draw_schedule
from plcnet.rulebook import load
from plcnet.runtime.cellrun import CellRun
from plcnet.runtime.launch import open_recording
from plcnet.runtime.plan import plan_for_design
from plcnet.runtime.replay import verify_recording
from plcnet.testing.cellcheck import expected_route, time_limit
from plcnet.testing.oracles import in_flight

MAX_RESETS = 4
RESET_WAIT_S = 3.0  # how long a reset may take to clear the hold (the system waits 4 heartbeats)
SETTLE_S = 5.0
HORIZON_SHARE = 0.6  # the fault phase: this share of a clean run's time for the workpieces
WORKPIECES = 3


@dataclass(frozen=True)
class Target:
    """A cell ready to fuzz: its plan (designed and checked once), the path every workpiece must
    take, and how long a clean run of `workpieces` takes on the simulated clock."""

    path: Path
    plan: CellPlan
    route: tuple[str, ...]
    clean_s: float
    workpieces: int
    generated: int | None = None  # the generator's seed of a generated cell
    rounds: tuple[Round, ...] = ()  # when each global transition fired in the clean run
    database: Database | None = None  # the cell's DBC, built once for all its runs

    @property
    def cell(self) -> Cell:
        return self.plan.cell

    @property
    def horizon_s(self) -> float:
        return round(self.clean_s * HORIZON_SHARE, 3)

    def schedule(self, seed: int, profile: str) -> Schedule:
        return draw_schedule(self.cell, seed, profile, self.horizon_s, self.plan.names, self.rounds)


@dataclass(frozen=True)
class Outcome:
    """What one run showed: its problems (none: it passed), what was injected, how long it ran."""

    target: Target
    schedule: Schedule
    problems: tuple[str, ...]
    simulated_s: float
    wall_s: float
    injected: tuple[tuple[str, int], ...]
    workpieces: int
    resets: int
    verified: bool | None  # replay --verify passed (None: not verified)
    recording: Path | None = None

    @property
    def failed(self) -> bool:
        return bool(self.problems)

    @property
    def faults_injected(self) -> int:
        return sum(n for _, n in self.injected)


def prepare(path: str | Path, workpieces: int = WORKPIECES, generated: int | None = None) -> Target:
    """Load the cell through the rule book (bad input: InputError), refine it, and run it clean
    once for its timing; a cell that fails without faults is a RuntimeError naming the problem."""
    path = Path(path)
    plan = plan_for_design(load(path).design)
    route = expected_route(plan.cell)
    with CellRun(plan, bus=None, clock="sim") as run:
        promises = PromiseWatch(run)
        run.run(workpieces=workpieces, until=time_limit(plan.cell, workpieces), stop=lambda: run.holding)
        if run.workpieces_out < workpieces:
            raise RuntimeError(f"{path}: without faults only {run.workpieces_out} of {workpieces} "
                               f"workpieces came out")
        clean = run.scheduler.now()
        rounds = clean_rounds(run, promises)
        database = run.database
    return Target(path, plan, route, clean, workpieces, generated, rounds, database)


def clean_rounds(run: CellRun, promises: PromiseWatch) -> tuple[Round, ...]:
    """Every global transition's firing in a clean run, in time order: the coordinator's Fire
    with the Report that completed it (from the wire), or a direct one's reply."""
    found = list(promises.rounds())
    for spec in run.plan.globals:
        if spec.via is not Via.COORDINATOR:
            replies = [r for r in run.log.firings_of(spec.machines[1]) if r.gid == spec.gid]
            found += [Round(r.time, spec.machines) for r in replies]
    return tuple(sorted(found, key=lambda r: r.at))


def needs_reset(run: CellRun) -> bool:
    """The cell holds or a controller is in fault (latched until an operator's reset)."""
    return run.holding or any(node.state is NodeState.FAULT for node in run.controllers.values())


def run_schedule(target: Target, schedule: Schedule, record: Path | None = None,
                 setup: Callable[[CellRun], object] | None = None) -> Outcome:
    """Run `schedule` on `target` (recorded to `record` if given) and judge it. `setup(run)`
    adds injectors of its own before the run starts (the exhaustive rounds)."""
    started = time.perf_counter()
    plan = target.plan
    run = CellRun(plan, bus=None, clock="sim", faults=device_faults(schedule), log_keep=None,
                  event_keep=None, database=target.database)
    resets = 0
    with run:
        injection = Injection(run, schedule)  # retained-state sinks before the recording starts
        promises = PromiseWatch(run)
        if setup is not None:
            setup(run)
        with open_recording(run, record, None, "sim") as recording:
            if recording is not None:  # what the injectors did to each frame, on record
                injection.record_to(lambda item: recording.recorder.write(item))
            try:
                run.start()
                injection.arm()
                run.run(until=schedule.horizon_s + 1e-6)
                resets = _recover(run, target, schedule.horizon_s)
                run.run(until=run.scheduler.now() + SETTLE_S, stop=lambda: not in_flight(run.log, plan))
            except Exception as exc:  # a failure of the run itself is a finding, on record
                run.failed(exc)
            run.hold_and_stop()
            if recording is not None:
                recording.finish(run)
        problems = run_problems(run, schedule, target.route, target.workpieces, injection.restarted)
        problems += promises.problems()
        injected = injection.counts + injection.frame_counts()
        injected.update(_command_faults(run, schedule))
        simulated = run.scheduler.now()
        out = run.workpieces_out
    verified = None
    if record is not None and schedule.replayable:
        try:
            report = verify_recording(record)
        except Exception as exc:  # a recording the replay cannot read is a finding too
            verified = False
            problems.append(f"replay --verify failed: {type(exc).__name__}: {exc}")
        else:
            verified = report.ok
            if not report.ok:
                problems.append("replay --verify: " + report.lines()[0])
    return Outcome(target, schedule, tuple(problems), simulated, time.perf_counter() - started,
                   tuple(sorted(injected.items())), out, resets, verified, record)


def _recover(run: CellRun, target: Target, horizon: float) -> int:
    """After the faults: reset whatever holds, until the workpieces are out, the time is up or the
    resets are spent; the resets done."""
    deadline = horizon + time_limit(target.cell, target.workpieces)
    resets = 0
    while True:
        run.run(workpieces=target.workpieces, until=deadline, stop=lambda: needs_reset(run))
        if run.workpieces_out >= target.workpieces or run.scheduler.now() >= deadline:
            return resets
        if resets == MAX_RESETS:
            return resets
        if not run.holding:
            # A node in fault the cell has not held on yet: an operator resets what the screen
            # shows, the hold, which comes within its bound. Reset at once, the reset comes
            # before the hold, which needs a reset of its own (and the budget ran out on races).
            run.run(until=min(deadline, run.scheduler.now() + hold_bound(target.plan)),
                    stop=lambda: run.holding)
        run.reset()
        resets += 1
        run.run(until=min(deadline, run.scheduler.now() + RESET_WAIT_S), stop=lambda: not needs_reset(run))


def _command_faults(run: CellRun, schedule: Schedule) -> Counter[str]:
    """Device commands that stalled or failed as the schedule said (their n-th run came)."""
    counts: Counter[str] = Counter()
    if run.emulator is None:
        return counts
    for fault in schedule.faults:
        device = run.emulator.nodes.get(fault.target)
        if fault.kind in ("stall", "fail") and device and device.firmware.runs[fault.code] >= fault.nth:
            counts[f"{fault.kind}ed commands"] += 1
    return counts
