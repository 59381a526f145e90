"""`/snapshot`: the whole cell's state where a part of a rotated recording begins.

A part of a rotated recording (`--record-rotate`) is verified on its own, so it must say where
every controller and emulated device stood when it began. `Snapshot` holds, at one scan boundary:

- `part`: the part it begins (2, 3, ...); or `RESTART_PART` (0): not where a part begins, but
  where the controllers named in `controllers` were killed and started again, each from the
  document in it (an empty object: a cold start), `live` holding only when each started
  (`started_at`, the run's clock as the float it had: a new process remembers nothing else);
- `controllers`: each controller's retained state, as the document a restarted controller reloads
  (`plcnet.control.retain.envelope`: format, cell, design, controller, state);
- `live`: what each running controller holds beyond that and a restart forgets (the input image,
  heartbeat and timer bookkeeping, alive counters received: `plcnet.control.continuation`), so a
  replay continues it mid-run instead of restarting it;
- `devices`: each emulated device's saved state (the emulation's `saved()`), empty where the run
  had none to give.

The maps are plain JSON objects, read strictly only as far as their shape (an object of objects):
what a controller's state holds is checked by the controller that loads it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar, Self

from plcnet.trace.records.base import (
    RecordError,
    TraceRecord,
    count,
    json_object,
    mapping,
    time_json,
    timestamp,
)
from plcnet.trace.schemas import COUNT, TIME, Topic, object_schema

RESTART_PART = 0  # a snapshot of controllers restarted mid-part (see the module docstring)
_STATES: dict[str, Any] = {"type": "object", "additionalProperties": {"type": "object"}}

SNAPSHOT = Topic(
    "/snapshot",
    "plcnet.Snapshot",
    object_schema(
        "plcnet.Snapshot",
        "Every controller's and emulated device's state where a part of a rotated recording begins",
        {
            "timestamp": TIME,
            "part": {**COUNT, "description": "the part of the recording this state begins"},
            "controllers": {**_STATES, "description": "controller -> its retained-state document"},
            "live": {**_STATES, "description": "controller -> what it holds beyond its retained state"},
            "devices": {**_STATES, "description": "emulated device -> its saved state"},
        },
    ),
)


def _objects(data: dict[str, Any], key: str) -> dict[str, dict[str, Any]]:
    value = mapping(data, key)
    for name, item in value.items():
        if type(item) is not dict:
            raise RecordError(f"field {key}.{name} is not an object")
    return value


@dataclass(frozen=True, slots=True)
class Snapshot(TraceRecord):
    """The cell's state at `time_ns`, where part `part` begins (see the module docstring)."""

    TOPIC: ClassVar[Topic] = SNAPSHOT

    time_ns: int
    part: int
    controllers: dict[str, dict[str, Any]]
    live: dict[str, dict[str, Any]]
    devices: dict[str, dict[str, Any]]

    def to_json(self) -> dict[str, Any]:
        return {"timestamp": time_json(self.time_ns), "part": self.part, "controllers": self.controllers,
                "live": self.live, "devices": self.devices}

    @classmethod
    def from_json(cls, data: Any) -> Self:
        data = json_object(data)
        return cls(timestamp(data), count(data, "part"), _objects(data, "controllers"),
                   _objects(data, "live"), _objects(data, "devices"))
