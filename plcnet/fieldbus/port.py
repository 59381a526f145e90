"""A node's connection to the bus: one python-can bus and one Endpoint, used from a PLC scan.

The scan must never block on the bus: `poll` drains what has arrived with `recv(0)`, and `send`
gives up after a timeout and counts the failure instead of hanging on a full queue.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterable
from typing import Any

import can
from cantools.database.can import Database

from plcnet.fieldbus.bus import open_bus, send_with_timeout
from plcnet.fieldbus.endpoint import Endpoint, Frame, Rejected, Value
from plcnet.fieldbus.wire import Wire

DEFAULT_SEND_TIMEOUT = 0.05  # seconds; a healthy bus takes microseconds


class BusPort:
    """Owns a bus and the endpoint of one node (or of no node: a monitor or a test)."""

    def __init__(
        self,
        bus: can.BusABC,
        endpoint: Endpoint,
        send_timeout: float = DEFAULT_SEND_TIMEOUT,
        owns_bus: bool = True,
    ) -> None:
        self.bus = bus
        self.endpoint = endpoint
        self.send_timeout = send_timeout
        self.owns_bus = owns_bus
        self.failed_sends: Counter[str] = Counter()  # message name -> frames that did not go out
        self.last_send_error: str | None = None
        self.sent = 0
        self.wire: Wire | None = None  # in-process wake-ups (plcnet.fieldbus.wire), if any
        self.filters: tuple[dict[str, Any], ...] | None = None  # acceptance filters (`accept_only`)
        self._software_filter: frozenset[int] | None = None  # standard ids, where the bus has none

    def accept_only(self, frame_ids: Iterable[int]) -> None:
        """Receive only these 11-bit identifiers: the node's acceptance filter, as a CAN
        controller's hardware filter, so the node never checks or decodes a frame it does not read.

        The filters go to the bus (python-can's `can_filters`; kernel `CAN_RAW_FILTER`s on
        SocketCAN, the receiver's filter on plcnet-sim). Where python-can would filter in software
        instead (the virtual bus), the port filters as it drains: python-can's `recv(0)` gives up
        at the first frame its filters refuse, which would leave the frames behind it unread. The
        port checks the identifiers as it drains on a filtering bus too: a kernel filter applies
        from when it is set, and frames the socket queued before that (a slow start) are not the
        node's to read.
        """
        ids = frozenset(frame_ids)
        if not ids:
            raise ValueError("a node that reads no identifier would receive every frame")
        self.filters = tuple({"can_id": i, "can_mask": 0x7FF, "extended": False} for i in sorted(ids))
        self.bus.set_filters(list(self.filters))
        if not getattr(self.bus, "_is_filtered", False):  # python-can's flag: filtered before the queue
            self.bus.set_filters(None)
        self._software_filter = ids

    @classmethod
    def open(
        cls,
        database: Database,
        node: str | None = None,
        spec: str | None = None,
        send_timeout: float = DEFAULT_SEND_TIMEOUT,
        counter_gap: int = 1,
        **bus_kwargs: Any,
    ) -> BusPort:
        """Open the bus named by `spec` (see `open_bus`) for `node` of `database`."""
        endpoint = Endpoint(database, node, counter_gap)
        return cls(open_bus(spec, **bus_kwargs), endpoint, send_timeout)

    def send(
        self, name: str, signals: dict[str, Value] | None = None, wake: bool = True
    ) -> can.Message | None:
        """Encode and send message `name`; the frame sent, or None when it could not be sent.

        `wake=False` for frames that only refresh what receivers know (see `plcnet.fieldbus.wire`).
        """
        msg = self.endpoint.encode(name, signals)
        return msg if self.send_raw(msg, name, wake) else None

    def send_raw(self, msg: can.Message, name: str = "raw", wake: bool = True) -> bool:
        """Send a frame as it is (replay, fault injection); False, counted, when it did not go."""
        error = send_with_timeout(self.bus, msg, self.send_timeout)
        if error is not None:
            self.failed_sends[name] += 1
            self.last_send_error = error
            return False
        self.sent += 1
        if self.wire is not None:
            self.wire.sent(msg, wake)
        return True

    def receive(self, limit: int | None = None) -> list[Frame | Rejected]:
        """Every frame that has arrived (at most `limit`), checked, without waiting for more."""
        results: list[Frame | Rejected] = []
        decode = self.endpoint.decode
        accepted = self._software_filter
        drain = getattr(self.bus, "drain", None)  # a bus that hands over its queue at once
        if drain is not None:
            while limit is None or len(results) < limit:
                batch = drain(None if limit is None else limit - len(results))
                if not batch:
                    break
                for msg in batch:
                    if accepted is None or not (msg.is_extended_id or msg.arbitration_id not in accepted):
                        results.append(decode(msg))
            return results
        recv = self.bus.recv
        while limit is None or len(results) < limit:
            msg = recv(0)
            if msg is None:
                break
            if accepted is not None and (msg.is_extended_id or msg.arbitration_id not in accepted):
                continue
            results.append(decode(msg))
        return results

    def discard(self) -> list[can.Message]:
        """Take every frame that has arrived off the bus unread (those the acceptance filter
        passes, none checked or decoded): what queued while the node was not running is stale,
        and a queue the kernel overflowed meanwhile would read as senders' skipped counters."""
        accepted = self._software_filter
        drain = getattr(self.bus, "drain", None)
        if drain is not None:
            queued = drain(None)
        else:
            queued = []
            while (msg := self.bus.recv(0)) is not None:
                queued.append(msg)
        return [msg for msg in queued
                if accepted is None or not (msg.is_extended_id or msg.arbitration_id not in accepted)]

    def poll(self, limit: int | None = None) -> list[Frame]:
        """The frames that arrived and passed every check; rejected ones are only counted."""
        return [item for item in self.receive(limit) if isinstance(item, Frame)]

    def close(self) -> None:
        if self.owns_bus:
            self.bus.shutdown()

    def __enter__(self) -> BusPort:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
