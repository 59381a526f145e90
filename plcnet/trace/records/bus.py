"""Records of the bus: frames as seen, decoded, rejected, and the raw input image of each scan.

- `/can/frames` (`CanFrame`): every CAN frame as seen on the bus, once per frame on the wire: the
  frame fields (`timestamp`, `id`, `extended`, `remote`, `error`, `fd`, `brs`, `esi`, `dlc`,
  `data` as base64, `channel`), `node` (the sender, if known, else null) and `direction` ("tx"
  when the recording process sent it, "rx" otherwise).
- `/can/decoded` (`CanDecoded`): `id`, `name` (the DBC message), `node` (sender), `signals`.
- `/can/rejected` (`CanRejected`): the frame fields, `node` (the receiving node that rejected it),
  `sender`, `reason` (short and machine-readable: `unknown_id`, `bad_length`, `bad_counter`,
  `bad_checksum`, ...) and `detail` (one line for a person).
- `/control/inputs` (`ControlInputs`): `node` (a controller) and `frames`, every raw frame one of
  its scans drained from its port (accepted or rejected, in order; each with the frame fields),
  at the scan's time: what `plcnet replay --verify` feeds the controller again; and, where they
  matter, the scan's timing (`lateness` in seconds, `skipped`, `overrun`) and `stale` for the drain
  of a controller that resumes after falling silent (optional fields: absent, they are 0/false).

A frame's `timestamp` on `/can/frames` and `/can/rejected` is the message's log time; inside
`/control/inputs` each frame carries its scan's time (the run's clock, as every time in a
recording; recordings without `wall_start` in their metadata kept python-can's wall-clock stamp).
"""

from __future__ import annotations

import base64
import binascii
import json
from dataclasses import dataclass
from json.encoder import encode_basestring_ascii
from typing import Any, ClassVar, Self

import can

from plcnet.trace.records.base import (
    NS_PER_S,
    JsonScalar,
    RecordError,
    TraceRecord,
    boolean,
    count,
    field,
    integer,
    items,
    json_object,
    number,
    one_of,
    optional_text,
    scalars,
    seconds_of,
    text,
    time_json,
    time_ns_of,
    timestamp,
)
from plcnet.trace.schemas import BYTES, NAME, OPTIONAL_NAME, SCALAR, TIME, Topic, object_schema

DIRECTIONS = frozenset({"rx", "tx"})
_MISSING = object()

FRAME_FIELDS: dict[str, Any] = {
    "timestamp": TIME,
    "id": {"type": "integer", "minimum": 0, "maximum": 0x1FFFFFFF, "description": "arbitration id"},
    "extended": {"type": "boolean", "description": "29-bit identifier"},
    "remote": {"type": "boolean"},
    "error": {"type": "boolean"},
    "fd": {"type": "boolean"},
    "brs": {"type": "boolean", "description": "CAN FD bit rate switch"},
    "esi": {"type": "boolean", "description": "CAN FD error state indicator"},
    "dlc": {"type": "integer", "minimum": 0, "maximum": 64},
    "data": BYTES,
    "channel": {"type": ["string", "integer", "null"], "description": "bus channel"},
}


def _channel(data: dict[str, Any]) -> str | int | None:
    value = field(data, "channel")
    if value is not None and type(value) is not str and type(value) is not int:
        raise RecordError(f"field 'channel' is {value!r}, not a string, an integer or null")
    return value


def _name_json(value: object) -> str:
    """A node or channel name as JSON, as `json.dumps` writes it (ASCII, escapes), without its
    Python-level overhead on the hot path."""
    if value is None:
        return "null"
    if type(value) is str:
        return encode_basestring_ascii(value)
    return json.dumps(value)


