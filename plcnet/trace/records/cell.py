"""Records of the cell: device states, workpieces and their routes, and the events an operator sees.

- `/device/state` (`DeviceState`): `machine`, `state` (what the firmware reports, as an object).
- `/cell/workpieces` (`Workpiece`): `workpiece` (id), `position` (its positional state); a route
  step (an operation of the task done to the part, in task order) adds `operation`, `subtask`,
  `workplace`, `machines`, `program`, `step` (its place in the route, from 1) and `left` (the part
  has left the cell). The step fields are optional in the schema, so recordings from before route
  steps keep to it.
- `/cell/events` (`CellEvent`): `kind`, `node`, `text`, `fields`.

Event kinds are a closed list, `EventKind`: every kind the controllers and the runtime log. The
recorder refuses any other kind (a `ValueError`: the code that logs it must be taught to the
list first, and tests/trace/test_records.py finds every kind the source logs). Recordings made
before the list grew wrote the kinds outside the first seven as kind "info" with the real kind in
`fields["what"]`; `CellEvent.from_json` reads those back as the real kind, without "what". New
recordings write the real kind.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum
from typing import Any, ClassVar, Self

from plcnet.trace.records.base import (
    RecordError,
    TraceRecord,
    boolean,
    field,
    integer,
    json_object,
    mapping,
    optional_integer,
    optional_text,
    strings,
    text,
    time_json,
    timestamp,
)
from plcnet.trace.schemas import NAME, OPTIONAL_NAME, TIME, Topic, object_schema

DEVICE_STATE = Topic(
    "/device/state",
    "plcnet.DeviceState",
    object_schema(
        "plcnet.DeviceState",
        "The state a machine's firmware reports",
        {"timestamp": TIME, "machine": NAME, "state": {"type": "object"}},
    ),
)


@dataclass(frozen=True, slots=True)
class DeviceState(TraceRecord):
    """The state machine `machine`'s firmware reports (its Status signals, E2E ones aside)."""

    TOPIC: ClassVar[Topic] = DEVICE_STATE

    time_ns: int
    machine: str
    state: dict[str, Any]

    def to_json(self) -> dict[str, Any]:
        return {"timestamp": time_json(self.time_ns), "machine": self.machine, "state": self.state}

    @classmethod
    def from_json(cls, data: Any) -> Self:
        data = json_object(data)
        return cls(timestamp(data), text(data, "machine"), mapping(data, "state"))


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
    object_schema(
        "plcnet.Workpiece",
        "A workpiece reached a positional state, or an operation of its route was done to it",
        {"timestamp": TIME, "workpiece": {"type": ["string", "integer"]}, "position": NAME},
        WORKPIECE_STEP_FIELDS,
    ),
)


@dataclass(frozen=True, slots=True)
class WorkpieceStep:
    """One operation of the task done to a workpiece: where, by which machines, which program."""

    operation: str
    subtask: str | None
    workplace: str | None
    machines: tuple[str, ...]
    program: int | None
    step: int  # its place in the part's route, from 1
    left: bool  # the part has left the cell with it

    def to_json(self) -> dict[str, Any]:
        return {
            "operation": self.operation, "subtask": self.subtask, "workplace": self.workplace,
            "machines": list(self.machines), "program": self.program, "step": self.step,
            "left": self.left,
        }

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> WorkpieceStep:
        step = integer(data, "step")
        if step < 1:
            raise RecordError(f"field 'step' is {step}, not a route position (from 1)")
        return cls(
            text(data, "operation"), optional_text(data, "subtask"), optional_text(data, "workplace"),
            strings(data, "machines"), optional_integer(data, "program"), step, boolean(data, "left"),
        )


