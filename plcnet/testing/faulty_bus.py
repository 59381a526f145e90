"""Controller-side frame faults: a python-can bus that sends through another one, badly.

Devices have their own fault plans (`plcnet.devices.faults`); controllers do not, so a test wraps
a controller's bus in a `FaultyBus`: its outgoing frames are lost, repeated or damaged at random
(seeded), everything else (receiving, filters, state, shutdown) is the wrapped bus's. The node
never knows: a lost frame looks sent, as on a real bus, and a damaged one has one bit flipped,
which the E2E CRC catches at every receiver.

What it did to each frame goes on record as that frame's fate (`/can/fate`,
`plcnet.trace.records.FrameFate`) once a recording is attached (`record_fates`): the sender's own
record keeps the frame as its node made it, and `replay --verify` gives the other nodes (and the
re-executed devices) the frame as the wire carried it.
"""

from __future__ import annotations

import random
from collections import Counter
from collections.abc import Callable

import can
from can.typechecking import CanFilters

from plcnet.control.node import ControllerNode
from plcnet.trace.records import FrameFate, RawFrame, TraceRecord, time_ns_of
from plcnet.trace.records.fate import CORRUPTED, DUPLICATED, LOST


class PassThroughBus(can.BusABC):
    """A bus that is another bus: every call goes to `bus`, and shutting it down shuts that down.

    A subclass changes what it needs (`FaultyBus`: `send`). Filters set here are the wrapped
    bus's, so they filter where it does (in its kernel or hardware, or in python-can).
    """

    def __init__(self, bus: can.BusABC) -> None:
        self.bus = bus
        self.channel_info = f"{type(self).__name__} over {bus.channel_info}"
        self._can_protocol = bus.protocol
        super().__init__(channel=bus.channel_info, can_filters=bus.filters)  # keeps them as they are

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self.bus.send(msg, timeout)

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        return self.bus.recv(timeout), True  # the wrapped bus filtered it already

    def _apply_filters(self, filters: CanFilters | None) -> None:
        self.bus.set_filters(filters)

    @property
    def state(self) -> can.BusState:
        return self.bus.state

    @state.setter
    def state(self, new_state: can.BusState) -> None:
        self.bus.state = new_state

    def fileno(self) -> int:
        return self.bus.fileno()

    def flush_tx_buffer(self) -> None:
        self.bus.flush_tx_buffer()

    def shutdown(self) -> None:
        if self._is_shutdown:
            return
        super().shutdown()
        self.bus.shutdown()


class FaultyBus(PassThroughBus):
    """Sends each frame through the wrapped bus, or drops, repeats or damages it with the given
    probabilities (drawn from `rng`, in that order per frame). `faults` counts what was done;
    `node` is the sender as its frames are recorded (what a fate on record names)."""

    def __init__(self, bus: can.BusABC, rng: random.Random, drop: float = 0.0, duplicate: float = 0.0,
                 corrupt: float = 0.0, node: str | None = None) -> None:
        self.rng = rng
        self.drop, self.duplicate, self.corrupt = drop, duplicate, corrupt
        self.faults: Counter[str] = Counter()
        self.node = node
        self._write: Callable[[TraceRecord], None] | None = None
        self._clock: Callable[[], float] | None = None
        super().__init__(bus)

    def record_fates(self, write: Callable[[TraceRecord], None], clock: Callable[[], float]) -> None:
        """From now on, each thing done to a frame is written (`write`, a recorder's) as its fate,
        stamped `clock()` at the send: the time its sender recorded it (the sender's scheduler)."""
        self._write, self._clock = write, clock

    def fate(self, msg: can.Message, fate: str, carried: can.Message | None = None,
             at: float | None = None) -> None:
        """Say on record what the wire did to `msg` (a no-op without a recording)."""
        if self._write is None or self._clock is None:
            return
        now = time_ns_of(self._clock())
        self._write(FrameFate(RawFrame.from_message(msg, now), self.node, fate,
                              None if carried is None else bytes(carried.data),
                              None if at is None else time_ns_of(at)))

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        rng = self.rng
        if rng.random() < self.drop:
            self.faults["dropped"] += 1
            self.fate(msg, LOST)
            return  # no error: the sender believes it went out, as with a frame lost on the wire
        sent = self.damaged(msg) if rng.random() < self.corrupt and msg.data else msg
        if rng.random() < self.duplicate:
            self.faults["duplicated"] += 1
            self.fate(msg, DUPLICATED, at=self._now())
            self.bus.send(sent, timeout)
        self.bus.send(sent, timeout)

    def damaged(self, msg: can.Message) -> can.Message:
        """`msg` with one bit flipped, counted and on record."""
        sent = flip_a_bit(msg, self.rng)
        self.faults["corrupted"] += 1
        self.fate(msg, CORRUPTED, sent)
        return sent

    def _now(self) -> float:
        return 0.0 if self._clock is None else self._clock()


def flip_a_bit(msg: can.Message, rng: random.Random) -> can.Message:
    """A copy of `msg` with one bit of its data flipped (drawn from `rng`)."""
    data = bytearray(msg.data)
    data[rng.randrange(len(data))] ^= 1 << rng.randrange(8)
    return can.Message(timestamp=msg.timestamp, arbitration_id=msg.arbitration_id, data=bytes(data),
                       is_extended_id=msg.is_extended_id, dlc=len(data))


def inject_port_faults(node: ControllerNode, *, drop: float = 0.0, duplicate: float = 0.0,
                       corrupt: float = 0.0, seed: int = 0) -> FaultyBus:
    """Wrap `node`'s bus so its outgoing frames suffer the given probabilities; the wrapper (its
    `faults` count what it did). The node's port owns it and shuts it down with the bus inside."""
    faulty = FaultyBus(node.port.bus, random.Random(f"hil/{node.name}/{seed}"), drop, duplicate, corrupt,
                       node=node.name)
    node.port.bus = faulty
    return faulty