@dataclass(frozen=True, slots=True)
class RawFrame:
    """A CAN frame's fields as recorded: what python-can's `Message` holds, its time in ns."""

    time_ns: int
    frame_id: int
    extended: bool
    remote: bool
    error: bool
    fd: bool
    brs: bool
    esi: bool
    dlc: int
    data: bytes
    channel: str | int | None

    @classmethod
    def from_message(cls, msg: can.Message, time_ns: int | None = None) -> RawFrame:
        """The frame of `msg`, at `time_ns` (default: the message's own timestamp)."""
        return cls(
            time_ns_of(msg.timestamp) if time_ns is None else time_ns, msg.arbitration_id,
            msg.is_extended_id, msg.is_remote_frame, msg.is_error_frame, msg.is_fd, msg.bitrate_switch,
            msg.error_state_indicator, msg.dlc, bytes(msg.data), msg.channel,
        )

    def to_message(self, is_rx: bool = True) -> can.Message:
        return can.Message(
            timestamp=seconds_of(self.time_ns),
            arbitration_id=self.frame_id,
            is_extended_id=self.extended,
            is_remote_frame=self.remote,
            is_error_frame=self.error,
            is_fd=self.fd,
            bitrate_switch=self.brs,
            error_state_indicator=self.esi,
            dlc=self.dlc,
            data=self.data,
            channel=self.channel,
            is_rx=is_rx,
            check=False,
        )

    def to_json(self) -> dict[str, Any]:
        return {
            "timestamp": time_json(self.time_ns),
            "id": self.frame_id,
            "extended": self.extended,
            "remote": self.remote,
            "error": self.error,
            "fd": self.fd,
            "brs": self.brs,
            "esi": self.esi,
            "dlc": self.dlc,
            "data": base64.b64encode(self.data).decode(),
            "channel": self.channel,
        }

    @classmethod
    def from_json(cls, data: Any) -> RawFrame:
        """Strict, and quick for a well-formed frame (the reader's hot path): the checks run inline,
        and only a frame that fails them goes through the field readers for a precise error."""
        try:
            stamp = data["timestamp"]
            sec, nsec = stamp["sec"], stamp["nsec"]
            frame_id, dlc, payload, channel = data["id"], data["dlc"], data["data"], data["channel"]
            extended, remote, error = data["extended"], data["remote"], data["error"]
            fd, brs, esi = data["fd"], data["brs"], data["esi"]
        except (KeyError, TypeError):
            return cls._checked(data)
        if (
            type(sec) is int and type(nsec) is int and sec >= 0 and 0 <= nsec < NS_PER_S
            and type(frame_id) is int and 0 <= frame_id <= 0x1FFFFFFF and type(dlc) is int and 0 <= dlc <= 64
            and type(payload) is str and (channel is None or type(channel) is str or type(channel) is int)
            and type(extended) is bool and type(remote) is bool and type(error) is bool
            and type(fd) is bool and type(brs) is bool and type(esi) is bool
        ):
            try:
                raw = binascii.a2b_base64(payload, strict_mode=True)
            except binascii.Error:
                return cls._checked(data)
            time_ns = sec * NS_PER_S + nsec
            return cls(time_ns, frame_id, extended, remote, error, fd, brs, esi, dlc, raw, channel)
        return cls._checked(data)

    @classmethod
    def _checked(cls, data: Any) -> RawFrame:
        data = json_object(data, "a frame")
        try:
            payload = binascii.a2b_base64(text(data, "data"), strict_mode=True)
        except binascii.Error as exc:
            raise RecordError(f"field 'data' is not base64: {exc}") from None
        frame_id = integer(data, "id")
        dlc = integer(data, "dlc")
        if not 0 <= frame_id <= 0x1FFFFFFF or not 0 <= dlc <= 64:
            raise RecordError(f"frame id {frame_id} or dlc {dlc} out of range")
        return cls(
            timestamp(data), frame_id, boolean(data, "extended"), boolean(data, "remote"),
            boolean(data, "error"), boolean(data, "fd"), boolean(data, "brs"), boolean(data, "esi"),
            dlc, payload, _channel(data),
        )


CAN_FRAMES = Topic(
    "/can/frames",
    "plcnet.CanFrame",
    object_schema(
        "plcnet.CanFrame",
        "A CAN frame as seen on the bus, once per frame on the wire",
        {
            **FRAME_FIELDS,
            "node": {**OPTIONAL_NAME, "description": "sender node, if known"},
            "direction": {"enum": ["rx", "tx"], "description": "tx: sent by the recording process"},
        },
    ),
)