@dataclass(frozen=True, slots=True)
class Workpiece(TraceRecord):
    """A workpiece reached `position`; with `step`, an operation of its route was done to it."""

    TOPIC: ClassVar[Topic] = CELL_WORKPIECES

    time_ns: int
    workpiece: str | int
    position: str
    step: WorkpieceStep | None = None

    def to_json(self) -> dict[str, Any]:
        data = {"timestamp": time_json(self.time_ns), "workpiece": self.workpiece, "position": self.position}
        if self.step is not None:
            data.update(self.step.to_json())
        return data

    @classmethod
    def from_json(cls, data: Any) -> Self:
        data = json_object(data)
        workpiece = field(data, "workpiece")
        if type(workpiece) is not str and type(workpiece) is not int:
            raise RecordError(f"field 'workpiece' is {workpiece!r}, not a string or an integer")
        step = WorkpieceStep.from_json(data) if data.get("operation") is not None else None
        return cls(timestamp(data), workpiece, text(data, "position"), step)


class EventKind(StrEnum):
    """What an event is; a StrEnum, so it compares and prints as its name."""

    START = "start"
    STOP = "stop"
    FAULT = "fault"
    HOLD = "hold"
    RESUME = "resume"
    RESET = "reset"
    INFO = "info"
    GLOBAL = "global"  # the coordinator fired a global transition (fields: gid)
    REFIRE = "refire"  # the coordinator sent a Fire again
    RESYNC = "resync"  # a node lost a report: the coordinator asked again
    RELEASE = "release"  # a participant released its reserved tokens
    WAITING = "waiting"  # waiting for a node to come up
    UP = "up"  # a node was heard from the first time
    BACK = "back"  # a node that had fallen silent is back
    REJOIN = "rejoin"  # a controller restarted: with its retained state, or cold from its machine at rest
    CRASH = "crash"  # a controller fell silent (no scans, no heartbeats; its state kept)
    RECOVER = "recover"  # a controller that fell silent runs again


EVENT_KINDS: tuple[str, ...] = tuple(kind.value for kind in EventKind)
LEGACY_KIND_FIELD = "what"  # where recordings of the first seven kinds kept any other kind

CELL_EVENTS = Topic(
    "/cell/events",
    "plcnet.CellEvent",
    object_schema(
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


def event_kind(kind: str) -> EventKind:
    """The kind named `kind`; a `ValueError` naming the known ones for any other."""
    try:
        return EventKind(kind)
    except ValueError:
        raise ValueError(f"event kind must be one of {', '.join(EVENT_KINDS)}, not {kind!r}") from None


@dataclass(frozen=True, slots=True)
class CellEvent(TraceRecord):
    """An operator-visible event of `node` (None: the cell): a fault, a hold, a reset, ..."""

    TOPIC: ClassVar[Topic] = CELL_EVENTS

    time_ns: int
    kind: EventKind
    node: str | None
    text: str
    fields: dict[str, Any]

    def __post_init__(self) -> None:
        if self.kind is EventKind.INFO and self.fields.get(LEGACY_KIND_FIELD) in EVENT_KINDS:
            raise ValueError(f"an info event's {LEGACY_KIND_FIELD!r} may not name a kind: it would read back "
                             f"as a {self.fields[LEGACY_KIND_FIELD]!r} event")

    def to_json(self) -> dict[str, Any]:
        return {
            "timestamp": time_json(self.time_ns), "kind": self.kind.value, "node": self.node,
            "text": self.text, "fields": self.fields,
        }

    @classmethod
    def from_json(cls, data: Any) -> Self:
        data = json_object(data)
        name = text(data, "kind")
        fields = mapping(data, "fields")
        legacy = fields.get(LEGACY_KIND_FIELD) if name == EventKind.INFO else None
        if isinstance(legacy, str) and legacy in EVENT_KINDS:
            name = legacy
            fields = {key: value for key, value in fields.items() if key != LEGACY_KIND_FIELD}
        try:
            kind = EventKind(name)
        except ValueError:
            raise RecordError(f"field 'kind' is {name!r}, not one of {', '.join(EVENT_KINDS)}") from None
        return cls(timestamp(data), kind, optional_text(data, "node"), text(data, "text"), fields)
