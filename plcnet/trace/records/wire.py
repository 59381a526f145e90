"""Records of a timed simulated wire (plcnet-sim): when each frame was queued, won the bus, ended.

- `/can/wire` (`WireTiming`): one per frame that crossed a plcnet-sim wire with a bitrate, at the
  time its last bit passed (`timestamp`): `id`, `extended`, `node` (its sender), `queued` (when its
  node queued it) and `started` (when it won the idle wire, its last attempt), `busy` (seconds of
  wire it took, error frames and resends included), `losses` (arbitrations it lost while it
  waited) and `errors` (attempts an injected error destroyed).

Its latency is `timestamp - queued`; a window's bus load is the busy time inside it. A recording
on an ideal wire, python-can's virtual bus or SocketCAN has no such records: there the wire's
timing is not known to plcnet (`plcnet trace` estimates the load from the frames instead).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar, Self

from plcnet.trace.records.base import (
    RecordError,
    TraceRecord,
    boolean,
    count,
    integer,
    json_object,
    number,
    optional_text,
    time_json,
    timestamp,
)
from plcnet.trace.schemas import OPTIONAL_NAME, TIME, Topic, object_schema

CAN_WIRE = Topic(
    "/can/wire",
    "plcnet.WireTiming",
    object_schema(
        "plcnet.WireTiming",
        "One frame on a timed simulated wire: queued, won arbitration, last bit passed (timestamp)",
        {
            "timestamp": TIME,
            "id": {"type": "integer", "minimum": 0, "description": "arbitration id"},
            "extended": {"type": "boolean"},
            "node": {**OPTIONAL_NAME, "description": "the sender"},
            "queued": {**TIME, "description": "when its node queued it"},
            "started": {**TIME, "description": "when it won the idle wire (its last attempt)"},
            "busy": {"type": "number", "minimum": 0,
                     "description": "seconds of wire it took, error frames and resends included"},
            "losses": {"type": "integer", "minimum": 0, "description": "arbitrations lost while it waited"},
            "errors": {"type": "integer", "minimum": 0, "description": "attempts an error destroyed"},
        },
    ),
)


@dataclass(frozen=True, slots=True)
class WireTiming(TraceRecord):
    """A frame's time on the wire (see the module docstring); `time_ns` is when it ended."""

    TOPIC: ClassVar[Topic] = CAN_WIRE

    time_ns: int
    frame_id: int
    extended: bool
    node: str | None
    queued_ns: int
    started_ns: int
    busy_s: float
    losses: int
    errors: int

    @property
    def latency_ns(self) -> int:
        """From queued to its last bit."""
        return self.time_ns - self.queued_ns

    def to_json(self) -> dict[str, Any]:
        return {
            "timestamp": time_json(self.time_ns), "id": self.frame_id, "extended": self.extended,
            "node": self.node, "queued": time_json(self.queued_ns), "started": time_json(self.started_ns),
            "busy": self.busy_s, "losses": self.losses, "errors": self.errors,
        }

    @classmethod
    def from_json(cls, data: Any) -> Self:
        data = json_object(data)
        record = cls(
            timestamp(data), integer(data, "id"), boolean(data, "extended"), optional_text(data, "node"),
            timestamp(data, "queued"), timestamp(data, "started"), number(data, "busy"),
            count(data, "losses"), count(data, "errors"),
        )
        if not record.queued_ns <= record.started_ns <= record.time_ns or record.busy_s < 0:
            raise RecordError("a frame's times must run queued <= started <= timestamp, busy >= 0")
        return record