@dataclass(frozen=True, slots=True)
class CanFrame(TraceRecord):
    """A frame on the wire, its sender if known, and whether the recording process sent it."""

    TOPIC: ClassVar[Topic] = CAN_FRAMES

    frame: RawFrame
    node: str | None
    direction: str  # "rx" or "tx"

    @property
    def time_ns(self) -> int:
        return self.frame.time_ns

    def to_message(self) -> can.Message:
        return self.frame.to_message(is_rx=self.direction != "tx")

    def to_json(self) -> dict[str, Any]:
        return {**self.frame.to_json(), "node": self.node, "direction": self.direction}

    @classmethod
    def from_json(cls, data: Any) -> Self:
        data = json_object(data)
        frame = RawFrame.from_json(data)
        node, direction = data.get("node", _MISSING), data.get("direction")
        if (node is None or type(node) is str) and (direction == "tx" or direction == "rx"):
            return cls(frame, node, direction)
        return cls(frame, optional_text(data, "node"), one_of(data, "direction", DIRECTIONS))

    def json_bytes(self) -> bytes:
        """The same bytes as `compact_json(to_json())`, about five times faster (a test holds the
        two equal)."""
        f = self.frame
        return _frame_json(
            f.time_ns, f.frame_id, f.extended, f.remote, f.error, f.fd, f.brs, f.esi, f.dlc, f.data,
            f.channel, self.node, self.direction,
        )

    @staticmethod
    def encode(msg: can.Message, time_ns: int, node: str | None, direction: str) -> bytes:
        """The JSON of the record of `msg` at `time_ns`, straight from the message: the recorder's
        hot path, the same bytes as `CanFrame(RawFrame.from_message(msg, time_ns), node,
        direction).json_bytes()` without building the record."""
        return _frame_json(
            time_ns, msg.arbitration_id, msg.is_extended_id, msg.is_remote_frame, msg.is_error_frame,
            msg.is_fd, msg.bitrate_switch, msg.error_state_indicator, msg.dlc, msg.data, msg.channel,
            node, direction,
        )


def _frame_json(
    time_ns: int, frame_id: int, extended: bool, remote: bool, error: bool, fd: bool, brs: bool, esi: bool,
    dlc: int, data: bytes | bytearray, channel: object, node: str | None, direction: str,
) -> bytes:
    sec, nsec = divmod(time_ns, NS_PER_S)
    return (
        f'{{"timestamp":{{"sec":{sec},"nsec":{nsec}}},"id":{frame_id},'
        f'"extended":{"true" if extended else "false"},'
        f'"remote":{"true" if remote else "false"},'
        f'"error":{"true" if error else "false"},'
        f'"fd":{"true" if fd else "false"},'
        f'"brs":{"true" if brs else "false"},'
        f'"esi":{"true" if esi else "false"},'
        f'"dlc":{dlc},"data":"{binascii.b2a_base64(data, newline=False).decode()}",'
        f'"channel":{_name_json(channel)},"node":{_name_json(node)},'
        f'"direction":"{direction}"}}'
    ).encode()


CAN_DECODED = Topic(
    "/can/decoded",
    "plcnet.CanDecoded",
    object_schema(
        "plcnet.CanDecoded",
        "The signals of a frame decoded with its DBC message",
        {
            "timestamp": TIME,
            "id": FRAME_FIELDS["id"],
            "name": {**NAME, "description": "DBC message name"},
            "node": {**OPTIONAL_NAME, "description": "sender node, if known"},
            "signals": {"type": "object", "additionalProperties": SCALAR},
        },
    ),
)


@dataclass(frozen=True, slots=True)
class CanDecoded(TraceRecord):
    """The signals of a frame, decoded with DBC message `name` (choices as their names)."""

    TOPIC: ClassVar[Topic] = CAN_DECODED

    time_ns: int
    frame_id: int
    name: str
    node: str | None
    signals: dict[str, JsonScalar]

    def to_json(self) -> dict[str, Any]:
        return {
            "timestamp": time_json(self.time_ns), "id": self.frame_id, "name": self.name,
            "node": self.node, "signals": self.signals,
        }

    @classmethod
    def from_json(cls, data: Any) -> Self:
        data = json_object(data)
        return cls(
            timestamp(data), integer(data, "id"), text(data, "name"), optional_text(data, "node"),
            scalars(data, "signals"),
        )


CAN_REJECTED = Topic(
    "/can/rejected",
    "plcnet.CanRejected",
    object_schema(
        "plcnet.CanRejected",
        "A frame a node counted and ignored: unknown id, bad length, counter or checksum",
        {
            **FRAME_FIELDS,
            "node": {**NAME, "description": "the receiving node that rejected it"},
            "sender": {**OPTIONAL_NAME, "description": "sender node, if known"},
            "reason": {**NAME, "description": "short machine-readable reason, e.g. bad_checksum"},
            "detail": NAME,
        },
    ),
)


