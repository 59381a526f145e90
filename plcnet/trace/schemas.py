"""The JSON schemas of a plcnet recording, one per topic, kept apart from the code that writes them.

Every channel is `json` encoded with a `jsonschema` (draft 2020-12) schema, so Foxglove and any
MCAP tool open a recording without plugins. Foxglove has no standard CAN schema; these follow its
conventions: a `timestamp` of `{sec, nsec}` and bytes as base64 strings with
`"contentEncoding": "base64"`. The topics and their fields are described in `plcnet.trace.recorder`.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from typing import Any

DRAFT = "https://json-schema.org/draft/2020-12/schema"

TIME: dict[str, Any] = {
    "type": "object",
    "title": "time",
    "properties": {
        "sec": {"type": "integer", "minimum": 0},
        "nsec": {"type": "integer", "minimum": 0, "maximum": 999_999_999},
    },
    "required": ["sec", "nsec"],
}
BYTES: dict[str, Any] = {"type": "string", "contentEncoding": "base64"}
NAME: dict[str, Any] = {"type": "string"}
OPTIONAL_NAME: dict[str, Any] = {"type": ["string", "null"]}
SCALAR: dict[str, Any] = {"type": ["number", "string", "boolean", "null"]}
SECONDS: dict[str, Any] = {"type": "number"}
COUNT: dict[str, Any] = {"type": "integer", "minimum": 0}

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


def _object(
    title: str, description: str, properties: dict[str, Any], optional: dict[str, Any] | None = None
) -> dict[str, Any]:
    """Every property required, `optional` ones besides (fields added later to a topic)."""
    return {
        "$schema": DRAFT,
        "title": title,
        "description": description,
        "type": "object",
        "properties": {**properties, **(optional or {})},
        "required": list(properties),
    }


@dataclass(frozen=True)
class Topic:
    """One channel of a recording: its topic name, schema name and JSON schema."""

    topic: str
    schema_name: str
    schema: dict[str, Any]

    def schema_bytes(self) -> bytes:
        return json.dumps(self.schema, separators=(",", ":")).encode()


CAN_FRAMES = Topic(
    "/can/frames",
    "plcnet.CanFrame",
    _object(
        "plcnet.CanFrame",
        "A CAN frame as seen on the bus, once per frame on the wire",
        {
            **FRAME_FIELDS,
            "node": {**OPTIONAL_NAME, "description": "sender node, if known"},
            "direction": {"enum": ["rx", "tx"], "description": "tx: sent by the recording process"},
        },
    ),
)
CAN_DECODED = Topic(
    "/can/decoded",
    "plcnet.CanDecoded",
    _object(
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
CAN_REJECTED = Topic(
    "/can/rejected",
    "plcnet.CanRejected",
    _object(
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
NET_FIRINGS = Topic(
    "/net/firings",
    "plcnet.NetFiring",
    _object(
        "plcnet.NetFiring",
        "A transition fired by a controller, with the marking after it",
        {
            "timestamp": TIME,
            "controller": NAME,
            "transition": NAME,
            "global": {**OPTIONAL_NAME, "description": "global transition id (G1..) or null"},
            "scan": {"type": ["integer", "null"], "description": "scan number of the controller"},
            "marking": {"type": "array", "items": NAME, "description": "places marked after firing"},
            "commands": {
                "type": "array",
                "items": {
                    "type": "object",
                    "properties": {"machine": NAME, "code": NAME, "params": {"type": "object"}},
                },
            },
        },
    ),
)
NET_GATES = Topic(
    "/net/gates",
    "plcnet.NetGate",
    _object(
        "plcnet.NetGate",
        "A gate signal of a controller changed",
        {"timestamp": TIME, "controller": NAME, "signal": NAME, "value": SCALAR},
    ),
)
SCAN_STATS = Topic(
    "/scan/stats",
    "plcnet.ScanStats",
    _object(
        "plcnet.ScanStats",
        "A node's scan timing: counts since the node started, lateness over its recent window",
        {
            "timestamp": TIME,
            "node": NAME,
            "cycle_s": SECONDS,
            "scans": COUNT,
            "lateness_p50_s": SECONDS,
            "lateness_p99_s": SECONDS,
            "lateness_max_s": SECONDS,
            "overruns": COUNT,
            "skipped": COUNT,
        },
    ),
)
DEVICE_STATE = Topic(
    "/device/state",
    "plcnet.DeviceState",
    _object(
        "plcnet.DeviceState",
        "The state a machine's firmware reports",
        {"timestamp": TIME, "machine": NAME, "state": {"type": "object"}},
    ),
)
# A move has the first three fields; a route step (an operation of the task done to the part, in
# task order) has them all. The step fields are optional so that recordings from before keep the
# schema.
WORKPIECE_STEP_FIELDS: dict[str, Any] = {
    "operation": {**OPTIONAL_NAME, "description": "the operation of the task done (a route step)"},
    "subtask": {**OPTIONAL_NAME, "description": "the operation's subtask (carry_in, transfer, process, ...)"},
    "workplace": {**OPTIONAL_NAME, "description": "where it was done"},
    "machines": {"type": "array", "items": NAME, "description": "the machines that did it"},
    "program": {"type": ["integer", "null"], "description": "the program of a processing, else null"},
    "step": {"type": "integer", "minimum": 1, "description": "its place in the part's route, from 1"},
    "left": {"type": "boolean", "description": "the part has left the cell"},
}
CELL_WORKPIECES = Topic(
    "/cell/workpieces",
    "plcnet.Workpiece",
    _object(
        "plcnet.Workpiece",
        "A workpiece reached a positional state, or an operation of its route was done to it",
        {"timestamp": TIME, "workpiece": {"type": ["string", "integer"]}, "position": NAME},
        WORKPIECE_STEP_FIELDS,
    ),
)
CONTROL_INPUTS = Topic(
    "/control/inputs",
    "plcnet.ControlInputs",
    _object(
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
    ),
)
EVENT_KINDS = ("start", "stop", "fault", "hold", "resume", "reset", "info")
CELL_EVENTS = Topic(
    "/cell/events",
    "plcnet.CellEvent",
    _object(
        "plcnet.CellEvent",
        "Something an operator must see: faults, holds, resets, start and stop",
        {
            "timestamp": TIME,
            "kind": {"enum": list(EVENT_KINDS)},
            "node": OPTIONAL_NAME,
            "text": NAME,
            "fields": {"type": "object", "description": "event-specific details"},
        },
    ),
)

TOPICS: tuple[Topic, ...] = (
    CAN_FRAMES,
    CAN_DECODED,
    CAN_REJECTED,
    NET_FIRINGS,
    NET_GATES,
    SCAN_STATS,
    DEVICE_STATE,
    CELL_WORKPIECES,
    CELL_EVENTS,
    CONTROL_INPUTS,
)
TOPIC_BY_NAME: dict[str, Topic] = {topic.topic: topic for topic in TOPICS}
