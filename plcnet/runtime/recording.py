"""The bridge from controllers and devices to the MCAP recorder.

Every frame is recorded once, by the node that sent it (its tap), with the simulated or real time
of the scheduler, so a recording made on the simulated clock replays exactly. Frames decoded and
rejected are recorded by the node that received them. A device's Status that differs from its
last one (counter and CRC aside) is also recorded as its state (`/device/state`), where the
device sent it (not a node that sends its identifier without being it), and every
workpiece move and route step the plant reports as `/cell/workpieces`. Frames of senders in other processes
(controllers or firmware elsewhere on the bus) reach the recording through a `BusMonitor`; on a
bus other processes can reach, so do frames someone else sent with a local node's identifier
(`plcnet.runtime.foreign`), recorded as from an unknown sender.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable, Mapping
from typing import Any

import can
from cantools.database.can import Database

from plcnet.clock import WallStamps
from plcnet.control.stats import ON_TIME, ScanSummary, ScanTiming
from plcnet.fieldbus import Function, device_node, messages_by_id, open_monitor, parse_message_name
from plcnet.fieldbus.decoded import DecodedSignals
from plcnet.fieldbus.e2e import E2E_SIGNALS
from plcnet.fieldbus.simbus import WireFrame
from plcnet.net.engine import Firing
from plcnet.runtime.foreign import LocalEchoes
from plcnet.trace.recorder import Recorder
from plcnet.trace.records import WireTiming, WorkpieceStep, time_ns_of


class RecordingObserver:
    """An `Observer` (plcnet.control.observer) that writes to a `Recorder`."""

    def __init__(self, recorder: Recorder, database: Database, places: dict[str, tuple[str, ...]]) -> None:
        self.recorder = recorder
        self.database = database
        self.places = places  # controller -> its places in net order, for readable markings
        self._names = messages_by_id(database)
        self._status_of = _status_owners(database)  # a device's Status frame id -> its machine
        self._device_states: dict[str, dict[str, Any]] = {}
        self._decoded = DecodedSignals(database)  # cantools' decodes, remembered
        self.local_echoes: LocalEchoes | None = None  # told of every local send, on a shared bus

    def firing(self, time: float, node: str, firing: Firing, gid: str | None) -> None:
        order = self.places.get(node, ())
        marking = [p for p in order if p in firing.marking] if order else sorted(firing.marking)
        self.recorder.record_firing(
            node, firing.transition, marking, global_id=gid, commands=firing.commands, log_time=time
        )

    def gate(self, time: float, node: str, signal: str, value: bool) -> None:
        self.recorder.record_gate(node, signal, value, log_time=time)

    def event(self, time: float, kind: str, node: str, text: str, **fields: Any) -> None:
        """An event of one of the recorder's kinds (`plcnet.trace.records.EventKind`, which lists
        every kind the controllers log); any other kind is a ValueError, not hidden as "info"."""
        self.recorder.record_event(kind, node, text, log_time=time, **fields)

    def wire(self, frame: WireFrame) -> None:
        """A frame's timing on a timed simulated wire (`SimWire.on_arrival`), at its end."""
        self.recorder.write(WireTiming(
            time_ns_of(frame.timestamp), frame.arbitration_id, frame.is_extended_id, frame.sender,
            time_ns_of(frame.queued_at), time_ns_of(frame.started_at), frame.busy_s, frame.losses,
            frame.errors,
        ))

    def frame(self, time: float, node: str | None, direction: str, msg: can.Message) -> None:
        self.recorder.record_frame(msg, node=node, direction=direction, log_time=time)
        if direction == "tx" and self.local_echoes is not None:
            self.local_echoes.sent(msg)
        message = self._names.get(msg.arbitration_id)
        if message is not None and not msg.is_extended_id:
            try:
                plain = self._decoded.of(msg.arbitration_id, bytes(msg.data))
            except Exception:  # a frame we sent always decodes; a recorder never stops a run
                return
            if plain is None:
                return
            self.recorder.record_decoded(
                message.name, plain, frame_id=msg.arbitration_id, node=node, log_time=time,
            )
            machine = self._status_of.get(msg.arbitration_id)
            if machine is not None and node == device_node(machine):  # not a forgery of its Status
                self._device_status(time, machine, plain)

    def _device_status(self, time: float, machine: str, signals: dict[str, Any]) -> None:
        state = {k: v for k, v in signals.items() if k not in E2E_SIGNALS}
        if self._device_states.get(machine) != state:
            self._device_states[machine] = state
            self.recorder.record_device_state(machine, state, log_time=time)

    def workpiece(self, part: Any, location: str, time: float, step: Any = None) -> None:
        """A plant listener: a workpiece appeared, moved or left the cell, or its route grew.

        A route step (`plcnet.devices.route.RouteStep`) is recorded with every field, so the
        recording alone tells each part's route.
        """
        self.workpiece_moved(part.id, location, time, step, len(part.route), bool(part.left))

    def workpiece_moved(
        self, part_id: Any, location: str, time: float, step: Any, route_length: int, left: bool
    ) -> None:
        """`workpiece` with what it needs of the part as it is now (its route's length and
        whether it left): what a recorder in another process is handed."""
        if step is None:
            self.recorder.record_workpiece(part_id, location, log_time=time)
            return
        recorded = WorkpieceStep(
            step.operation, step.subtask, step.workplace, tuple(step.machines), step.program,
            route_length, left,
        )
        self.recorder.record_workpiece(part_id, location, step=recorded, log_time=time)

    def rejected(self, time: float, node: str, msg: can.Message, reason: str, detail: str) -> None:
        self.recorder.record_rejected(msg, node=node, reason=reason, detail=detail, log_time=time)

    def inputs(self, time: float, node: str, messages: list[can.Message], *,
               timing: ScanTiming = ON_TIME, stale: bool = False) -> None:
        self.recorder.record_inputs(
            node, messages, log_time=time, lateness=timing.lateness_s, skipped=timing.skipped,
            overrun=timing.overrun, stale=stale,
        )

    def scan_stats(self, time: float, summary: ScanSummary) -> None:
        self.recorder.record_scan_stats(
            summary.node, cycle_s=summary.cycle_s, scans=summary.scans,
            lateness_p50_s=summary.lateness_p50_s, lateness_p99_s=summary.lateness_p99_s,
            lateness_max_s=summary.lateness_max_s, overruns=summary.overruns,
            skipped=summary.skipped, log_time=time,
        )


