"""`plcnet-sim`: a simulated CAN wire as a python-can interface, with the timing of a real bus.

`can.Bus(interface="plcnet-sim", channel="cell", bitrate=500000)` in any python-can program opens
a node on the wire named "cell" (python-can finds the interface through the `can.interface` entry
point). Unlike python-can's `virtual` bus, which hands every receiver its own deep copy at once:

- a frame is copied once, when it is sent, and that one immutable `WireFrame` is what every
  receiver gets (receivers must not change it; nothing in plcnet does);
- each receiver keeps only the frames its acceptance filters (`can_filters`, python-can's form)
  pass, as a CAN controller's hardware filter does, so a node never even sees the others' frames;
- delivery follows the wire: one frame on it at a time, lasting its actual bits (stuff bits
  included, `plcnet.fieldbus.bits`) at `bitrate`; when the wire falls idle the lowest identifier
  among the frames waiting wins arbitration, and each sender's frames go in the order it sent
  them; a frame reaches the receivers when its last bit has passed. `bitrate=0` is an ideal wire:
  every frame arrives the instant it is sent, as on `virtual`.
- an injected error (`SimWire.inject_errors`) destroys a frame on the wire: it costs the frame's
  bits and an error frame, then the sender retransmits it through arbitration again, as a real
  CAN controller does; the receivers never see the destroyed copy.

Each delivered frame carries its timing: `queued_at` (sent by its node), `started_at` (won the
wire), `timestamp` (its end, when receivers got it), on the wire's clock.

Time: given a `plcnet.clock.Scheduler` (as plcnet's simulated runs do) the wire is a discrete-event
model on the scheduler: a frame ends at a scheduled instant, and `on_arrival` hooks run then (the
event-driven scans' wake-ups). Without one, the wire runs on the monotonic clock and catches up
whenever a node sends or receives. A wire is shared by name through `SimWire.named` (as `virtual`
shares a channel name in one process), or passed to each bus as `wire=`.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, ClassVar

import can

from plcnet.clock import RealClock, Scheduler, Task
from plcnet.fieldbus.bits import ERROR_FRAME_BITS, frame_duration
from plcnet.fieldbus.bus import take_queued

DEFAULT_BITRATE = 500_000
MAX_BITRATE = 1_000_000  # classic CAN's nominal rate
MAX_DATA_BITRATE = 8_000_000  # CAN FD's data phase (ISO 11898-2 SIC transceivers)
LAST_AT_AN_INSTANT = 1 << 62  # scheduler rank: after every scan and timer due at the same time
DURATIONS_KEPT = 1 << 16  # frame contents whose wire time is remembered (then forgotten, all at once)
STANDARD_MASK, EXTENDED_MASK = 0x7FF, 0x1FFFFFFF


class WireFrame(can.Message):
    """A frame as the wire delivered it: shared by every receiver, with its timing on the wire:
    when its node queued it, when it won the idle wire (its last attempt), its `timestamp` when its
    last bit passed; `busy_s` the wire time it took (error frames and resends included), `losses`
    the arbitrations it lost while it waited, `errors` the attempts an error destroyed."""

    __slots__ = ("busy_s", "errors", "key", "losses", "origin", "queued_at", "sender", "started_at")

    def __init__(self, msg: can.Message, queued_at: float, sender: str | None, channel: Any) -> None:
        # What `can.Message.__init__(..., check=False)` sets, set here directly: every frame on
        # the wire is made here, and the copy of its data is the one copy it ever gets.
        self.timestamp = queued_at
        self.arbitration_id = msg.arbitration_id
        self.is_extended_id = msg.is_extended_id
        self.is_remote_frame = remote = msg.is_remote_frame
        self.is_error_frame = msg.is_error_frame
        self.channel = channel
        self.is_fd = msg.is_fd
        self.is_rx = True
        self.bitrate_switch = msg.bitrate_switch
        self.error_state_indicator = msg.error_state_indicator
        self.data = bytearray() if remote else bytearray(msg.data)
        self.dlc = msg.dlc
        self.key = arbitration_key(msg)
        self.queued_at = queued_at
        self.started_at = queued_at
        self.sender = sender
        self.origin = msg  # the message its node sent (held until the frame arrives)
        self.busy_s = 0.0
        self.losses = 0
        self.errors = 0


@dataclass(frozen=True)
class WireStats:
    """What the wire carried: frames delivered, error frames, arbitration losses (a frame that had
    to wait while another frame won the idle wire), and the seconds it was busy."""

    frames: int
    errors: int
    arbitration_losses: int
    busy_s: float


class _Acceptance:
    """A receiver's hardware filter, from python-can's `can_filters` (None: everything)."""

    def __init__(self, filters: can.typechecking.CanFilters | None) -> None:
        self.all = not filters
        self.ids: set[tuple[int, bool]] = set()  # exact (id, extended) matches, the usual case
        self.masks: list[tuple[int, int, bool | None]] = []
        for f in filters or ():
            extended = f.get("extended")
            mask = f["can_mask"]
            if extended is not None and mask == (EXTENDED_MASK if extended else STANDARD_MASK):
                self.ids.add((f["can_id"] & mask, bool(extended)))
            else:
                self.masks.append((f["can_id"], mask, extended))

    def accepts(self, msg: can.Message) -> bool:
        if self.all or (msg.arbitration_id, msg.is_extended_id) in self.ids:
            return True
        for can_id, mask, extended in self.masks:
            if extended is not None and extended != msg.is_extended_id:
                continue
            if (msg.arbitration_id ^ can_id) & mask == 0:
                return True
        return False


def bit_rate(value: Any, name: str, low: int, high: int) -> int:
    """A bit rate as a whole number of bit/s within [low, high] (python-can's configuration files
    give it as text); anything else is a ValueError naming it, as `can.Bus(...)` reports a bad
    argument, not a wire whose frames take negative or no time."""
    try:
        rate = int(value) if not isinstance(value, float) or value.is_integer() else None
    except (TypeError, ValueError):
        rate = None
    if isinstance(value, bool) or rate is None or not low <= rate <= high:
        raise ValueError(f"{name} {value!r}: must be a whole number of bit/s from {low} to {high}"
                         + (" (0: an ideal wire)" if low == 0 else ""))
    return rate


def arbitration_key(msg: can.Message) -> int:
    """The frame's arbitration field bit by bit as one number: the lowest key wins.

    Base frame: identifier, RTR, IDE (dominant), then nothing (zeros: it has won or lost by its
    IDE bit). Extended: the first 11 identifier bits, SRR and IDE (recessive), the other 18, RTR.
    So a base data frame beats an extended frame that shares its first 11 bits, and a data frame
    beats a remote frame of the same identifier."""
    rtr = 1 if msg.is_remote_frame else 0
    if msg.is_extended_id:
        ident = msg.arbitration_id
        return ((ident >> 18) << 2 | 0b11) << 19 | (ident & 0x3FFFF) << 1 | rtr
    return (msg.arbitration_id << 2 | rtr << 1) << 19


@dataclass(slots=True)
class _Transmission:
    frame: WireFrame
    sender: SimBus
    end: float
    destroyed: bool


class SimWire:
    """One simulated CAN wire: its nodes, the frames waiting, the one on the wire, its clock."""

    _named: ClassVar[dict[str, SimWire]] = {}
    _named_lock: ClassVar[threading.Lock] = threading.Lock()

    def __init__(
        self,
        bitrate: int = DEFAULT_BITRATE,
        scheduler: Scheduler | None = None,
        *,
        data_bitrate: int | None = None,
        name: str = "plcnet-sim",
    ) -> None:
        bitrate = bit_rate(bitrate, "bitrate", 0, MAX_BITRATE)
        if data_bitrate is not None:
            data_bitrate = bit_rate(data_bitrate, "data_bitrate", max(bitrate, 1), MAX_DATA_BITRATE)
        self.name = name
        self.bitrate = bitrate
        self.data_bitrate = data_bitrate
        self.scheduler = scheduler
        self._clock = scheduler.clock if scheduler is not None else RealClock()
        self._lock = threading.RLock()
        self._nodes: list[SimBus] = []
        # Who receives a frame of (identifier, extended, sender), found once: the nodes and their
        # filters change only when a node joins, leaves or sets its filters.
        self._routes: dict[tuple[int, bool, SimBus], list[SimBus]] = {}
        self._idle_at = 0.0  # when the wire is free for the next frame
        self._on_wire: _Transmission | None = None
        self._start_armed = False
        # Nodes with frames waiting to send, and the last that began to wait: when it is the only
        # one, it has the wire next without a look at every node.
        self._waiting = 0
        self._last_waiting: SimBus | None = None
        self._errors_due: list[list[int | None]] = []  # [frame id or None for any, how many]
        self._frames = self._error_frames = self._losses = 0
        self._busy_s = 0.0
        self._durations: dict[tuple[Any, ...], float] = {}
        self.on_arrival: list[Callable[[WireFrame], None]] = []
        # The wire's two recurring events, queued again each time (at most one of each is queued).
        self._start_task = Task(self._start, None, "wire arbitration", rank=LAST_AT_AN_INSTANT)
        self._end_task = Task(self._end, None, "wire frame end", rank=LAST_AT_AN_INSTANT)
        # They only move frames and wake receivers, whose scans run later: no run stops at them.
        self._start_task.settles = self._end_task.settles = False

    @classmethod
    def named(cls, name: str, bitrate: int, data_bitrate: int | None = None) -> SimWire:
        """The wire of that name in this process (made on first use, forgotten with its last
        node), so that separate `can.Bus(...)` calls with one channel share it, as on `virtual`."""
        with cls._named_lock:
            wire = cls._named.get(name)
            if wire is None:
                wire = cls._named[name] = SimWire(bitrate, data_bitrate=data_bitrate, name=name)
            elif wire.bitrate != bitrate:
                raise ValueError(f"wire {name!r} runs at {wire.bitrate} bit/s, not {bitrate}")
            return wire

    def join(self, bus: SimBus) -> None:
        with self._lock:
            self._nodes.append(bus)
            self._routes.clear()

    def routes_changed(self) -> None:
        """A node set its acceptance filters."""
        with self._lock:
            self._routes.clear()

    def leave(self, bus: SimBus) -> None:
        with self._lock:
            if bus in self._nodes:
                self._nodes.remove(bus)
            self._routes.clear()
            if bus.tx:
                self._waiting -= 1
                bus.tx.clear()
            empty = not self._nodes
        if empty:
            with SimWire._named_lock:
                if SimWire._named.get(self.name) is self:
                    del SimWire._named[self.name]

    def now(self) -> float:
        return self._clock.now()

    @property
    def stats(self) -> WireStats:
        return WireStats(self._frames, self._error_frames, self._losses, self._busy_s)

    def inject_errors(self, count: int = 1, frame_id: int | None = None) -> None:
        """Destroy the next `count` transmissions (of `frame_id`, or of any frame) with an error."""
        with self._lock:
            self._errors_due.append([frame_id, count])

    # -- the wire's events ----------------------------------------------------------------------

    def send(self, bus: SimBus, msg: can.Message) -> None:
        with self._lock:
            self.catch_up()
            frame = WireFrame(msg, self.now(), bus.node, self.name)
            if self.bitrate == 0:
                self._deliver(frame, bus)
                return
            if not bus.tx:
                self._waiting += 1
                self._last_waiting = bus
            bus.tx.append(frame)
            if self._on_wire is None:
                self._start_soon()

    def _start_soon(self) -> None:
        """Start the next transmission once every node has sent what it sends at this instant
        (on a scheduler: after every task due now), so frames sent together arbitrate together."""
        if self.scheduler is None:
            self._start()
        elif not self._start_armed:
            self._start_armed = True
            self.scheduler.again(self._start_task, self.now())

    def _start(self) -> None:
        with self._lock:
            self._start_armed = False
            if self._on_wire is not None:
                return
            if not self._waiting:
                return
            sender = self._last_waiting
            if self._waiting == 1 and sender is not None and sender.tx:  # the usual case: one waits
                frame = sender.tx[0]
                start = max(self._idle_at, frame.queued_at)
            else:
                heads = [node for node in self._nodes if node.tx]
                if not heads:
                    return
                if len(heads) == 1:  # one frame waits, and it has the wire when free
                    sender = heads[0]
                    frame = sender.tx[0]
                    start = max(self._idle_at, frame.queued_at)
                else:
                    frame, sender, start = self._arbitrate(heads)
            frame.started_at = start
            duration = self._duration(frame)
            destroyed = self._destroyed(frame)
            if destroyed:
                duration += ERROR_FRAME_BITS / self.bitrate
                self._error_frames += 1
                frame.errors += 1
            frame.busy_s += duration
            self._busy_s += duration
            self._idle_at = start + duration
            self._on_wire = _Transmission(frame, sender, self._idle_at, destroyed)
            if self.scheduler is not None:
                self.scheduler.again(self._end_task, self._idle_at)

    def _arbitrate(self, heads: list[SimBus]) -> tuple[WireFrame, SimBus, float]:
        """The frame that wins the wire among the first frames of the nodes `heads`, its sender,
        and when it starts: when the wire is free and a frame waits; every frame waiting by then
        competes, and each that loses counts an arbitration loss."""
        start = max(self._idle_at, min(node.tx[0].queued_at for node in heads))
        ready = [node for node in heads if node.tx[0].queued_at <= start]
        sender = min(ready, key=lambda node: (node.tx[0].key, node.tx[0].queued_at))
        frame = sender.tx[0]
        self._losses += len(ready) - 1
        for node in ready:
            if node is not sender:
                node.tx[0].losses += 1
        return frame, sender, start

    def _duration(self, frame: WireFrame) -> float:
        """The frame's time on the wire; remembered by content, since a cell sends the same few
        hundred frames (a status, a heartbeat and its counter values) again and again."""
        key = (frame.arbitration_id, frame.is_extended_id, frame.is_remote_frame, frame.is_error_frame,
               frame.is_fd, frame.bitrate_switch, frame.dlc, bytes(frame.data))
        duration = self._durations.get(key)
        if duration is None:
            if len(self._durations) >= DURATIONS_KEPT:
                self._durations.clear()
            duration = self._durations[key] = frame_duration(frame, self.bitrate, self.data_bitrate)
        return duration

    def _destroyed(self, frame: WireFrame) -> bool:
        for due in self._errors_due:
            if due[0] is None or due[0] == frame.arbitration_id:
                due[1] = int(due[1] or 0) - 1
                if not due[1]:
                    self._errors_due.remove(due)
                return True
        return False

    def _end(self) -> None:
        with self._lock:
            done, self._on_wire = self._on_wire, None
            if done is None:
                return
            if not done.destroyed:  # a destroyed frame stays first in its sender's queue: resent
                queue = done.sender.tx
                if queue and queue[0] is done.frame:  # (a sender that left: gone)
                    queue.popleft()
                    if not queue:
                        self._waiting -= 1
                done.frame.timestamp = done.end
                self._deliver(done.frame, done.sender)
            self._start()

    def _deliver(self, frame: WireFrame, sender: SimBus) -> None:
        self._frames += 1
        route = (frame.arbitration_id, frame.is_extended_id, sender)
        receivers = self._routes.get(route)
        if receivers is None:
            receivers = self._routes[route] = [
                node for node in self._nodes
                if (node is not sender or node.receive_own_messages) and node.acceptance.accepts(frame)
            ]
        for node in receivers:
            node.rx.append(frame)
        for hook in self.on_arrival:
            hook(frame)
        frame.origin = frame

    def catch_up(self) -> None:
        """Without a scheduler: complete every transmission whose end has passed by now."""
        if self.scheduler is not None:
            return
        with self._lock:
            while self._on_wire is not None and self._on_wire.end <= self.now():
                self._end()

    def next_end(self) -> float | None:
        """When the frame on the wire ends (None: the wire is idle)."""
        return None if self._on_wire is None else self._on_wire.end


class SimBus(can.BusABC):
    """One node on a `SimWire` (python-can interface `plcnet-sim`)."""

    def __init__(
        self,
        channel: Any = "plcnet-sim",
        can_filters: can.typechecking.CanFilters | None = None,
        *,
        bitrate: int | None = DEFAULT_BITRATE,
        data_bitrate: int | None = None,
        wire: SimWire | None = None,
        receive_own_messages: bool = False,
        node: str | None = None,
        **kwargs: Any,
    ) -> None:
        if wire is None:
            rate = bit_rate(DEFAULT_BITRATE if bitrate is None else bitrate, "bitrate", 0, MAX_BITRATE)
            fast = None if data_bitrate is None else bit_rate(data_bitrate, "data_bitrate", max(rate, 1),
                                                                MAX_DATA_BITRATE)
            wire = SimWire.named(str(channel), rate, fast)
        self.wire = wire
        self.node = node  # who sends through it, if said: a frame's sender on the wire
        self.channel_info = node or f"plcnet-sim node on {self.wire.name}"
        self.receive_own_messages = receive_own_messages
        self.acceptance = _Acceptance(None)
        self.rx: deque[WireFrame] = deque()
        self.tx: deque[WireFrame] = deque()
        self._open = True
        super().__init__(channel=self.wire.name, can_filters=can_filters, **kwargs)
        self.wire.join(self)

    def _apply_filters(self, filters: can.typechecking.CanFilters | None) -> None:
        self.acceptance = _Acceptance(filters)
        self.wire.routes_changed()
        self._is_filtered = True  # python-can's flag: filtered before the queue, as in a kernel

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        if not self._open:
            raise can.CanOperationError("the bus is shut down")
        self.wire.send(self, msg)

    def drain(self, limit: int | None = None) -> list[WireFrame]:
        """Every frame received and not read yet (at most `limit`), without waiting: what
        `recv(0)` would return one call at a time, taken at once (`BusPort.receive` uses it)."""
        if not self.rx:
            self.wire.catch_up()
        return take_queued(self.rx, limit)

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        if not self.rx:
            self.wire.catch_up()
        if self.rx:
            return self.rx.popleft(), True
        if timeout is None or timeout > 0:
            deadline = None if timeout is None else time.monotonic() + timeout
            while not self.rx and (deadline is None or time.monotonic() < deadline):
                end = self.wire.next_end()
                pause = 0.001 if end is None else max(0.0, end - self.wire.now())
                if deadline is not None:
                    pause = min(pause, max(0.0, deadline - time.monotonic()))
                time.sleep(pause)
                self.wire.catch_up()
            if self.rx:
                return self.rx.popleft(), True
        return None, True

    def shutdown(self) -> None:
        if self._open:
            self._open = False
            self.wire.leave(self)
        super().shutdown()