@dataclass(frozen=True, slots=True)
class CanRejected(TraceRecord):
    """A frame that receiving `node` counted and ignored, and why; `frame.time_ns` is the log time."""

    TOPIC: ClassVar[Topic] = CAN_REJECTED

    frame: RawFrame
    node: str
    sender: str | None
    reason: str
    detail: str

    @property
    def time_ns(self) -> int:
        return self.frame.time_ns

    def to_json(self) -> dict[str, Any]:
        return {
            **self.frame.to_json(), "node": self.node, "sender": self.sender, "reason": self.reason,
            "detail": self.detail,
        }

    @classmethod
    def from_json(cls, data: Any) -> Self:
        data = json_object(data)
        return cls(
            RawFrame.from_json(data), text(data, "node"), optional_text(data, "sender"),
            text(data, "reason"), text(data, "detail"),
        )


CONTROL_INPUTS = Topic(
    "/control/inputs",
    "plcnet.ControlInputs",
    object_schema(
        "plcnet.ControlInputs",
        "The raw frames one scan of a controller read (its input image), at the scan's time",
        {
            "timestamp": TIME,
            "node": {**NAME, "description": "the controller that scanned"},
            "frames": {
                "type": "array",
                "items": {"type": "object", "properties": FRAME_FIELDS, "required": list(FRAME_FIELDS)},
                "description": "every frame the scan drained from its port, accepted or rejected, in order",
            },
        },
        optional={
            "lateness": {"type": "number", "minimum": 0,
                         "description": "seconds the scan started after its deadline, where that mattered "
                                        "(a new maximum, or over the watchdog limit); absent: 0"},
            "skipped": {"type": "integer", "minimum": 1,
                        "description": "deadlines the scan task missed since the scan before; absent: 0"},
            "overrun": {"type": "boolean",
                        "description": "the scan before ran longer than the cycle (counted at this scan)"},
            "stale": {"type": "boolean",
                      "description": "not a scan: a resumed controller drops what arrived while it was down"},
        },
    ),
)


@dataclass(frozen=True, slots=True)
class ControlInputs(TraceRecord):
    """Every raw frame one scan of controller `node` drained from its port, in the order it read
    them, and the scan's timing where it changes what the node does or sends.

    `lateness` (float seconds, exact through JSON), `skipped` and `overrun` are what the scan's
    task measured (`plcnet.control.stats.ScanTiming`); a scan that read nothing is on record too
    when one of them matters: a new maximum lateness (the heartbeat's `Lateness`), a lateness over
    the watchdog limit, skipped deadlines, an overrun (the heartbeat's `Overruns`). `stale`: the
    drain of a crashed controller as it resumes (what arrived while it was down, not acted on).
    Each is written only when it is not its default, so recordings without them read the same.
    """

    TOPIC: ClassVar[Topic] = CONTROL_INPUTS

    time_ns: int
    node: str
    frames: tuple[RawFrame, ...]
    lateness: float = 0.0
    skipped: int = 0
    overrun: bool = False
    stale: bool = False

    def messages(self) -> tuple[can.Message, ...]:
        return tuple(frame.to_message() for frame in self.frames)

    def to_json(self) -> dict[str, Any]:
        data: dict[str, Any] = {
            "timestamp": time_json(self.time_ns), "node": self.node,
            "frames": [frame.to_json() for frame in self.frames],
        }
        if self.lateness:
            data["lateness"] = self.lateness
        if self.skipped:
            data["skipped"] = self.skipped
        if self.overrun:
            data["overrun"] = True
        if self.stale:
            data["stale"] = True
        return data

    @classmethod
    def from_json(cls, data: Any) -> Self:
        data = json_object(data)
        frames = tuple(RawFrame.from_json(frame) for frame in items(data, "frames"))
        lateness = number(data, "lateness") if "lateness" in data else 0.0
        if lateness < 0:
            raise RecordError(f"field 'lateness' is {lateness!r}, not a time >= 0")
        skipped = count(data, "skipped") if "skipped" in data else 0
        overrun = boolean(data, "overrun") if "overrun" in data else False
        stale = boolean(data, "stale") if "stale" in data else False
        return cls(timestamp(data), text(data, "node"), frames, float(lateness), skipped, overrun, stale)