def _status_owners(database: Database) -> dict[int, str]:
    """The frame id of every device's Status and its machine, found once (not per frame)."""
    owners: dict[int, str] = {}
    for frame_id, message in messages_by_id(database).items():
        parsed = parse_message_name(message.name)
        if parsed is not None and parsed.function is Function.STATUS:
            owners[frame_id] = parsed.owner
    return owners


class BusMonitor(can.Listener):
    """Records the frames that senders in other processes put on the bus, from a listening bus.

    Frames of the local nodes are recorded by their senders already, so their identifiers are
    skipped; the rest are recorded with the DBC sender as node and direction "rx". On a bus
    `shared` with other processes, a frame with a local identifier that is not a local node's own
    (`LocalEchoes`) is recorded too, direction "rx", with no node: someone else sent it. On a real clock
    each is stamped with when the bus received it (the message's timestamp: the kernel's receive
    time on SocketCAN, the send time on `virtual`), moved onto the run's clock, so a monitor thread
    kept from the interpreter for a while by the scans does not stamp what it catches up on late.
    On the simulated clock, or where a timestamp is missing or implausible, with `clock()` when the
    notifier's thread gets the frame.
    """

    ERROR_PAUSE_S = 0.1  # after a receive error, before the notifier tries the bus again
    LONGEST_WAIT_S = 30.0  # a received timestamp older than this (or in the future): a clock that stepped

    def __init__(
        self,
        spec: str | None,
        observer: RecordingObserver,
        clock: Callable[[], float],
        database: Database,
        local_senders: Iterable[str],
        *,
        realtime: bool = True,
        options: Mapping[str, Any] | None = None,
        shared: bool = False,
    ) -> None:
        """`options`: keywords its bus is opened with (`fd_options`: a cell's CAN FD data phase);
        `shared`: other processes can send on the bus (`shared_with_other_processes`)."""
        local = frozenset(local_senders)
        messages = messages_by_id(database)
        self.sender_of = {i: (m.senders[0] if m.senders else None) for i, m in messages.items()}
        self.skip = frozenset(i for i, sender in self.sender_of.items() if sender in local)
        self.echoes = LocalEchoes() if shared else None
        if self.echoes is not None:
            observer.local_echoes = self.echoes
        self.observer = observer
        self.clock = clock
        self.realtime = realtime
        self._wall = WallStamps(clock)
        self.frames = 0
        self.foreign = 0  # frames with a local identifier that someone else sent
        self.errors = 0  # receive errors (a bus that went away); the recording goes on without it
        self.bus = open_monitor(spec, **(options or {}))
        self._notifier = can.Notifier(self.bus, [self], timeout=0.1)

    @staticmethod
    def needed(database: Database, local_senders: Iterable[str]) -> bool:
        """Whether any sender of the cell's DBC runs elsewhere."""
        local = frozenset(local_senders)
        return any(m.senders and m.senders[0] not in local for m in database.messages)

    def on_message_received(self, msg: can.Message) -> None:
        if not msg.is_extended_id and msg.arbitration_id in self.skip:
            if self.echoes is not None:
                self._record_foreign(self.echoes.heard(msg, self.arrival(msg)))
            return
        node = None if msg.is_extended_id else self.sender_of.get(msg.arbitration_id)
        self.observer.frame(self.arrival(msg), node, "rx", msg)
        self.frames += 1

    def _record_foreign(self, found: list[tuple[float, can.Message]]) -> None:
        for stamp, msg in found:
            self.observer.frame(stamp, None, "rx", msg)
            self.frames += 1
            self.foreign += 1

    def arrival(self, msg: can.Message) -> float:
        """When `msg` reached the bus interface, on the run's clock (never later than now)."""
        now = self.clock()
        if not self.realtime or not msg.timestamp:
            return now
        stamp = self._wall.to_run(msg.timestamp)
        return stamp if now - self.LONGEST_WAIT_S <= stamp <= now else now

    def on_error(self, exc: Exception) -> None:
        """A bus that fails to receive is counted, not fatal: the run it records goes on."""
        self.errors += 1
        time.sleep(self.ERROR_PAUSE_S)

    def close(self) -> None:
        """Stop listening; the frames the bus received before now are recorded first (a node's
        last scans may have read them before the notifier's thread got to them)."""
        self._notifier.stop()
        try:
            while (msg := self.bus.recv(0)) is not None:
                self.on_message_received(msg)
        except (can.CanError, OSError, ValueError):
            self.errors += 1
        if self.echoes is not None:
            self._record_foreign(self.echoes.foreign(everything=True))
            self.observer.local_echoes = None
        self.bus.shutdown()
