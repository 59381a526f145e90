"""Hardware-in-the-loop style fixtures: a cell on a bus with emulated machines, for tests.

`start_cell` builds the whole cell (or some of its nodes) as `plcnet run` does, on a private bus
channel and either clock, with device faults injected; `HilCell.run_until` runs it until a
condition holds; the `HilCell` and the check functions answer what a test asks: what fired and
when, what went over the bus, each controller's marking, where each workpiece is, the path
each finished one took and its route (the operations done to it). Checks return lists of
readable problems, so a test says `assert problems(...) == []` and a failure prints what went
wrong, not just False.

Controller-side frame faults (a controller's own frames lost, repeated or damaged) are injected
by `inject_port_faults`, which wraps the controller's port: devices have their own fault plans
(`plcnet.devices.faults`), controllers do not.
"""

from __future__ import annotations

import random
import time
import uuid
from collections import Counter
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import can

from plcnet.cell.model import Cell
from plcnet.clock import Scheduler
from plcnet.control.node import ControllerNode
from plcnet.control.plan import SYSTEM, CellPlan, GlobalSpec, Via
from plcnet.devices.plant import Plant
from plcnet.devices.route import RouteStep, is_processing, program_of
from plcnet.fieldbus import BusPort, Endpoint, Frame, Rejected, open_monitor
from plcnet.net.engine import Engine
from plcnet.net.model import Net
from plcnet.rulebook import checked, load
from plcnet.runtime.cellrun import CellRun
from plcnet.runtime.launch import open_recording
from plcnet.runtime.plan import plan_for_design
from plcnet.runtime.runlog import EventRecord, FiringRecord, RunLog
from plcnet.trace.reader import TraceReader
from plcnet.trace.records import NS_PER_S, CellEvent, NetFiring

COORDINATION = ("Report", "Fire", "Sync")  # the frames a global transition costs


def private_bus() -> str:
    """A virtual bus channel of its own, so tests in one process never hear each other."""
    return f"virtual:hil-{uuid.uuid4().hex[:12]}"


def plan_of(cell: str | Path | Cell | CellPlan) -> CellPlan:
    """A plan as `plcnet run` makes it: a cell file or `Cell` goes through the rule book."""
    if isinstance(cell, CellPlan):
        return cell
    loaded = checked(cell) if isinstance(cell, Cell) else load(cell)
    return plan_for_design(loaded.design)


# -- the cell under test ---------------------------------------------------------------------


