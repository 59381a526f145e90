"""What every fuzz run must show, judged from the run's log and its plant, never from what a
controller believes: the oracles of `plcnet.testing.oracles` and a few of the fuzzer's own.

- every global transition fired whole: each participant's part once per firing, no part twice
  (`global_firing_problems`, after the run settled: nothing half way);
- every workpiece out along its task's route, none made, lost or doubled (`route_problems`,
  `path_problems`);
- no interlock broken: no device refused or tripped on a command, no fault that only a bug
  explains (an internal failure, a protocol violation, a machine contradicting its controller);
- a silent or faulted machine controller holds the cell within `HOLD_HEARTBEATS` heartbeat
  periods (and the system's scans that read them), or, silent from before the system
  controller's own restart, is waited for by the restarted system, firing nothing of it;
- liveness: after the faults and the operator's resets, the workpieces came out.
"""

from __future__ import annotations

from collections.abc import Iterable

from plcnet.control.plan import SYSTEM, CellPlan
from plcnet.fieldbus.vocabulary import FaultCode
from plcnet.fuzz.schedule import Schedule
from plcnet.runtime.cellrun import CellRun
from plcnet.testing.oracles import fire_times, global_firing_problems, path_problems, route_problems

HOLD_HEARTBEATS = 3
# Fault codes no injected fault explains: each is a bug of the controllers (or of the plant).
BUG_CODES = frozenset({FaultCode.INTERNAL, FaultCode.PROTOCOL, FaultCode.MISMATCH, FaultCode.INTERLOCK,
                       FaultCode.NOT_AT_REST})


def hold_bound(plan: CellPlan) -> float:
    """The longest a silent node may go unnoticed: 3 heartbeats and two of the system's scans."""
    return HOLD_HEARTBEATS * plan.heartbeat_s + 2 * plan.controller(SYSTEM).cycle_s + 1e-9


def run_problems(run: CellRun, schedule: Schedule, route: tuple[str, ...], workpieces: int,
                 restarted: Iterable[str] = ()) -> list[str]:
    """Every invariant a finished, settled run broke (empty: none)."""
    plan = run.plan
    problems: list[str] = []
    if run.failure:
        problems.append(f"run failed: {run.failure}")
    problems += global_firing_problems(run.log, plan, within=None, timed=not set(restarted))
    if run.emulator is not None:
        plant = run.emulator.plant
        problems += route_problems(plant)
        problems += path_problems(plant, route)
        for name, device in run.emulator.nodes.items():
            if device.firmware.refused:
                problems.append(f"{name} device refused or tripped on {device.firmware.refused} "
                                f"command(s) (last error {device.firmware.error.value})")
        problems += [f"{name} firmware failed: {text}" for name, text in run.emulator.failures().items()]
        if run.workpieces_out < workpieces:
            where = ", ".join(f"{wid} at {loc}" for wid, loc in sorted(plant.where().items()))
            system = run.system
            state = f"holding: {system.hold_reason}" if system and system.holding else "not holding"
            problems.append(f"liveness: {run.workpieces_out} of {workpieces} workpieces out at "
                            f"{run.scheduler.now():.1f} s, {state} (workpieces {where or 'none'})")
    for event in run.log.events_of("fault"):
        code = dict(event.fields).get("code")
        if code in BUG_CODES:
            problems.append(f"{event.node} fault {code} at {event.time:.3f} s: {event.text}")
    problems += hold_problems(run, schedule)
    return problems


def _holding_at(holds: list[float], backs: list[float], t: float) -> bool:
    last_hold = max((h for h in holds if h <= t), default=None)
    last_back = max((b for b in backs if b <= t), default=None)
    return last_hold is not None and (last_back is None or last_back < last_hold)


def silences(run: CellRun, schedule: Schedule) -> list[tuple[str, float, float]]:
    """(node, from, to) of every time a controller said nothing: from the log, fallen silent (or
    killed) until it ran again; from the schedule, a bus-off (its sends lost)."""
    spans: list[tuple[str, float, float]] = []
    down: dict[str, float] = {}
    for event in run.log.events:
        if event.kind == "crash":
            down.setdefault(event.node, event.time)
        elif event.kind in ("recover", "start") and event.node in down:
            spans.append((event.node, down.pop(event.node), event.time))
    spans += [(node, at, run.scheduler.now()) for node, at in down.items()]
    spans += [(f.target, f.at, f.end) for f in schedule.faults if f.kind == "bus_off"]
    return spans


