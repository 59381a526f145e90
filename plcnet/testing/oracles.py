"""The oracles of a run: what fired, where each workpiece went, what it cost on the bus.

Each check returns a list of readable problems (empty when none), so a test says
`assert route_problems(cell.plant) == []` and a failure prints what went wrong, not just False.
They read a run's log (`plcnet.runtime.runlog.RunLog`), its plant or its plan, never the bus
itself, so they judge a recorded run (`plcnet.testing.recorded.recorded_log`) as well as a live one.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterable, Mapping

from cantools.database.can import Database

from plcnet.cell.model import Cell
from plcnet.control.plan import SYSTEM, CellPlan, GlobalSpec, Via
from plcnet.devices.plant import Plant
from plcnet.devices.route import is_processing, program_of
from plcnet.fieldbus import Function, function_of, messages_by_id
from plcnet.fieldbus.names import template_name
from plcnet.net.engine import Engine
from plcnet.net.model import Net
from plcnet.runtime.cellrun import CellRun
from plcnet.runtime.runlog import FiringRecord, RunLog

COORDINATION = (Function.REPORT, Function.FIRE, Function.SYNC)  # the frames a global transition costs


# -- global transitions ----------------------------------------------------------------------


def fire_times(log: RunLog) -> dict[str, list[float]]:
    """gid -> when the coordinator fired it: its own part's firing, or its "global" event."""
    times: dict[str, list[float]] = {}
    for record in log.firings_of(SYSTEM):
        if record.gid is not None:
            times.setdefault(record.gid, []).append(record.time)
    for event in log.events_of("global"):
        gid = dict(event.fields).get("gid")
        if gid is not None:
            times.setdefault(gid, []).append(event.time)
    for values in times.values():
        values.sort()
    return times


def _parts(log: RunLog, gid: str, node: str) -> list[FiringRecord]:
    return [r for r in log.firings if r.node == node and r.gid == gid]


def in_flight(log: RunLog, plan: CellPlan) -> list[str]:
    """Global transitions half way right now: fired somewhere, a part still to fire."""
    fires = fire_times(log)
    half: list[str] = []
    for spec in plan.globals:
        if spec.via is Via.COORDINATOR:
            count = len(fires.get(spec.gid, ()))
            counts = [len(_parts(log, spec.gid, m)) for m in spec.machines]
            if any(c != count for c in counts):
                half.append(spec.gid)
        else:
            first, second = (len(_parts(log, spec.gid, m)) for m in spec.machines)
            if first != second:
                half.append(spec.gid)
    return half


def global_firing_problems(
    log: RunLog, plan: CellPlan, within: float | None = 0.0, allow_in_flight: bool = False,
    timed: bool = True,
) -> list[str]:
    """Every way a global transition did not fire whole, once, with all its parts.

    Coordinated: each machine participant fires its part once per Fire, at most `within` seconds
    after it (0: at the Fire's own time, the same scan on the simulated clock; None: any time
    before the next Fire). Direct: the responder fires, then the initiator on the reply,
    alternately, once each per firing. `allow_in_flight`: the last firing may still be half way.
    `timed=False` checks only the counts (logs of several processes, each with its own clock).
    """
    problems: list[str] = []
    fires = fire_times(log)
    for spec in plan.globals:
        if spec.via is Via.COORDINATOR:
            problems += _coordinated_problems(log, spec, fires.get(spec.gid, []), within,
                                              allow_in_flight, timed)
        else:
            problems += _direct_problems(log, spec, allow_in_flight, timed)
    return problems


def _count_problem(what: str, expected: int, got: int, allow_in_flight: bool) -> str | None:
    short = expected - got
    if short < 0 or (short > 0 and not (allow_in_flight and short == 1)):
        return f"{what}: {expected} firings, {got} part firings"
    return None


def _coordinated_problems(log: RunLog, spec: GlobalSpec, times: list[float], within: float | None,
                          allow_in_flight: bool, timed: bool) -> list[str]:
    problems: list[str] = []
    for machine in spec.machines:
        parts = _parts(log, spec.gid, machine)
        wrong = {r.transition for r in parts} - {spec.part(machine)}
        if wrong:
            problems.append(f"{spec.gid}: {machine} fired {sorted(wrong)} as its part")
        count = _count_problem(f"{spec.gid} {machine}", len(times), len(parts), allow_in_flight)
        if count:
            problems.append(count)
        for k, record in enumerate(parts[: len(times)] if timed else ()):
            fired = times[k]
            latest = times[k + 1] if k + 1 < len(times) else float("inf")
            if within is not None:
                latest = min(latest, fired + within + 1e-9)
            if not fired - 1e-9 <= record.time <= latest:
                problems.append(f"{spec.gid}: firing {k + 1} at {fired:.3f}, "
                                f"{machine}'s part at {record.time:.3f}")
                break
    return problems


