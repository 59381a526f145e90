"""`/can/fate`: what the wire did to a frame its sender recorded, where a fault injector acted.

A sender's frame is on `/can/frames` as its node made it (that is what a replay compares the
node's re-execution with, byte for byte). A fault between the node and the wire (a test's or the
fuzzer's injector: `plcnet.testing.faulty_bus`) changes what the other nodes receive, and says so
here, at the send (`timestamp`: the time of the frame's record on `/can/frames`), one record per
thing done to it, in the order it was done:

- the frame fields of the frame as sent (`id`, `extended`, ..., `data`) and `node`, its sender:
  which record of `/can/frames` this is the fate of;
- `fate`: `lost` (dropped, or its node was bus-off: no receiver got it), `corrupted` (the wire
  carried `carried`, its bytes damaged, instead), `duplicated` (an extra copy went on the wire at
  `at`, carrying what the frame carried: its sent bytes, or the damaged ones after a `corrupted`)
  or `delayed` (held back: it went on the wire at `at`, not at its send);
- `carried`: the damaged bytes (`corrupted` only, else null); `at`: a copy's or a delayed frame's
  time on the wire (`duplicated` and `delayed` only, else null; never before the send).

A frame without fate records went on the wire once, as sent. Nothing here excuses what a replay
checks: readers must have read the frames as the wire carried them, and a fate of no recorded
frame, or one that contradicts what was read, is a divergence (`plcnet.runtime.replay_views`).
"""

from __future__ import annotations

import base64
import binascii
from dataclasses import dataclass
from typing import Any, ClassVar, Self

from plcnet.trace.records.base import (
    RecordError,
    TraceRecord,
    field,
    json_object,
    one_of,
    optional_text,
    time_json,
    timestamp,
)
from plcnet.trace.records.bus import FRAME_FIELDS, RawFrame
from plcnet.trace.schemas import BYTES, OPTIONAL_NAME, TIME, Topic, object_schema

LOST, CORRUPTED, DUPLICATED, DELAYED = "lost", "corrupted", "duplicated", "delayed"
FATES = frozenset({LOST, CORRUPTED, DUPLICATED, DELAYED})
TIMED = frozenset({DUPLICATED, DELAYED})  # the fates with a time on the wire (`at`)

CAN_FATE = Topic(
    "/can/fate",
    "plcnet.FrameFate",
    object_schema(
        "plcnet.FrameFate",
        "What the wire did to a frame on /can/frames (lost, corrupted, duplicated, delayed)",
        {
            **FRAME_FIELDS,
            "node": {**OPTIONAL_NAME, "description": "the sender (as on /can/frames)"},
            "fate": {"enum": sorted(FATES)},
            "carried": {"anyOf": [BYTES, {"type": "null"}],
                        "description": "corrupted: the bytes the wire carried"},
            "at": {"anyOf": [TIME, {"type": "null"}],
                   "description": "duplicated: the copy's time on the wire; delayed: its delivery"},
        },
    ),
)


@dataclass(frozen=True, slots=True)
class FrameFate(TraceRecord):
    """One thing the wire did to `frame` (as sent by `node`, at `time_ns`): see the module docstring."""

    TOPIC: ClassVar[Topic] = CAN_FATE

    frame: RawFrame
    node: str | None
    fate: str
    carried: bytes | None = None
    at_ns: int | None = None

    @property
    def time_ns(self) -> int:
        return self.frame.time_ns

    def on_wire(self) -> RawFrame:
        """The frame the wire carried: the damaged bytes of a corruption, else the frame as sent;
        at `at` for a copy or a delayed frame."""
        frame = self.frame
        if self.carried is not None:
            frame = RawFrame(frame.time_ns, frame.frame_id, frame.extended, frame.remote, frame.error,
                             frame.fd, frame.brs, frame.esi, frame.dlc, self.carried, frame.channel)
        if self.at_ns is not None and self.at_ns != frame.time_ns:
            frame = RawFrame(self.at_ns, frame.frame_id, frame.extended, frame.remote, frame.error,
                             frame.fd, frame.brs, frame.esi, frame.dlc, frame.data, frame.channel)
        return frame

    def describe(self) -> str:
        """The fate in words (without the frame)."""
        if self.fate == CORRUPTED and self.carried is not None:
            return f"corrupted to [{self.carried.hex(' ')}]"
        if self.at_ns is not None:
            late = (self.at_ns - self.time_ns) / 1e6
            return f"{self.fate}, on the wire {late:.3f} ms after its send"
        return self.fate

    def to_json(self) -> dict[str, Any]:
        return {
            **self.frame.to_json(), "node": self.node, "fate": self.fate,
            "carried": None if self.carried is None else base64.b64encode(self.carried).decode(),
            "at": None if self.at_ns is None else time_json(self.at_ns),
        }

    @classmethod
    def from_json(cls, data: Any) -> Self:
        data = json_object(data)
        frame = RawFrame.from_json(data)
        fate = one_of(data, "fate", FATES)
        carried = field(data, "carried")
        if carried is not None:
            if type(carried) is not str:
                raise RecordError(f"field 'carried' is {carried!r}, not base64 or null")
            try:
                carried = binascii.a2b_base64(carried, strict_mode=True)
            except binascii.Error as exc:
                raise RecordError(f"field 'carried' is not base64: {exc}") from None
        at_ns = None if field(data, "at") is None else timestamp(data, "at")
        record = cls(frame, optional_text(data, "node"), fate, carried, at_ns)
        record.check()
        return record

    def check(self) -> None:
        """The fields a fate must have, and only those (a RecordError otherwise)."""
        if (self.carried is not None) != (self.fate == CORRUPTED):
            raise RecordError("a corrupted fate, and only that, says the bytes the wire carried")
        if self.carried is not None and (len(self.carried) != len(self.frame.data) or
                                         self.carried == self.frame.data):
            raise RecordError("the bytes a corrupted frame carried must differ from the sent ones, "
                              "at the same length")
        if (self.at_ns is not None) != (self.fate in TIMED):
            raise RecordError("a duplicated or delayed fate, and only those, says when it was on the wire")
        if self.at_ns is not None and self.at_ns < self.time_ns:
            raise RecordError("a frame is on the wire at or after its send, not before")
