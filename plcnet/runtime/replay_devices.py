"""The emulated devices of a recording re-executed: a device's frame is proved where it was sent.

Where the run emulated its machines in its own process on the simulated clock (metadata
`emulation`: the machines, their firmware cycle and fault plans as they ran; the cell's seed is in
the attached cell file), the replay builds that emulator again on a clock of its own, with its own
simulated wire (the cell's bit rate on `plcnet-sim`, an ideal wire for `virtual`), and walks each
recorded instant in file order, which is the order things happened in: another node's frame goes
on the wire from its sender when its turn comes, at the float the sender's scheduler had (its scan
or heartbeat grid point; a scan woken late by a device sends at the device's time, so it is due
in the past here too and runs next), and each record of the devices is awaited, their tasks
running until they produce it. So each device receives what it received when it received it, and
what it sends is compared with the recording, stream by stream and in order: every frame it sent
(time and bytes), `/device/state` and `/cell/workpieces`. The first difference is a `Divergence`
(time, node, topic, expected, found); something the devices did that the record lacks shows at the
next recorded time after it (at the last one it is not held against them: a run stops in the
middle of an instant). A frame with fates on record (`/can/fate`: a fault injector between its
sender and the wire) goes on the replay's wire as the run's wire carried it: not at all (lost),
with its damaged bytes, once more at its copy's time, or at its delivery (delayed); its sender's
port tells the in-process wake-ups of the frame as sent, as the run's did (a damaged copy, a
different frame, wakes nobody on a timed wire).

A part of a rotated recording begins with the devices' saved state in its `/snapshot`
(`Emulator.saved`); `end_state()` is where the devices ended. Where a device was real or in
another process, or the clock was real (when a frame reached a device is not on record), there is
nothing to re-execute: the device frames stay the inputs they are for the controllers' replay
(`replayers` gives none).
"""

from __future__ import annotations

import json
from collections import deque
from collections.abc import Mapping, Sequence
from typing import Any

import can

from plcnet.clock import Scheduler, Task
from plcnet.control.stepping import StepClock
from plcnet.devices.emulator import EMULATION, Emulator
from plcnet.devices.faults import FaultPlan
from plcnet.errors import InputError
from plcnet.fieldbus import Function, bus_node, device_node, function_of
from plcnet.fieldbus.e2e import E2E_SIGNALS
from plcnet.fieldbus.simbus import SimBus, SimWire
from plcnet.fieldbus.wire import Wire
from plcnet.runtime.cellrun import SIM_INTERFACE
from plcnet.runtime.recording import RecordingObserver
from plcnet.runtime.replay import ReplayContext
from plcnet.runtime.replay_base import Divergence, Replayer, frame_key, message_key
from plcnet.runtime.replay_views import wire_fates
from plcnet.runtime.wording import plural
from plcnet.trace.records import (
    NS_PER_S,
    RESTART_PART,
    CanFrame,
    DeviceState,
    FrameFate,
    Snapshot,
    TraceRecord,
    WireTiming,
    Workpiece,
    WorkpieceStep,
    time_ns_of,
)
from plcnet.trace.records.fate import CORRUPTED, DELAYED, DUPLICATED, LOST
from plcnet.trace.replay import seconds

KINDS: tuple[type[TraceRecord], ...] = (DeviceState, Workpiece)  # read besides the controllers' kinds
FRAMES, STATES, WORKPIECES = CanFrame.TOPIC.topic, DeviceState.TOPIC.topic, Workpiece.TOPIC.topic
WIRE = WireTiming.TOPIC.topic
BUSY_TOLERANCE_S = 1e-12  # a frame's wire time, as the record's encoding keeps it
GRID_SNAP_S = 1e-6  # a recorded time this close to a sender's grid point is that point
HALF_NS = 0.5e-9  # what a recorded time may differ from the run's float


def replayers(context: ReplayContext) -> list[Replayer]:
    """The device re-execution of this recording, where it has one to re-execute."""
    recipe = emulation(context)
    return [] if recipe is None else [DeviceReplay(context, recipe)]