class HilCell:
    """A `CellRun` with the questions a test asks of it. Close it (or use `with`)."""

    def __init__(self, run: CellRun, bus: str, record: str | Path | None = None) -> None:
        self.run = run
        self.bus = bus
        self.monitors: list[BusMonitor] = []
        self._recording = open_recording(run, record, bus, run.clock_name) if record else None
        self.recording = self._recording.__enter__() if self._recording else None

    # -- shortcuts --
    @property
    def plan(self) -> CellPlan:
        return self.run.plan

    @property
    def log(self) -> RunLog:
        return self.run.log

    @property
    def scheduler(self) -> Scheduler:
        return self.run.scheduler

    @property
    def now(self) -> float:
        return self.run.scheduler.now()

    @property
    def plant(self) -> Plant:
        assert self.run.emulator is not None, "no machine is emulated in this run"
        return self.run.emulator.plant

    def controller(self, name: str) -> ControllerNode:
        return self.run.controllers[name]

    # -- running --
    def run_until(self, condition: Callable[[], bool] | None = None, timeout: float = 60.0) -> bool:
        """Run until `condition()` holds or `timeout` seconds of the run's clock passed; whether
        it holds (a cell without a condition just runs for `timeout`)."""
        self.run.start()
        if condition is not None and condition():
            return True
        self.run.run(until=self.now + timeout, stop=condition)
        return condition() if condition is not None else True

    def run_workpieces(self, count: int, timeout: float = 600.0) -> bool:
        """Run until `count` workpieces left the cell (in all, since the start)."""
        return self.run_until(lambda: self.run.workpieces_out >= count, timeout)

    def run_for(self, seconds: float) -> None:
        self.run_until(None, seconds)

    def settle(self, timeout: float = 5.0) -> bool:
        """Run on until no global transition is half way (a Fire sent, a part not yet fired)."""
        return self.run_until(lambda: not in_flight(self.log, self.plan), timeout)

    def holding(self) -> bool:
        system = self.run.system
        return system is not None and system.holding

    # -- faults --
    def crash(self, machine: str) -> float:
        """The machine's controller falls silent now; the time it did."""
        self.run.machine(machine).crash()
        return self.now

    def resume(self, machine: str) -> None:
        self.run.machine(machine).resume()

    def reset(self) -> None:
        self.run.reset()

    # -- what happened --
    def monitor(self, period_s: float = 0.001) -> BusMonitor:
        """A listener on the bus that keeps every frame (decoded or rejected), pumped each period."""
        mon = BusMonitor(self.bus, self.run.database)
        mon.attach(self.scheduler, period_s)
        self.monitors.append(mon)
        return mon

    def marking(self, node: str) -> frozenset[str]:
        return self.run.controllers[node].engine.marking

    def conceptual_sequence(self) -> list[str]:
        """The system controller's firings (the conceptual net's transitions), in order."""
        return [f.transition for f in self.log.firings_of(SYSTEM)]

    def paths(self) -> dict[int, tuple[str, ...]]:
        return workpiece_paths(self.plant)

    def routes(self) -> dict[int, tuple[RouteStep, ...]]:
        """Each finished workpiece's route: the operations done to it, in order."""
        return {wid: tuple(part.route) for wid, part in sorted(self.plant.retired.items())}

    def where(self) -> dict[int, str]:
        return self.plant.where()

    def holds(self) -> list[tuple[float, str]]:
        return [(e.time, e.text) for e in self.log.events_of("hold")]

    def faults(self) -> list[str]:
        """Every fault: controllers' latched faults, devices refusing or tripping, frames unsent."""
        return interlock_problems(self.run)

    # -- end --
    def close(self) -> None:
        for mon in self.monitors:
            mon.close()
        self.monitors.clear()
        if self._recording is not None:
            recording, self._recording = self._recording, None
            if self.recording is not None:
                self.recording.finish(self.run)
            recording.__exit__(None, None, None)
        self.run.close()

    def __enter__(self) -> HilCell:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def start_cell(
    cell: str | Path | Cell | CellPlan,
    *,
    clock: str = "sim",
    bus: str | None = None,
    nodes: Iterable[str] | None = None,
    emulate: Iterable[str] | None = None,
    faults: Mapping[str, Mapping[str, Any]] | None = None,
    keep_frames: bool = False,
    record: str | Path | None = None,
    retry_s: float = 1.0,
) -> HilCell:
    """The cell's controllers and emulated machines on `bus` (default: a private virtual channel).

    `nodes`/`emulate` as in `CellRun` (None: all); `faults` per machine in the cell file's syntax
    (`{"R": {"stall": ["grip"]}}`); `record` an MCAP file to record to.
    """
    bus = bus or private_bus()
    run = CellRun(plan_of(cell), bus=bus, clock=clock, nodes=nodes, emulate=emulate, faults=faults,
                  keep_frames=keep_frames, retry_s=retry_s)
    try:
        return HilCell(run, bus, record)
    except BaseException:
        run.close()
        raise


# -- the bus ---------------------------------------------------------------------------------


@dataclass(frozen=True)
class Seen:
    """One frame a monitor heard: when (its scheduler's time), and decoded or why rejected."""

    time: float
    item: Frame | Rejected

    @property
    def name(self) -> str | None:
        return self.item.name if isinstance(self.item, Frame) else None


class BusMonitor:
    """A listen-only node (no endpoint of its own) that keeps everything it hears.

    In one process it is pumped by a scheduler task (`attach`); across processes `wait_until`
    blocks on the bus itself.
    """

    def __init__(self, bus: str, database: Any) -> None:
        self.port = BusPort(open_monitor(bus), Endpoint(database))
        self.seen: list[Seen] = []
        self._now: Callable[[], float] = lambda: 0.0
        self._task: Any = None

    def attach(self, scheduler: Scheduler, period_s: float) -> None:
        self._now = scheduler.now
        self._task = scheduler.every(period_s, self.pump, "hil monitor")

    def pump(self) -> int:
        got = self.port.receive()
        now = self._now()
        self.seen.extend(Seen(now, item) for item in got)
        return len(got)

    def wait_until(self, condition: Callable[[], bool], timeout: float) -> bool:
        """Block on the bus (real time) until `condition()` holds or `timeout` seconds passed."""
        deadline = time.monotonic() + timeout
        while not condition():
            left = deadline - time.monotonic()
            if left <= 0:
                return False
            msg = self.port.bus.recv(min(left, 0.1))
            if msg is not None:
                self.seen.append(Seen(time.monotonic(), self.port.endpoint.decode(msg)))
        return True

    def frames(self, name: str | None = None) -> list[Frame]:
        return [s.item for s in self.seen
                if isinstance(s.item, Frame) and (name is None or s.item.name == name)]

    def fires(self, number: int | None = None) -> list[Frame]:
        return [f for f in self.frames("SYS_Fire") if number is None or f.signals["GlobalId"] == number]

    @property
    def rejected(self) -> Counter[str]:
        return Counter(str(s.item.reason) for s in self.seen if isinstance(s.item, Rejected))

    def close(self) -> None:
        if self._task is not None:
            self._task.cancel()
        self.port.close()