def _direct_problems(log: RunLog, spec: GlobalSpec, allow_in_flight: bool, timed: bool) -> list[str]:
    initiator, responder = spec.machines
    first = _parts(log, spec.gid, initiator)
    answer = _parts(log, spec.gid, responder)
    problems: list[str] = []
    count = _count_problem(f"{spec.gid} (direct) {initiator} after {responder}", len(answer),
                           len(first), allow_in_flight)
    if count:
        problems.append(count)
    for k, record in enumerate(first[: len(answer)] if timed else ()):
        later = answer[k + 1].time if k + 1 < len(answer) else float("inf")
        if not answer[k].time - 1e-9 <= record.time <= later + 1e-9:
            problems.append(f"{spec.gid} (direct): firing {k + 1}: {responder} at "
                            f"{answer[k].time:.3f}, {initiator} at {record.time:.3f}")
            break
    return problems


def firing_sequence_problem(transitions: Iterable[str], net: Net) -> str | None:
    """Why `transitions` is not a firing sequence of `net` from its initial marking (gates free)."""
    engine = Engine(net, gates_free=True)
    for step, name in enumerate(transitions, 1):
        if not engine.is_fireable(name):
            return f"step {step}: {name} not fireable in marking {engine.format_marking()}"
        engine.fire(name)
    return None


# -- workpieces ------------------------------------------------------------------------------


def workpiece_paths(plant: Plant) -> dict[int, tuple[str, ...]]:
    """Each finished workpiece's locations in order (repeats of one place merged)."""
    paths: dict[int, tuple[str, ...]] = {}
    for wid, part in sorted(plant.retired.items()):
        steps: list[str] = []
        for _, where in part.history:
            if not steps or steps[-1] != where:
                steps.append(where)
        paths[wid] = tuple(steps)
    return paths


def expected_route(cell: Cell) -> tuple[tuple[str, tuple[str, ...], str, int | None], ...]:
    """The route every finished workpiece should have: per operation of the task, in order, its
    name, machines, workplace and program (None unless a processing)."""
    workplaces = {w.name for w in cell.workplaces}
    return tuple(
        (op.name, op.machines, op.target if op.target in workplaces else op.source,
         program_of(op) if is_processing(op) else None)
        for op in cell.operations
    )


def route_problems(plant: Plant) -> list[str]:
    """Finished workpieces whose route is not the task's operations in order (machines, workplace,
    program), or whose steps go back in time."""
    expected = expected_route(plant.cell)
    problems = []
    for wid, part in sorted(plant.retired.items()):
        route = tuple((s.operation, s.machines, s.workplace, s.program) for s in part.route)
        if route != expected:
            problems.append(f"workpiece {wid}: route {route}")
        times = [s.time for s in part.route]
        if times != sorted(times):
            problems.append(f"workpiece {wid}: route steps out of time order {times}")
    return problems


def path_problems(plant: Plant, expected: tuple[str, ...]) -> list[str]:
    """Finished workpieces whose path is not `expected`, and any workpiece made or lost."""
    problems = [f"workpiece {wid}: {' -> '.join(path)}"
                for wid, path in workpiece_paths(plant).items() if path != expected]
    if not plant.check_conservation():
        problems.append(f"conservation: {plant.created} made, {len(plant.parts)} in the cell, "
                        f"{len(plant.exited)} out")
    ids = [wid for wid, _, _ in plant.exited]
    if len(ids) != len(set(ids)):
        problems.append(f"a workpiece left twice: {sorted(ids)}")
    return problems


# -- faults ----------------------------------------------------------------------------------


def interlock_problems(run: CellRun) -> list[str]:
    """Controller faults, devices that refused a command or tripped an interlock, sends that failed."""
    problems = [f"{name}: {fault}" for name, node in run.controllers.items() for fault in node.faults]
    if run.emulator is not None:
        for name, device in run.emulator.nodes.items():
            fw = device.firmware
            if fw.refused or fw.state.value in ("error", "fault"):
                problems.append(f"{name} device: {fw.refused} refused, state {fw.state.value} "
                                f"({fw.error.value})")
    for name, node in run.controllers.items():
        if node.port.failed_sends:
            problems.append(f"{name}: frames not sent {dict(node.port.failed_sends)}")
    return problems


# -- the bus's cost --------------------------------------------------------------------------


def coordination_frames(log: RunLog, database: Database) -> Counter[str]:
    """Frames of each coordination kind (Report, Fire, Sync: the template's name) sent, from a run
    with keep_frames."""
    by_id = messages_by_id(database)
    counts: Counter[str] = Counter()
    for _, _, msg in log.frames:
        message = by_id.get(msg.arbitration_id)
        function = None if message is None else function_of(message.name)
        if function is not None and function in COORDINATION:
            counts[template_name(function)] += 1
    return counts


def coordination_floor(plan: CellPlan, fires: Mapping[str, int]) -> int:
    """The fewest frames the firings can cost: per coordinated firing one Report per machine
    participant and one Fire; per direct firing one request and one reply."""
    by_gid = {g.gid: g for g in plan.globals}
    return sum(count * (len(by_gid[gid].machines) + 1 if by_gid[gid].via is Via.COORDINATOR else 2)
               for gid, count in fires.items())