def emulation(context: ReplayContext) -> dict[str, Any] | None:
    """The recorded emulation, where the devices can be re-executed (see the module docstring)."""
    run = context.run
    text = run.metadata.get(EMULATION)
    interface = run.bus.partition(":")[0]
    if not text or not run.emulated or run.clock != "sim" or interface not in ("virtual", SIM_INTERFACE):
        return None
    local = {bus_node(n) for n in run.nodes} | {device_node(m) for m in run.emulated}
    if any(m.senders and m.senders[0] not in local for m in context.database.messages):
        return None  # a sender elsewhere: its frames were monitored at arrival, not sent here
    try:
        recipe = json.loads(text)
        machines = [str(m) for m in recipe["machines"]]
        recipe["faults"] = {str(m): FaultPlan.from_json(recipe["faults"][m]) for m in machines}
        recipe["cycle_s"] = float(recipe["cycle_s"])
    except (ValueError, KeyError, TypeError) as exc:
        raise InputError(f"metadata {EMULATION!r} is not an emulation this plcnet rebuilds: {exc}",
                         run.path) from None
    unknown = [m for m in machines if m not in context.cell.machine_names]
    if unknown:
        raise InputError(f"metadata {EMULATION!r}: machine(s) {', '.join(unknown)} not in the attached cell",
                         run.path)
    recipe["machines"] = machines
    return recipe


class _Sink:
    """Where the replayed devices' observer writes: what they sent, their states, the workpieces."""

    def __init__(self) -> None:
        self.frames: dict[str, deque[tuple[int, can.Message]]] = {}
        self.states: dict[str, deque[DeviceState]] = {}
        self.workpieces: deque[Workpiece] = deque()
        self.wire: deque[WireTiming] = deque()

    def write(self, record: TraceRecord) -> None:
        """A frame's timing on the replay's wire (`RecordingObserver.wire`)."""
        if isinstance(record, WireTiming):
            self.wire.append(record)

    def record_frame(self, msg: can.Message, node: str | None = None, direction: str | None = None,
                     log_time: float | None = None) -> None:
        self.frames.setdefault(str(node), deque()).append((time_ns_of(log_time or 0.0), msg))

    def record_decoded(self, *_args: Any, **_kwargs: Any) -> None:
        """The decode is `DecodedView`'s to check."""

    def record_device_state(self, machine: str, state: Mapping[str, object], *,
                            log_time: float | None = None) -> None:
        self.states.setdefault(machine, deque()).append(
            DeviceState(time_ns_of(log_time or 0.0), machine, dict(state)))

    def record_workpiece(self, workpiece: str | int, position: str, *, step: WorkpieceStep | None = None,
                         log_time: float | None = None) -> None:
        self.workpieces.append(Workpiece(time_ns_of(log_time or 0.0), workpiece, position, step))


