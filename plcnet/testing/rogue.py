"""A node that means harm on a cell's bus, for the adversarial tests of the secured frames.

It sends what an attacker with a laptop on the service port can: well-formed frames of the cell's
DBC (the right identifiers, valid CRC-8, each of the 16 alive-counter values), as classic frames,
as secured-looking FD frames with a made-up MAC, or signed with a key that is not the cell's. In
`burst` mode it does what issue 17 describes: whenever a participant reports its part of a global
transition enabled, a Fire (and a Release) of that round with every counter value, and now and
then every machine's Command and every device's Status with every counter value. In `sparse` mode
it sends one such frame at a time, spread over the identifiers, too few to be an intrusion. It
also plays a recording's frames onto the bus at their recorded times (`play`).

Given the run's observer, every frame it puts on the bus is on record (`/can/frames`, direction
"rx", node `ROGUE`), as a bus monitor records a node outside the run: a recording must hold every
frame the nodes read, or `replay --verify` cannot prove the run.
"""

from __future__ import annotations

import itertools
import random
from collections.abc import Iterable
from functools import partial

import can
from cantools.database.can import Database

from plcnet.clock import Scheduler
from plcnet.control.observer import Observer
from plcnet.fieldbus import Endpoint, Function, function_of
from plcnet.fieldbus.secoc import FRESHNESS_BYTES, MAC_BYTES, Authenticator, clock_ticks, secured_length

POLL_S = 0.01
FORMS = ("classic", "forged_mac", "wrong_key")
ROGUE_SEQ = 0x77  # the command sequence number of every rogue Command
ROGUE = "ROGUE"  # the node its frames are recorded as sent by


class RogueNode:
    """A rogue node on `bus` (its own; it sends on it and reads every frame from it); `observer`:
    where each frame it sent goes on record."""

    def __init__(self, database: Database, bus: can.BusABC, scheduler: Scheduler, *, mode: str = "burst",
                 period_s: float = 0.6, seed: int = 17, wrong_key: bytes = b"\x5a" * 16,
                 observer: Observer | None = None) -> None:
        if mode not in ("burst", "sparse"):
            raise ValueError(f"mode {mode!r}")
        self.database = database
        self.bus = bus
        self.scheduler = scheduler
        self.mode = mode
        self.observer = observer
        self.endpoint = Endpoint(database)  # every message, unsecured: its payloads are well formed
        self.signer = Authenticator(wrong_key)
        self.rng = random.Random(seed)
        self.forms = itertools.cycle(FORMS)
        self.sent: list[can.Message] = []
        self._lengths = {m.frame_id: m.length for m in database.messages}
        self._names = {m.frame_id: m.name for m in database.messages}
        self.targets = [m.name for m in database.messages
                        if function_of(m.name) in (Function.COMMAND, Function.STATUS, Function.FIRE,
                                                   Function.RELEASE)]
        self._sparse = itertools.cycle(self.targets)
        self._tasks = [scheduler.every(POLL_S, self._poll, "rogue poll"),
                       scheduler.every(period_s, self._periodic, "rogue periodic", start=2 * POLL_S)]

    def stop(self) -> None:
        """Send nothing more, and close its bus once what it sent has left it: each frame it sent is
        on record, so each must reach the wire (a simulated wire's node keeps a queue; a real bus's
        frames are the kernel's or the interface's once sent)."""
        for task in self._tasks:
            task.cancel()
        if getattr(self.bus, "tx", None):
            self._tasks = [self.scheduler.after(POLL_S, self.stop, "rogue leaving")]
            return
        self.close()

    def close(self) -> None:
        """Close its bus now (frames still queued on a simulated wire are lost)."""
        for task in self._tasks:
            task.cancel()
        self.bus.shutdown()

    # -- what it sends ---------------------------------------------------------------------------

    def frames(self, name: str, signals: dict[str, object], counters: Iterable[int] = range(16)) -> None:
        """`name` with `signals`, once for each counter value, in the next form."""
        form = next(self.forms)
        for counter in counters:
            self.endpoint.continue_counters({name: counter})
            classic = self.endpoint.encode(name, signals)  # type: ignore[arg-type]
            self._send(self._dress(classic, form))

    def _dress(self, classic: can.Message, form: str) -> can.Message:
        frame_id, payload = classic.arbitration_id, bytes(classic.data)
        if form == "classic":
            return classic
        if form == "wrong_key":
            data = self.signer.seal(frame_id, payload)
        else:
            length = secured_length(len(payload))
            fresh = clock_ticks().to_bytes(FRESHNESS_BYTES, "big")
            data = (payload.ljust(length - FRESHNESS_BYTES - MAC_BYTES, b"\0") + fresh
                    + self.rng.randbytes(MAC_BYTES))
        return can.Message(arbitration_id=frame_id, data=data, is_extended_id=False, is_fd=True,
                           dlc=len(data))

    def _send(self, msg: can.Message) -> None:
        if _send(self.bus, msg, self.scheduler, self.observer):
            self.sent.append(msg)

    def _poll(self) -> None:
        while (msg := self.bus.recv(0)) is not None:
            if self.mode != "burst" or msg.is_extended_id or msg.arbitration_id not in self._lengths:
                continue
            name = self._names[msg.arbitration_id]
            if function_of(name) is not Function.REPORT:
                continue
            signals = self.database.get_message_by_frame_id(msg.arbitration_id).decode(
                bytes(msg.data)[: self._lengths[msg.arbitration_id]], decode_choices=False)
            if signals.get("State") != 1:
                continue
            round_ = {"GlobalId": signals["GlobalId"], "Sequence": signals["Sequence"]}
            fire = next(n for n in self._names.values() if function_of(n) is Function.FIRE)
            release = next(n for n in self._names.values() if function_of(n) is Function.RELEASE)
            self.frames(fire, round_)
            self.frames(release, {**round_, "Reason": 1})

    def _periodic(self) -> None:
        if self.mode == "sparse":
            name = next(self._sparse)
            self.frames(name, self._signals(name), counters=(self.rng.randrange(16),))
            return
        for name in self.targets:
            if function_of(name) in (Function.COMMAND, Function.STATUS):
                self.frames(name, self._signals(name))

    def _signals(self, name: str) -> dict[str, object]:
        function = function_of(name)
        if function is Function.COMMAND:
            return {"Code": self.rng.randrange(1, 8), "Seq": ROGUE_SEQ}
        if function is Function.STATUS:
            return {"State": 2, "Seq": ROGUE_SEQ}  # done, for a command nobody gave
        return {"GlobalId": self.rng.randrange(1, 7), "Sequence": self.rng.randrange(1, 4)}


def _send(bus: can.BusABC, msg: can.Message, scheduler: Scheduler, observer: Observer | None) -> bool:
    """Send `msg` (never blocking for long) and put it on record; whether it went."""
    try:
        bus.send(msg, timeout=0.05)
    except can.CanError:
        return False
    if observer is not None:
        observer.frame(scheduler.now(), ROGUE, "rx", msg)
    return True


def play(frames: Iterable[tuple[float, can.Message]], bus: can.BusABC, scheduler: Scheduler,
         offset: float = 0.0, observer: Observer | None = None) -> list[can.Message]:
    """Put recorded frames onto `bus` at their recorded times (+ `offset`), as `replay --bus` does,
    each on record with `observer`; the list fills with the frames sent."""
    sent: list[can.Message] = []

    def send(msg: can.Message) -> None:
        if _send(bus, msg, scheduler, observer):
            sent.append(msg)

    for time, msg in frames:
        scheduler.at(time + offset, partial(send, msg), "rogue replay")
    return sent
