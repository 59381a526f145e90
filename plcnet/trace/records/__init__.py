"""The typed records of a plcnet recording: one frozen dataclass per topic, its JSON schema beside it.

The recorder writes records and the reader yields them (`TraceReader.records(NetFiring, ...)`),
so no code outside `plcnet.trace` spells a topic or a JSON key. Every record has `time_ns` (its
log time), `to_json()` and `from_json()`, and its class names its `TOPIC` (topic, schema name,
JSON schema). The topics, in the order a recording registers its channels:

| topic | record |
|---|---|
| `/can/frames` | `CanFrame` (a `RawFrame`, its sender, rx or tx) |
| `/can/decoded` | `CanDecoded` |
| `/can/rejected` | `CanRejected` |
| `/net/firings` | `NetFiring` (its `Command`s) |
| `/net/gates` | `NetGate` |
| `/scan/stats` | `ScanStats` |
| `/device/state` | `DeviceState` |
| `/cell/workpieces` | `Workpiece` (with a `WorkpieceStep` for a route step) |
| `/cell/events` | `CellEvent` (its `EventKind`) |
| `/control/inputs` | `ControlInputs` (the `RawFrame`s one scan read) |
| `/snapshot` | `Snapshot` (the cell's state where a part of a rotated recording begins) |
| `/can/wire` | `WireTiming` (a frame's queueing, arbitration and end on a timed simulated wire) |
| `/can/fate` | `FrameFate` (what a fault injector between a sender and the wire did to its frame) |

Each module's docstring describes its topics' fields.
"""

from __future__ import annotations

from plcnet.trace.records.base import NS_PER_S, RecordError, TraceRecord, seconds_of, split_time, time_ns_of
from plcnet.trace.records.bus import CanDecoded, CanFrame, CanRejected, ControlInputs, RawFrame
from plcnet.trace.records.cell import (
    EVENT_KINDS,
    CellEvent,
    DeviceState,
    EventKind,
    Workpiece,
    WorkpieceStep,
    event_kind,
)
from plcnet.trace.records.fate import FrameFate
from plcnet.trace.records.net import Command, NetFiring, NetGate, ScanStats
from plcnet.trace.records.snapshot import RESTART_PART, Snapshot
from plcnet.trace.records.wire import WireTiming
from plcnet.trace.schemas import Topic

RECORD_TYPES: tuple[type[TraceRecord], ...] = (
    CanFrame,
    CanDecoded,
    CanRejected,
    NetFiring,
    NetGate,
    ScanStats,
    DeviceState,
    Workpiece,
    CellEvent,
    ControlInputs,
    Snapshot,
    WireTiming,
    FrameFate,
)
TOPICS: tuple[Topic, ...] = tuple(kind.TOPIC for kind in RECORD_TYPES)
RECORD_BY_TOPIC: dict[str, type[TraceRecord]] = {kind.TOPIC.topic: kind for kind in RECORD_TYPES}

__all__ = [
    "EVENT_KINDS",
    "NS_PER_S",
    "RECORD_BY_TOPIC",
    "RECORD_TYPES",
    "RESTART_PART",
    "TOPICS",
    "CanDecoded",
    "CanFrame",
    "CanRejected",
    "CellEvent",
    "Command",
    "ControlInputs",
    "DeviceState",
    "EventKind",
    "FrameFate",
    "NetFiring",
    "NetGate",
    "RawFrame",
    "RecordError",
    "ScanStats",
    "Snapshot",
    "TraceRecord",
    "WireTiming",
    "Workpiece",
    "WorkpieceStep",
    "event_kind",
    "seconds_of",
    "split_time",
    "time_ns_of",
]