class DeviceReplay:
    """The recorded emulation rebuilt and stepped through the recording (a `Replayer`)."""

    kinds = KINDS

    def __init__(self, context: ReplayContext, recipe: Mapping[str, Any]) -> None:
        run, cell = context.run, context.cell
        self.context = context
        self.describe = context.describe
        saved = context.device_states or None
        start = float(saved["emulator"]["time"]) if saved else 0.0
        self.clock = StepClock(start)
        self.scheduler = Scheduler(self.clock)
        timed = run.bus.partition(":")[0] == SIM_INTERFACE and cell.bus.bitrate > 0
        self.wire = SimWire(cell.bus.bitrate if timed else 0, self.scheduler, name="replay",
                            data_bitrate=cell.bus.data_bitrate)
        self.wakes = Wire(deferred=timed)
        if timed:
            self.wire.on_arrival.append(self.wakes.arrived)
        self.sink = _Sink()
        self.observer = RecordingObserver(self.sink, context.database, {})  # type: ignore[arg-type]
        # Each frame's queueing, arbitration and end on the replay's wire, against `/can/wire`.
        self.wire_timed = timed and run.metadata.get("wire_timing") == "recorded"
        if self.wire_timed:
            self.wire.on_arrival.append(self.observer.wire)
            self.kinds = (*KINDS, WireTiming)
        self.emulator = Emulator(
            cell, self.scheduler, only=recipe["machines"], faults=recipe["faults"], cycle_s=recipe["cycle_s"],
            database=context.database, wire=self.wakes, bus_factory=lambda: SimBus(wire=self.wire),
        )
        self.nodes = {device_node(name): name for name in self.emulator.nodes}
        if context.secure is not None:  # a secured run's firmware signs and checks (replay_secoc)
            switch = cell.bus.data_bitrate is not None  # its FD frames at the data bit rate, as the run's
            for name, node in self.emulator.nodes.items():
                node.port.endpoint.secure(context.secure(device_node(name)), switch)
        self.senders: dict[str, SimBus] = {}
        # Where each controller's scan and heartbeat grids begin: its start, or its last restart.
        self.origins: dict[str, float] = dict(context.origins)
        self.held: dict[str, list[Task]] = {}  # a sender's copies and delayed frames still to send
        try:
            self.emulator.add_tap(self._tap)
            self.emulator.plant.listeners.append(self.observer.workpiece)
            if saved:
                self._restore(saved)
            self.emulator.start()
        except (KeyError, TypeError, ValueError) as exc:
            self.close()
            raise InputError(f"the /snapshot's device state does not fit the emulation: {exc!r}",
                             run.path) from None
        # The recording's frames are sent as by tasks created after the devices' (as the run's
        # controllers were): at one float, after the devices' cyclic tasks.
        self.rank = self.scheduler.new_rank()
        self.counts = {"frames": 0, "states": 0, "workpieces": 0, "timings": 0}

    def _restore(self, saved: Mapping[str, Any]) -> None:
        """Continue from the snapshot, the recorder's memory of each last state included."""
        self.emulator.restore(saved)
        for name, node in self.emulator.nodes.items():
            last = node.last_status_sent
            signals = self.describe.signals(last) if last is not None else {}
            if signals:  # the observer records a state only where it changed
                known = self.observer._device_states
                known[name] = {k: v for k, v in signals.items() if k not in E2E_SIGNALS}

    def _tap(self, machine: str, direction: str, msg: can.Message, time: float) -> None:
        if direction == "tx":
            self.observer.frame(time, device_node(machine), "tx", msg)

    # -- the recording's frames on the replay's wire -----------------------------------------

    def _exact(self, record: CanFrame, heartbeat: bool) -> float:
        """The float the sender's scheduler had: its scan or heartbeat grid point, if it is one."""
        t = seconds(record.time_ns)
        origin = self.origins.get(str(record.node))
        if origin is None:
            return t
        plan = self.context.plan
        period = plan.heartbeat_s if heartbeat else plan.controller(str(record.node)).cycle_s
        grid = origin + round((t - origin) / period) * period
        return grid if abs(grid - t) <= GRID_SNAP_S else t

    def _inject(self, record: CanFrame, fates: list[FrameFate] | None = None) -> list[bool]:
        """Put the recorded frame on the wire from its sender at the float its scheduler had (a
        task run late, woken by what a device did, sends at the device's time: then it is due
        in the past here too, and runs next), as the wire carried it (`fates`); a list that holds
        True once it is sent."""
        msg = record.to_message()
        name = self.describe.name(msg)
        heartbeat = name is not None and function_of(name) is Function.HEARTBEAT
        sender = self.senders.get(str(record.node))
        if sender is None:
            node = str(record.node)  # on the wire a controller sends as its DBC node, as in the run
            wire_name = bus_node(node) if node in self.context.run.nodes else node
            sender = self.senders[node] = SimBus(wire=self.wire, node=wire_name)

        sent: list[bool] = []
        now, later = _on_wire(msg, fates or ())
        exact = self._exact(record, heartbeat)
        sent_at = self.context.sent.take(str(record.node), record.time_ns, record.frame) \
            if self.context.sent is not None else None
        if sent_at is not None and time_ns_of(sent_at) == record.time_ns:
            exact = sent_at  # the float its re-executed controller sent it at
        for at_ns, copy in later:  # held by the injector on the sender's port (gone if it restarts)
            # the float the run's injector had: the send's, its delay later (the record's nanoseconds
            # would order it wrongly against what other nodes sent at that instant's float)
            at = exact + (at_ns - record.time_ns) / NS_PER_S
            if time_ns_of(at) != at_ns:
                at = seconds(at_ns)
            task = self.scheduler.at(at, lambda copy=copy: sender.send(copy), "replayed copy", rank=self.rank)
            held = self.held.setdefault(str(record.node), [])
            held[:] = [t for t in held if not t.runs]  # those not yet sent
            held.append(task)

        def send() -> None:
            for copy in now:
                sender.send(copy)
            # As the run's ports: heartbeats only refresh, they wake nobody; nor does a frame of a
            # node with no port here (recorded "rx", a rogue's): it passed no in-process wire.
            if not heartbeat and record.direction == "tx":
                self.wakes.sent(msg)
            sent.append(True)

        self.scheduler.at(exact, send, "replayed frame", rank=self.rank)
        return sent

    # -- one recorded time -------------------------------------------------------------------

    def step(self, records: Sequence[TraceRecord]) -> Divergence | None:
        """The records of one recorded time in their file order, which is the order things happened
        in: a device's record is awaited (its tasks run until it is produced), another node's frame
        goes on the wire when its turn comes (after the device work of its instant before it)."""
        time_ns = records[0].time_ns
        at = seconds(time_ns)
        self.scheduler.run(until=at - HALF_NS)
        divergence = self._overdue(time_ns)
        fates, _ = wire_fates(records)  # a fate of no frame: the input views' divergence
        timings: list[WireTiming] = []  # compared once the instant has run (the wire ends it)
        for index, record in enumerate(records):
            if divergence is not None:
                return divergence
            if isinstance(record, WireTiming):
                timings.append(record)
            elif isinstance(record, CanFrame) and not (record.direction == "tx"
                                                       and record.node in self.nodes):
                # Up to the send only: what comes later at that instant (the wire's arbitration,
                # after every task of the instant) waits for the instant's other frames, as in the run.
                sent = self._inject(record, fates.get(index))
                self.scheduler.run(stop=lambda sent=sent: bool(sent))
            elif isinstance(record, Snapshot) and record.part == RESTART_PART:
                for name in record.controllers:  # its port closed: what it held back is gone
                    for task in self.held.pop(name, ()):
                        task.cancel()
                    old = self.senders.pop(name, None)
                    if old is not None:  # and what waited for the wire (the frame on it ends)
                        old.shutdown()
                    started = record.live.get(name, {}).get("started_at")
                    self.origins[name] = float(started) if started is not None else at
            elif isinstance(record, CanFrame | DeviceState | Workpiece):
                produced = self._stream(record)
                if not produced:
                    self.scheduler.run(until=at + HALF_NS, stop=lambda produced=produced: bool(produced))
                divergence = self._match(record)
        if divergence is None:
            self.scheduler.run(until=at + HALF_NS)  # the rest of the instant
            if self.wire_timed:
                divergence = self._match_wire(time_ns, timings)
        return divergence

    def _match_wire(self, time_ns: int, timings: list[WireTiming]) -> Divergence | None:
        """The frames that ended on the replay's wire by this recorded time, each with the timing
        on record, in order; one the record lacks, or one it has that the wire did not end then,
        is a divergence."""
        produced = self.sink.wire
        for record in timings:
            got = produced.popleft() if produced and produced[0].time_ns == record.time_ns else None
            if got is None or not _same_timing(got, record):
                return Divergence(seconds(record.time_ns), record.node or "wire", WIRE, _timing(got),
                                  _timing(record))
            self.counts["timings"] += 1
        if produced and produced[0].time_ns <= time_ns:
            got = produced[0]
            return Divergence(seconds(got.time_ns), got.node or "wire", WIRE, _timing(got), "nothing")
        return None

    def _stream(self, record: CanFrame | DeviceState | Workpiece) -> deque[Any]:
        """Where the replay puts what it produces of the record's kind (and node)."""
        sink = self.sink
        if isinstance(record, CanFrame):
            return sink.frames.setdefault(str(record.node), deque())
        if isinstance(record, DeviceState):
            return sink.states.setdefault(record.machine, deque())
        return sink.workpieces

    def finish(self, truncated: bool) -> Divergence | None:
        """What the devices did at the last recorded time and the record lacks is not held against
        them: a run stops in the middle of an instant."""
        return None

    def summary(self) -> str:
        """What the re-execution compared."""
        c = self.counts
        return (f"{', '.join(self.nodes)} re-executed: {plural(c['frames'], 'frame')} they sent "
                f"(time and bytes), {plural(c['states'], 'device state')} and "
                f"{plural(c['workpieces'], 'workpiece move')}, each as on record"
                + (f"; the wire's timing of {plural(c['timings'], 'frame')} (/can/wire) too"
                   if self.wire_timed else ""))

    def end_state(self, at: float | None = None) -> dict[str, Any]:
        """The devices' saved state (`Emulator.saved`, as JSON reads it) where the replay ended,
        or at run time `at` (the next part's snapshot): taken there as a rotation takes it, after
        the timers due then and before the devices' cyclic tasks of that instant."""
        if at is not None and at >= self.clock.now():
            taken: list[bool] = []
            self.scheduler.at(at, lambda: taken.append(True), "snapshot")
            self.scheduler.run(until=at, stop=lambda: bool(taken))
        return json.loads(json.dumps(self.emulator.saved()))

    def close(self) -> None:
        self.emulator.close()
        for bus in self.senders.values():
            bus.shutdown()
        self.senders.clear()

    # -- comparing -----------------------------------------------------------------------------

    def _overdue(self, time_ns: int) -> Divergence | None:
        """The earliest thing the devices did before this recorded time that the record lacks."""
        heads: list[tuple[int, int, str, str, str]] = []  # at one time a frame before what it shows
        for node, frames in self.sink.frames.items():
            if frames and frames[0][0] < time_ns:
                heads.append((frames[0][0], 0, node, FRAMES, self.describe.frame(frames[0][1])))
        for machine, states in self.sink.states.items():
            if states and states[0].time_ns < time_ns:
                heads.append((states[0].time_ns, 1, machine, STATES, _state(states[0])))
        pieces = self.sink.workpieces
        if pieces and pieces[0].time_ns < time_ns:
            heads.append((pieces[0].time_ns, 2, "plant", WORKPIECES, _workpiece(pieces[0])))
        if not heads:
            return None
        when, _, node, topic, expected = min(heads)
        return Divergence(seconds(when), node, topic, expected, "nothing")

    def _match(self, record: TraceRecord) -> Divergence | None:
        at = seconds(record.time_ns)
        if isinstance(record, CanFrame):
            frames = self.sink.frames.get(str(record.node))
            got = frames.popleft() if frames and frames[0][0] == record.time_ns else None
            if got is None or message_key(got[1]) != frame_key(record.frame):
                expected = "nothing" if got is None else self.describe.frame(got[1])
                return Divergence(at, str(record.node), FRAMES, expected, self.describe.raw(record.frame))
            self.counts["frames"] += 1
            return None
        if isinstance(record, DeviceState):
            states = self.sink.states.get(record.machine)
            state = states.popleft() if states and states[0].time_ns == record.time_ns else None
            if state is None or _plain(state.state) != _plain(record.state):
                return Divergence(at, record.machine, STATES, _state(state), _state(record))
            self.counts["states"] += 1
            return None
        assert isinstance(record, Workpiece)
        pieces = self.sink.workpieces
        piece = pieces.popleft() if pieces and pieces[0].time_ns == record.time_ns else None
        if piece is None or _plain(piece.to_json()) != _plain(record.to_json()):
            return Divergence(at, "plant", WORKPIECES, _workpiece(piece), _workpiece(record))
        self.counts["workpieces"] += 1
        return None


