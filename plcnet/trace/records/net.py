"""Records of the controllers: firings, gate changes and scan timing.

- `/net/firings` (`NetFiring`): `controller`, `transition`, `global` (the global transition id, or
  null), `scan` (scan number, or null), `marking` (places marked after the firing, in the
  controller's net order), `commands` sent (`{machine, code, params}`).
- `/net/gates` (`NetGate`): `controller`, `signal`, `value`.
- `/scan/stats` (`ScanStats`): `node`, `cycle_s`, `scans`, `overruns`, `skipped` (counts since the
  node started), `lateness_p50_s`, `lateness_p99_s`, `lateness_max_s` (over the node's recent
  window); the last record of a node describes its whole run.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, ClassVar, Self

from plcnet.trace.records.base import (
    JsonScalar,
    RecordError,
    TraceRecord,
    count,
    items,
    json_object,
    mapping,
    number,
    optional_integer,
    optional_text,
    scalar,
    strings,
    text,
    time_json,
    timestamp,
)
from plcnet.trace.schemas import COUNT, NAME, OPTIONAL_NAME, SCALAR, SECONDS, TIME, Topic, object_schema


@dataclass(frozen=True, slots=True)
class Command:
    """A command a firing sent: machine, subtask code, parameters."""

    machine: str
    code: str
    params: dict[str, Any] = field(default_factory=dict)

    @classmethod
    def of(cls, command: object) -> Command:
        """From a mapping `{machine, code, params}` or an object with those attributes (the net's
        `Command`, whose params are pairs)."""
        if isinstance(command, Mapping):
            return cls(str(command.get("machine", "")), str(command.get("code", "")),
                       dict(command.get("params") or {}))
        params = getattr(command, "params", ())
        return cls(str(getattr(command, "machine", "")), str(getattr(command, "code", command)),
                   dict(params) if params else {})

    def to_json(self) -> dict[str, Any]:
        return {"machine": self.machine, "code": self.code, "params": self.params}

    @classmethod
    def from_json(cls, data: Any) -> Command:
        """`params` may be missing (commands recorded from a mapping without any)."""
        data = json_object(data, "a command")
        params = mapping(data, "params") if "params" in data else {}
        return cls(text(data, "machine"), text(data, "code"), params)


NET_FIRINGS = Topic(
    "/net/firings",
    "plcnet.NetFiring",
    object_schema(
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


@dataclass(frozen=True, slots=True)
class NetFiring(TraceRecord):
    """A transition fired by `controller` (its part of global transition `global_id`, if any)."""

    TOPIC: ClassVar[Topic] = NET_FIRINGS

    time_ns: int
    controller: str
    transition: str
    global_id: str | None
    scan: int | None
    marking: tuple[str, ...]
    commands: tuple[Command, ...] = ()

    def to_json(self) -> dict[str, Any]:
        return {
            "timestamp": time_json(self.time_ns),
            "controller": self.controller,
            "transition": self.transition,
            "global": self.global_id,
            "scan": self.scan,
            "marking": list(self.marking),
            "commands": [command.to_json() for command in self.commands],
        }

    @classmethod
    def from_json(cls, data: Any) -> Self:
        data = json_object(data)
        return cls(
            timestamp(data), text(data, "controller"), text(data, "transition"),
            optional_text(data, "global"), optional_integer(data, "scan"), strings(data, "marking"),
            tuple(Command.from_json(command) for command in items(data, "commands")),
        )


NET_GATES = Topic(
    "/net/gates",
    "plcnet.NetGate",
    object_schema(
        "plcnet.NetGate",
        "A gate signal of a controller changed",
        {"timestamp": TIME, "controller": NAME, "signal": NAME, "value": SCALAR},
    ),
)


@dataclass(frozen=True, slots=True)
class NetGate(TraceRecord):
    """A gate signal of `controller` changed to `value`."""

    TOPIC: ClassVar[Topic] = NET_GATES

    time_ns: int
    controller: str
    signal: str
    value: JsonScalar

    def to_json(self) -> dict[str, Any]:
        return {
            "timestamp": time_json(self.time_ns), "controller": self.controller, "signal": self.signal,
            "value": self.value,
        }

    @classmethod
    def from_json(cls, data: Any) -> Self:
        data = json_object(data)
        return cls(timestamp(data), text(data, "controller"), text(data, "signal"), scalar(data, "value"))


SCAN_STATS = Topic(
    "/scan/stats",
    "plcnet.ScanStats",
    object_schema(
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


@dataclass(frozen=True, slots=True)
class ScanStats(TraceRecord):
    """A node's scan timing (the fields of `plcnet.control.stats.ScanSummary`)."""

    TOPIC: ClassVar[Topic] = SCAN_STATS

    time_ns: int
    node: str
    cycle_s: float
    scans: int
    lateness_p50_s: float
    lateness_p99_s: float
    lateness_max_s: float
    overruns: int
    skipped: int = 0

    def timing(self) -> dict[str, Any]:
        """Every field but the time and the node, as `plcnet trace --json` prints them."""
        return {
            "cycle_s": self.cycle_s, "scans": self.scans, "lateness_p50_s": self.lateness_p50_s,
            "lateness_p99_s": self.lateness_p99_s, "lateness_max_s": self.lateness_max_s,
            "overruns": self.overruns, "skipped": self.skipped,
        }

    def to_json(self) -> dict[str, Any]:
        return {"timestamp": time_json(self.time_ns), "node": self.node, **self.timing()}

    @classmethod
    def from_json(cls, data: Any) -> Self:
        data = json_object(data)
        return cls(
            timestamp(data), text(data, "node"), number(data, "cycle_s"), count(data, "scans"),
            number(data, "lateness_p50_s"), number(data, "lateness_p99_s"),
            number(data, "lateness_max_s"), count(data, "overruns"), count(data, "skipped"),
        )


__all__ = ["Command", "NetFiring", "NetGate", "RecordError", "ScanStats"]