def hold_problems(run: CellRun, schedule: Schedule) -> list[str]:
    """A machine controller silenced for longer than `hold_bound`, or faulted, while the cell was
    not holding: the cell must hold within the bound.

    A machine silent, or faulted, from before the system controller's own restart until after
    it (the system down then, or gone down before the bound was up): the restarted system cannot
    have seen it begin, so the bound runs from its restart. A machine it knew was up
    (`SystemController.up_before`) must hold the cell by then; one it never heard before is not
    up yet (the design's rule for a controller that starts: a cell's processes start in any
    order), answered by "waiting for NODE" within the bound instead (or by nothing, if the node is
    back within the bound of the restart), provided no global transition of that node fires until
    it is back (none can without its Report).
    """
    plan = run.plan
    if run.system is None:
        return []
    bound = hold_bound(plan)
    holds = [e.time for e in run.log.events_of("hold")]
    backs = [e.time for e in run.log.events_of("resume")]  # the hold cleared
    spans = silences(run, schedule)
    system_down = [(at, end) for node, at, end in spans if node == SYSTEM]
    starts = [(at, f"{node} silent", node, end) for node, at, end in spans
              if node != SYSTEM and end - at > bound]
    starts += [(e.time, f"{e.node} fault {dict(e.fields).get('code')}", "", e.time)
               for e in run.log.events_of("fault") if e.node in run.controllers and e.node != SYSTEM]
    problems = []
    for at, what, node, end in sorted(starts):
        if _holding_at(holds, backs, at):
            continue
        if any(at <= h <= at + bound for h in holds):
            continue
        if node and _answered_after_restart(run, node, at, end, system_down, holds, bound):
            continue
        if not node and _held_after_restart(at, system_down, holds, bound):
            continue
        after = min((h for h in holds if h >= at), default=None)
        late = "never" if after is None else f"at {after:.3f} s"
        problems.append(f"hold: {what} at {at:.3f} s, the cell held {late} (bound {bound:.3f} s)")
    return problems


def _restart_after(at: float, system_down: list[tuple[float, float]], bound: float) -> float | None:
    """When the system came back, if it was down at `at` or went down within `bound` after it
    (before it had to hold: what it had seen of the silence or fault went with it)."""
    return next((up for down, up in system_down if down <= at + bound and at <= up), None)


def _held_after_restart(at: float, system_down: list[tuple[float, float]], holds: list[float],
                        bound: float) -> bool:
    """A machine that faulted while the system was down: the restarted system learns of it from
    the machine's heartbeat (State fault), so the bound runs from the restart."""
    restarted = _restart_after(at, system_down, bound)
    return restarted is not None and any(restarted <= h <= restarted + bound for h in holds)


def _answered_after_restart(run: CellRun, node: str, at: float, end: float,
                            system_down: list[tuple[float, float]], holds: list[float], bound: float) -> bool:
    """The system was down when `node` fell silent (or went down before it had to hold), and once
    restarted it held the cell within `bound` (a node it knew was up), or said it waited for it
    within `bound` and fired none of the node's global transitions until the node was back at
    `end` (a node it had never heard)."""
    if _held_after_restart(at, system_down, holds, bound):
        return True
    restarted = _restart_after(at, system_down, bound)
    if restarted is None:
        return False
    system = run.system
    if system is not None and node in system.up_before:
        return end <= restarted + bound  # (back within the bound of the restart: nothing to say)
    said = f"waiting for {node} to come up"
    waits = [e.time for e in run.log.events_of("waiting") if e.text == said]
    if end > restarted + bound and not any(restarted <= t <= restarted + bound for t in waits):
        return False  # (back within the bound of the restart: nothing to say)
    fired = fire_times(run.log)
    return not any(at <= t <= end for spec in run.plan.globals if node in spec.participants
                   for t in fired.get(spec.gid, ()))
