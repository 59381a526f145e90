"""A listen-only node that keeps every frame it hears, on python-can's `Notifier`.

The monitor owns a bus of its own on the channel (`open_monitor`: it never sends) and is a
`can.Listener`: a `can.Notifier` thread hands it each frame, which it checks with an `Endpoint`
of no node (decoded, or rejected and why) and keeps. Across processes a test blocks in
`wait_until` until what it waits for was heard. In one process (`HilCell.monitor`) the run goes
on beside the notifier, so the cell calls `catch_up` whenever a run stops: afterwards the
monitor holds every frame that went over the bus until then, in order.
"""

from __future__ import annotations

import threading
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass

import can
from cantools.database.can import Database

from plcnet.fieldbus import Endpoint, Frame, Function, Rejected, open_monitor, system_message

POLL_S = 0.05  # how long the notifier's thread waits on the bus at a time (and `catch_up` at most)
FIRE = system_message(Function.FIRE)


def unheard(bus: can.BusABC, ids: set[int], timeout: float) -> set[int]:
    """The identifiers of `ids` no frame on `bus` carried within `timeout` seconds (a process on
    the bus is up once its cyclic frames come)."""
    deadline = time.monotonic() + timeout
    missing = set(ids)
    while missing and time.monotonic() < deadline:
        msg = bus.recv(timeout=0.2)
        if msg is not None:
            missing.discard(msg.arbitration_id)
    return missing


@dataclass(frozen=True)
class Seen:
    """One frame the monitor heard: its receive time stamp (python-can's, wall clock) and the
    frame decoded, or why it was rejected."""

    time: float
    item: Frame | Rejected

    @property
    def name(self) -> str | None:
        return self.item.name if isinstance(self.item, Frame) else None


class BusMonitor(can.Listener):
    """Everything heard on `bus` (an "INTERFACE:CHANNEL" spec), checked against `database`. Close it."""

    def __init__(self, bus: str | None, database: Database) -> None:
        self.endpoint = Endpoint(database)
        self._heard: list[Seen] = []
        self._changed = threading.Condition()  # re-entrant: a condition may read the monitor
        self._error: Exception | None = None
        self._bus = open_monitor(bus)
        self._notifier: can.Notifier | None = can.Notifier(self._bus, [self], timeout=POLL_S)

    # -- can.Listener --
    def on_message_received(self, msg: can.Message) -> None:
        item = self.endpoint.decode(msg)
        with self._changed:
            self._heard.append(Seen(msg.timestamp, item))
            self._changed.notify_all()

    def on_error(self, exc: Exception) -> None:
        """The bus failed under the notifier: kept for `wait_until` to raise, and raised again
        so the notifier's thread stops (a broken bus fails at once on every call)."""
        with self._changed:
            self._error = exc
            self._changed.notify_all()
        raise exc

    # -- waiting --
    def wait_until(self, condition: Callable[[], bool], timeout: float) -> bool:
        """Block until `condition()` holds (checked after every frame heard) or `timeout` seconds
        passed; whether it holds. A failure of the bus is raised here."""
        deadline = time.monotonic() + timeout
        with self._changed:
            while not condition():
                self._raise_error()
                left = deadline - time.monotonic()
                if left <= 0:
                    return False
                self._changed.wait(left)
            return True

    def catch_up(self) -> None:
        """Take in every frame that reached the monitor's bus so far, before answering.

        The notifier is stopped (its thread hands over the frame it holds, then ends), what is
        left on the bus is read here, and a new notifier takes over: the frames stay in order.
        """
        if self._notifier is None:
            return
        self._notifier.stop()
        while (msg := self._bus.recv(0)) is not None:
            self.on_message_received(msg)
        self._notifier = can.Notifier(self._bus, [self], timeout=POLL_S)

    def _raise_error(self) -> None:
        if self._error is not None:
            raise self._error

    # -- what was heard --
    @property
    def seen(self) -> list[Seen]:
        with self._changed:
            return list(self._heard)

    def frames(self, name: str | None = None) -> list[Frame]:
        return [s.item for s in self.seen
                if isinstance(s.item, Frame) and (name is None or s.item.name == name)]

    def fires(self, number: int | None = None) -> list[Frame]:
        """The coordinator's Fire frames (of global transition `number`, or all)."""
        return [f for f in self.frames(FIRE) if number is None or f.signals["GlobalId"] == number]

    @property
    def rejected(self) -> Counter[str]:
        return Counter(str(s.item.reason) for s in self.seen if isinstance(s.item, Rejected))

    # -- end --
    def stop(self) -> None:
        """What `can.Notifier.stop` calls on its listeners: nothing to flush, the bus stays open."""

    def close(self) -> None:
        notifier, self._notifier = self._notifier, None
        if notifier is not None:
            notifier.stop()
            self._bus.shutdown()

    def __enter__(self) -> BusMonitor:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
