"""What a replay reads from a recording: its run metadata, its files, and each controller's record.

This is the reading half of `plcnet replay --verify` (the re-execution is the runtime's, in
`plcnet.runtime.replay`, because only the runtime may build controllers). A recording is
self-contained: `RecordedRun.write_files(folder)` writes the attached cell file, its library and
the DBC files back into a folder, laid out as they were (`cells/robot_cell.yaml`,
`cells/library/*.yaml`, `dbc/...`), so the cell loads and refines from them alone.

`RecordedRun.records(nodes)` streams, in log-time order (equal times in file order, which is the
order the single-threaded scheduler did things in), what a replay needs of the named controllers:

- `ScanInputs`: the raw frames one scan read (a `ControlInputs` record), at the scan's time;
- `SentFrame`: a frame the controller sent (a `CanFrame`, direction tx, node = the controller);
- `FiredTransition`: a firing (a `NetFiring`) with its global id and the marking after it;
- `NodeEvent`: an event the controller logged (a `CellEvent`, all but start and stop): it marks a
  scan even when that scan read and sent nothing (a hold), and a `reset` or `resume` shows where
  the operator's reset took effect (a reset is a signal to the process, not a frame).

A damaged recording raises `CorruptRecording` once the records before the damage are read.
"""

from __future__ import annotations

import json
import os
import posixpath
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path

import can

from plcnet.errors import InputError
from plcnet.trace.reader import TraceReader, Truncation
from plcnet.trace.recorder import METADATA_NAME
from plcnet.trace.records import NS_PER_S, CanFrame, CellEvent, ControlInputs, EventKind, NetFiring

OPERATOR_EVENTS = frozenset({EventKind.RESET, EventKind.RESUME})
LIFE_EVENTS = frozenset({EventKind.START, EventKind.STOP})  # logged outside scans


@dataclass(frozen=True, slots=True)
class ScanInputs:
    time_ns: int
    node: str
    messages: tuple[can.Message, ...]


@dataclass(frozen=True, slots=True)
class SentFrame:
    time_ns: int
    node: str
    message: can.Message


@dataclass(frozen=True, slots=True)
class FiredTransition:
    time_ns: int
    node: str
    transition: str
    gid: str | None
    marking: tuple[str, ...]


@dataclass(frozen=True, slots=True)
class NodeEvent:
    time_ns: int
    node: str
    kind: str
    text: str


Record = ScanInputs | SentFrame | FiredTransition | NodeEvent


def seconds(time_ns: int) -> float:
    return time_ns / NS_PER_S


class RecordedRun:
    """A `plcnet run` recording opened for replay; an `InputError` if it is not one."""

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.reader = TraceReader(path)
        self.path = self.reader.path
        info = self.reader.metadata().get(METADATA_NAME)
        if info is None:
            raise InputError("no plcnet run metadata: not a plcnet recording, or cut before it", self.path)
        self.metadata: dict[str, str] = info
        self.clock = info.get("clock", "")
        self.bus = info.get("bus", "")
        self.nodes: tuple[str, ...] = tuple(n for n in info.get("nodes", "").split(",") if n)

    @property
    def truncation(self) -> Truncation | None:
        """Set after `records()` has been read to its end when the file ends early."""
        return self.reader.truncation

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
            raise InputError("the recording has no cell file attached", self.path)
        if not any(name.startswith("dbc/") for name in written):
            raise InputError("the recording has no DBC files attached", self.path)
        return root / _safe_name(cell, self.path)

    # -- the record of the controllers -------------------------------------------------------

    def records(self, nodes: Iterable[str] | None = None) -> Iterator[Record]:
        """The replay's records of `nodes` (default: every recorded controller), in log-time order."""
        wanted = frozenset(self.nodes if nodes is None else nodes)
        for record in self.reader.records(ControlInputs, CanFrame, NetFiring, CellEvent):
            if isinstance(record, CanFrame):
                if record.direction == "tx" and record.node in wanted:
                    yield SentFrame(record.time_ns, record.node, record.to_message())
            elif isinstance(record, ControlInputs):
                if record.node in wanted:
                    yield ScanInputs(record.time_ns, record.node, record.messages())
            elif isinstance(record, NetFiring):
                if record.controller in wanted:
                    yield FiredTransition(
                        record.time_ns, record.controller, record.transition, record.global_id, record.marking
                    )
            elif record.kind not in LIFE_EVENTS and record.node in wanted:  # a CellEvent
                yield NodeEvent(record.time_ns, record.node, record.kind, record.text)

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