def _same_timing(a: WireTiming, b: WireTiming) -> bool:
    return (a.time_ns, a.frame_id, a.extended, a.node, a.queued_ns, a.started_ns, a.losses, a.errors) == (
        b.time_ns, b.frame_id, b.extended, b.node, b.queued_ns, b.started_ns, b.losses, b.errors
    ) and abs(a.busy_s - b.busy_s) <= BUSY_TOLERANCE_S


def _timing(record: WireTiming | None) -> str:
    if record is None:
        return "nothing"
    sender = record.node or "a device"
    return (f"frame 0x{record.frame_id:X} of {sender} queued at t={seconds(record.queued_ns):.6f} s, on the "
            f"wire from t={seconds(record.started_ns):.6f} s to t={seconds(record.time_ns):.6f} s (busy "
            f"{record.busy_s * 1e6:.3f} us, {record.losses} arbitration losses, {record.errors} errors)")


def _on_wire(msg: can.Message, fates: Sequence[FrameFate]) -> tuple[list[can.Message],
                                                                  list[tuple[int, can.Message]]]:
    """What the wire carried of `msg` at its send, and later (time in ns, frame), after its fates:
    the same message object where it carried the frame as sent (a wake-up follows the sent object)."""
    carried = msg
    now: list[can.Message] = [] if fates and fates[0].fate in (LOST, DELAYED) else [msg]
    later: list[tuple[int, can.Message]] = []
    for fate in fates:
        if fate.fate == CORRUPTED:
            carried = fate.on_wire().to_message(is_rx=False)
            now = [carried]
        elif fate.fate in (DUPLICATED, DELAYED):
            copy = carried if fate.fate == DUPLICATED else msg
            if fate.at_ns == fate.time_ns:
                now.append(copy)
            else:
                later.append((fate.at_ns or 0, copy))
    return now, later


def _plain(value: Any) -> str:
    """A JSON value as the recording keeps it, comparable."""
    return json.dumps(value, sort_keys=True)


def _state(record: DeviceState | None) -> str:
    return "nothing" if record is None else f"state {_plain(record.state)}"


def _workpiece(record: Workpiece | None) -> str:
    if record is None:
        return "nothing"
    step = "" if record.step is None else f" after {record.step.operation} (step {record.step.step})"
    return f"workpiece {record.workpiece} at {record.position}{step}"


__all__ = ["KINDS", "DeviceReplay", "emulation", "replayers"]
