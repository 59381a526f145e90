"""What a replay reads from a recording: its run metadata, its files, and its records in order.

This is the reading half of `plcnet replay --verify` (the re-execution is the runtime's, in
`plcnet.runtime.replay`, because only the runtime may build controllers). A recording is
self-contained: `RecordedRun.write_files(folder)` writes the attached cell file, its library and
the DBC files back into a folder, laid out as they were (`cells/robot_cell.yaml`,
`cells/library/*.yaml`, `dbc/...`), so the cell loads and refines from them alone.

`RecordedRun.groups()` streams the records a replay checks (`REPLAYED`: every topic but device
states, workpieces and scan statistics), typed (`plcnet.trace.records`), one list per log time,
in log-time order; equal times keep file order, which is the order the single-threaded scheduler
did things in. `owner(record)` names the controller a record is about (the sender of a frame it
sent, the reader of an input image, the controller of a firing, a gate, a rejection or an event),
None for what no controller did (a device's frame, a decoded frame).

A damaged recording raises `CorruptRecording` once the records before the damage are read.
"""

from __future__ import annotations

import json
import os
import posixpath
from collections.abc import Callable, Iterator
from itertools import groupby
from pathlib import Path
from typing import Any

from plcnet.errors import InputError
from plcnet.trace.codec import TRACE_FORMAT as BATCHED_FORMAT
from plcnet.trace.reader import TraceReader, Truncation
from plcnet.trace.recorder import METADATA_NAME
from plcnet.trace.recorder import TRACE_FORMAT as JSON_FORMAT
from plcnet.trace.records import (
    NS_PER_S,
    CanDecoded,
    CanFrame,
    CanRejected,
    CellEvent,
    ControlInputs,
    EventKind,
    NetFiring,
    NetGate,
    Snapshot,
    TraceRecord,
)

REPLAYED: tuple[type[TraceRecord], ...] = (
    CanFrame, CanDecoded, CanRejected, NetFiring, NetGate, CellEvent, ControlInputs,
)
OPERATOR_EVENTS = frozenset({EventKind.RESET, EventKind.RESUME})
LIFE_EVENTS = frozenset({EventKind.START, EventKind.STOP})  # logged outside scans
WALL_START = "wall_start"  # metadata: the run's start on the wall clock (every time else is the run's)
# metadata: the bus monitor's stamp of a frame is when the bus received it
MONITOR_STAMPS, RECEIVED = "monitor_stamps", "received"


# The run metadata's values a replay acts on, each as this plcnet writes it: any other is damage,
# not another kind of run (a key that older recordings lack is absent, not wrong).
KNOWN_VALUES: dict[str, tuple[str, ...]] = {
    "clock": ("sim", "real"),
    "retain": ("on", "off"),
    "scan_timing": ("recorded",),
    "wire_timing": ("recorded",),
    "filters": ("reads",),
    MONITOR_STAMPS: (RECEIVED,),
    "trace_format": (JSON_FORMAT, BATCHED_FORMAT),
}
NUMBERS: dict[str, tuple[type, float, float]] = {  # a number's type and its bounds
    "heartbeat_s": (float, 1e-6, 86400.0),
    "retry_s": (float, 1e-6, 86400.0),
    "counter_gap": (int, 1, 15),
    "part": (int, 1, float("inf")),
}


def seconds(time_ns: int) -> float:
    return time_ns / NS_PER_S


def checked_metadata(info: dict[str, str], path: str) -> dict[str, str]:
    """The run metadata, each value a replay acts on checked: one line naming the key if not."""
    for key, known in KNOWN_VALUES.items():
        if key in info and info[key] not in known:
            raise InputError(f"metadata {key} {info[key]!r} is none this plcnet writes "
                             f"({', '.join(known)})", path)
    for key, (kind, low, high) in NUMBERS.items():
        if key not in info:
            continue
        try:
            value = kind(info[key])
        except ValueError:
            value = None
        if value is None or not low <= value <= high:
            what = "a whole number" if kind is int else "a number"
            raise InputError(f"metadata {key} {info[key]!r} is not {what} from {low:g} to {high:g}", path)
    return info


class RecordGroup(list[TraceRecord]):
    """The records of one log time, in file order; `of(name)` those a controller's replay reads,
    sorted out once for every controller's replay."""

    _owned: dict[str | None, list[TraceRecord]] | None = None
    _snapshot = False

    def of(self, name: str) -> list[TraceRecord]:
        """The records about controller `name` and every `/snapshot`, in file order."""
        if self._owned is None:
            self._owned = {}
            for record in self:
                self._snapshot = self._snapshot or type(record) is Snapshot
                self._owned.setdefault(owner(record), []).append(record)
        if self._snapshot:  # every controller's, among its own (rare): that list in full
            return [r for r in self if type(r) is Snapshot or owner(r) == name]
        return self._owned.get(name, [])


def owner(record: TraceRecord) -> str | None:
    """The controller (or node) a record is about; None for a device's frame or a decoded frame."""
    of = _OWNER_OF.get(type(record))  # each replayer asks this of every record: by type at once
    if of is not None:
        return of(record)
    if isinstance(record, CanFrame):
        return record.node if record.direction == "tx" else None
    if isinstance(record, NetFiring | NetGate):
        return record.controller
    if isinstance(record, ControlInputs | CanRejected | CellEvent):
        return record.node
    return getattr(record, "node", None)