# -- controller-side frame faults ------------------------------------------------------------


class FaultyPort:
    """A controller's port whose sent frames are dropped, repeated or damaged at random.

    Everything else is the real port's; a damaged frame has one bit flipped (the E2E CRC catches
    it at every receiver). `faults` counts what was done.
    """

    def __init__(self, port: BusPort, rng: random.Random, drop: float, duplicate: float,
                 corrupt: float) -> None:
        self._port = port
        self._rng = rng
        self.drop, self.duplicate, self.corrupt = drop, duplicate, corrupt
        self.faults: Counter[str] = Counter()

    def __getattr__(self, name: str) -> Any:
        return getattr(self._port, name)

    def __setattr__(self, name: str, value: Any) -> None:
        if name.startswith("_") or name in ("drop", "duplicate", "corrupt", "faults"):
            object.__setattr__(self, name, value)
        else:
            setattr(self._port, name, value)

    def send(self, name: str, signals: dict | None = None, *args: Any, **kwargs: Any) -> can.Message | None:
        msg = self._port.endpoint.encode(name, signals)
        rng = self._rng
        if rng.random() < self.drop:
            self.faults["dropped"] += 1
            return msg  # the node believes it went out, as on a real bus with a lost frame
        sent = msg
        if rng.random() < self.corrupt:
            data = bytearray(msg.data)
            data[rng.randrange(len(data))] ^= 1 << rng.randrange(8)
            sent = can.Message(arbitration_id=msg.arbitration_id, data=bytes(data),
                               is_extended_id=False, dlc=len(data))
            self.faults["corrupted"] += 1
        if rng.random() < self.duplicate:
            self.faults["duplicated"] += 1
            self._port.send_raw(sent, name, *args, **kwargs)
        return msg if self._port.send_raw(sent, name, *args, **kwargs) else None


def inject_port_faults(node: ControllerNode, *, drop: float = 0.0, duplicate: float = 0.0,
                       corrupt: float = 0.0, seed: int = 0) -> FaultyPort:
    """Wrap `node`'s port so its outgoing frames suffer the given probabilities."""
    faulty = FaultyPort(node.port, random.Random(f"hil/{node.name}/{seed}"), drop, duplicate, corrupt)
    node.port = faulty  # type: ignore[assignment]
    return faulty


# -- checks ----------------------------------------------------------------------------------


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


def recorded_log(paths: Iterable[str | Path]) -> RunLog:
    """The firings and events of one or more MCAP recordings (e.g. one per process) as a RunLog.

    Each process records on its own clock, so times of different files are not comparable. A
    damaged recording raises `plcnet.trace.CorruptRecording`.
    """
    log = RunLog()
    for path in paths:
        for record in TraceReader(path).records(NetFiring, CellEvent):
            time = record.time_ns / NS_PER_S
            if isinstance(record, NetFiring):
                log.firings.append(FiringRecord(time, record.controller, record.transition,
                                                record.global_id, frozenset(record.marking)))
            else:
                log.events.append(EventRecord(time, record.kind.value, record.node or "", record.text,
                                              tuple(sorted(record.fields.items()))))
    return log


def firing_sequence_problem(transitions: Iterable[str], net: Net) -> str | None:
    """Why `transitions` is not a firing sequence of `net` from its initial marking (gates free)."""
    engine = Engine(net, gates_free=True)
    for step, name in enumerate(transitions, 1):
        if not engine.is_fireable(name):
            return f"step {step}: {name} not fireable in marking {engine.format_marking()}"
        engine.fire(name)
    return None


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
        failed = getattr(node.port, "failed_sends", None)
        if failed:
            problems.append(f"{name}: frames not sent {dict(failed)}")
    return problems


def coordination_frames(log: RunLog, database: Any) -> Counter[str]:
    """Frames of each coordination kind (Report, Fire, Sync) sent, from a run with keep_frames."""
    names = {m.frame_id: m.name for m in database.messages}
    counts: Counter[str] = Counter()
    for _, _, msg in log.frames:
        name = names.get(msg.arbitration_id, "")
        kind = name.rsplit("_", 1)[-1]
        if kind in COORDINATION:
            counts[kind] += 1
    return counts


def coordination_floor(plan: CellPlan, fires: Mapping[str, int]) -> int:
    """The fewest frames the firings can cost: per coordinated firing one Report per machine
    participant and one Fire; per direct firing one request and one reply."""
    by_gid = {g.gid: g for g in plan.globals}
    return sum(count * (len(by_gid[gid].machines) + 1 if by_gid[gid].via is Via.COORDINATOR else 2)
               for gid, count in fires.items())