_OWNER_OF: dict[type, Callable[[Any], str | None]] = {
    CanFrame: lambda record: record.node if record.direction == "tx" else None,
    NetFiring: lambda record: record.controller,
    NetGate: lambda record: record.controller,
    ControlInputs: lambda record: record.node,
    CanRejected: lambda record: record.node,
    CellEvent: lambda record: record.node,
}


class RecordedRun:
    """A `plcnet run` recording opened for replay; an `InputError` if it is not one."""

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.reader = TraceReader(path)
        self.path = self.reader.path
        info = self.reader.metadata().get(METADATA_NAME)
        if info is None:
            raise InputError("no plcnet run metadata: not a plcnet recording, or cut before it", self.path)
        self.metadata: dict[str, str] = checked_metadata(info, self.path)
        self.clock = info.get("clock", "")
        self.bus = info.get("bus", "")
        self.nodes: tuple[str, ...] = _names(info.get("nodes", ""))
        self.emulated: tuple[str, ...] = _names(info.get("emulated", ""))

    @property
    def truncation(self) -> Truncation | None:
        """Set after `groups()` has been read to its end when the file ends early."""
        return self.reader.truncation

    @property
    def stamps_on_run_clock(self) -> bool:
        """Whether the frames inside input images carry the run's clock (recordings that keep the
        wall-clock start in their metadata); older ones carry python-can's wall-clock stamps."""
        return WALL_START in self.metadata

    @property
    def monitor_stamps_received(self) -> bool:
        """Whether the bus monitor stamped each frame with when the bus received it (never after a
        scan that read it); older recordings carry when the monitor's thread got the frame."""
        return self.metadata.get(MONITOR_STAMPS) == RECEIVED

    @property
    def part(self) -> int:
        """Which file of a rotated recording this is (1: the first, or not rotated)."""
        return int(self.metadata.get("part", "1"))  # checked: a whole number from 1

    # -- files -------------------------------------------------------------------------------

    def write_files(self, folder: str | os.PathLike[str]) -> Path:
        """Write the attachments under `folder` as they were laid out; the cell file's path."""
        root = Path(folder)
        attachments = self.reader.attachments()
        written: list[str] = []
        for item in attachments:
            name = _safe_name(item.name, self.path)
            target = root / name
            target.parent.mkdir(parents=True, exist_ok=True)
            target.write_bytes(item.data)
            written.append(name)
        cell = self.metadata.get("cell_attachment") or _cell_attachment(self.metadata, written)
        if cell is None or cell not in written:
            raise self.missing("the recording has no cell file attached")
        if not any(name.startswith("dbc/") for name in written):
            raise self.missing("the recording has no DBC files attached")
        return root / _safe_name(cell, self.path)

    def missing(self, text: str) -> InputError:
        """An attached file is missing or does not load: said as the cut it is, in a cut file."""
        size = self.reader.cut_before_end
        if size is not None:
            text = (f"cut at byte {size} before its attached files end: the cell cannot be rebuilt "
                    f"from it ({text})")
        return InputError(text, self.path)

    # -- the records -------------------------------------------------------------------------

    def records(self, *kinds: type[TraceRecord]) -> Iterator[TraceRecord]:
        """The records of `kinds` (default `REPLAYED`), in log-time order."""
        return self.reader.records(*(kinds or REPLAYED))

    def groups(self, *kinds: type[TraceRecord]) -> Iterator[RecordGroup]:
        """`records(kinds)` one list per log time (file order inside it)."""
        for _, group in groupby(self.records(*kinds), key=lambda r: r.time_ns):
            yield RecordGroup(group)

    def retained(self, controller: str) -> dict | None:
        """The retained state document `controller` restarted from, if it did."""
        name = f"retained/{controller}.json"
        for item in self.reader.attachments():
            if item.name == name:
                try:
                    return json.loads(item.data)
                except ValueError as exc:
                    raise InputError(f"attachment {name}: not JSON ({exc})", self.path) from None
        return None

    @property
    def retaining(self) -> bool:
        """Whether the run's controllers retained their state (then they began by rejoining)."""
        return self.metadata.get("retain") == "on"

    def start_times_ns(self) -> dict[str, int]:
        """Each node's first "start" event: when its scan and heartbeat tasks began."""
        starts: dict[str, int] = {}
        for event in self.reader.records(CellEvent):
            if event.kind is EventKind.START and event.node is not None:
                starts.setdefault(event.node, event.time_ns)
        return starts


def _names(text: str) -> tuple[str, ...]:
    return tuple(n for n in text.split(",") if n)


def _safe_name(name: str, path: str) -> str:
    """An attachment name as a relative path that stays inside the folder it is written to."""
    clean = posixpath.normpath(name.replace("\\", "/"))
    if clean.startswith(("/", "../")) or clean in ("..", "."):
        raise InputError(f"attachment {name!r} would be written outside the replay folder", path)
    return clean


def _cell_attachment(metadata: dict[str, str], names: list[str]) -> str | None:
    """The attached cell file of a recording that does not name it: by the original file name."""
    original = metadata.get("cell_file", "")
    base = posixpath.basename(original.replace("\\", "/"))
    matches = [n for n in names if posixpath.basename(n) == base and not n.startswith("dbc/")]
    return matches[0] if len(matches) == 1 else None
