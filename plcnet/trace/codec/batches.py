"""The binary batches, one kind per topic: many records of one topic in one protobuf message.

A `Batch` collects records as the recorder writes them (each with its place in the recording's
write order) and `encode()`s them into one message; a `BatchCodec` reads one back into
`(time_ns, seq, record)` entries, or, for frames, straight into python-can messages. Fewer,
larger messages are what make a recording small: MCAP indexes every message with 16 bytes
outside the compressed chunks.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import can
from google.protobuf.message import DecodeError

from plcnet.trace.codec.columns import (
    FLAG_TABLE,
    MESSAGE_FLAGS,
    Frames,
    Names,
    Scalars,
    check_length,
    deltas,
    frame_columns,
    frame_flags,
    message_flags,
    names_of,
    optional_names_of,
    scalars_of,
    sums,
)
from plcnet.trace.codec.proto import CLASSES, schema_name
from plcnet.trace.records import (
    NS_PER_S,
    CanDecoded,
    CanFrame,
    ControlInputs,
    NetGate,
    RawFrame,
    RecordError,
    TraceRecord,
    WireTiming,
)

Entry = tuple[int, int, Any]  # (time_ns, seq, value)
_CHANNEL = CLASSES["Channel"]
OVERRUN, STALE = 1, 2  # a scan's marks


class Batch:
    """Records of one topic waiting to be written as one message."""

    MESSAGE = ""

    def __init__(self) -> None:
        self.times: list[int] = []
        self.seqs: list[int] = []
        self.names = Names()

    def __len__(self) -> int:
        return len(self.times)

    def add(self, record: Any, seq: int) -> None:  # pragma: no cover - every batch defines it
        raise NotImplementedError

    def _columns(self) -> dict[str, Any]:  # pragma: no cover - every batch defines it
        raise NotImplementedError

    def log_time(self) -> int:
        """The message's log time: its earliest record's (a chunk's start then bounds them all)."""
        return min(self.times)

    def encode(self) -> bytes:
        message = CLASSES[self.MESSAGE](
            time=deltas(self.times), seq=deltas(self.seqs), strings=self.names.names, **self._columns()
        )
        return message.SerializeToString()


class FrameBatch(Batch):
    MESSAGE = "CanFrameBatch"

    def __init__(self) -> None:
        super().__init__()
        self.node: list[int] = []
        self.frames = Frames()

    def add_message(self, msg: can.Message, time_ns: int, node: str | None, direction: str, seq: int) -> None:
        """The recorder's hot path: a python-can message, without building its record."""
        self.times.append(time_ns)
        self.seqs.append(seq)
        self.node.append(self.names.optional(node))
        self.frames.add(msg.arbitration_id, message_flags(msg, direction == "tx"), msg.dlc, bytes(msg.data),
                        msg.channel)

    def add(self, record: CanFrame, seq: int) -> None:
        frame = record.frame
        self.times.append(frame.time_ns)
        self.seqs.append(seq)
        self.node.append(self.names.optional(record.node))
        self.frames.add(
            frame.frame_id, frame_flags(frame, record.direction == "tx"), frame.dlc, frame.data, frame.channel
        )

    def _columns(self) -> dict[str, Any]:
        return {"node": self.node, **self.frames.columns(_CHANNEL)}


class DecodedBatch(Batch):
    MESSAGE = "CanDecodedBatch"

    def __init__(self) -> None:
        super().__init__()
        self.id: list[int] = []
        self.name: list[int] = []
        self.node: list[int] = []
        self.signals: list[int] = []
        self.signal: list[int] = []
        self.values = Scalars(self.names)
        # What each signal and value adds to the columns, by (name, type, value): a cell's frames
        # repeat a few values of each signal, though hardly ever all of a frame's at once (its
        # alive counter and CRC change each time). The names table is this batch's own.
        self._added: dict[tuple[str, type, Any], tuple[int, int, int, Any]] = {}

    def add(self, record: CanDecoded, seq: int) -> None:
        self.times.append(record.time_ns)
        self.seqs.append(seq)
        self.id.append(record.frame_id)
        self.name.append(self.names.of(record.name))
        self.node.append(self.names.optional(record.node))
        self.signals.append(len(record.signals))
        values, added = self.values, self._added
        signal, kinds = self.signal, values.kinds
        columns = (values.ints, values.floats, values.texts)
        for name, value in record.signals.items():
            try:
                key: tuple[str, type, Any] | None = (name, type(value), value)
                known = added.get(key)  # type: ignore[arg-type]
            except TypeError:  # a value that is not hashable: added as it is, not remembered
                key, known = None, None
            if known is None:
                known = self._add_signal(name, value)
                if key is not None:
                    added[key] = known
                continue
            index, kind, column, cell = known
            signal.append(index)
            kinds.append(kind)
            if column >= 0:
                columns[column].append(cell)

    def _add_signal(self, name: str, value: Any) -> tuple[int, int, int, Any]:
        """Add one signal's columns; what they got: its name's index, the value's kind, which of
        the value columns (ints, floats, texts; -1: none) got what."""
        values = self.values
        columns = (values.ints, values.floats, values.texts)
        lengths = [len(column) for column in columns]
        index = self.names.of(name)
        self.signal.append(index)
        values.add(value)
        for number, column in enumerate(columns):
            if len(column) > lengths[number]:
                return index, values.kinds[-1], number, column[-1]
        return index, values.kinds[-1], -1, None

    def _columns(self) -> dict[str, Any]:
        return {
            "id": self.id, "name": self.name, "node": self.node, "signals": self.signals,
            "signal": self.signal, **self.values.columns(),
        }


class GateBatch(Batch):
    MESSAGE = "NetGateBatch"

    def __init__(self) -> None:
        super().__init__()
        self.controller: list[int] = []
        self.signal: list[int] = []
        self.values = Scalars(self.names)

    def add(self, record: NetGate, seq: int) -> None:
        self.times.append(record.time_ns)
        self.seqs.append(seq)
        self.controller.append(self.names.of(record.controller))
        self.signal.append(self.names.of(record.signal))
        self.values.add(record.value)

    def _columns(self) -> dict[str, Any]:
        return {"controller": self.controller, "signal": self.signal, **self.values.columns()}


class InputsBatch(Batch):
    MESSAGE = "ControlInputsBatch"

    def __init__(self) -> None:
        super().__init__()
        self.node: list[int] = []
        self.count: list[int] = []
        self.frame_time: list[int] = []
        self.frames = Frames()
        self.lateness: list[float] = []
        self.skipped: list[int] = []
        self.marks: list[int] = []

    def add(self, record: ControlInputs, seq: int) -> None:
        stamp = record.time_ns
        self.times.append(stamp)
        self.seqs.append(seq)
        self.node.append(self.names.of(record.node))
        self.count.append(len(record.frames))
        self.lateness.append(record.lateness)
        self.skipped.append(record.skipped)
        self.marks.append((OVERRUN if record.overrun else 0) | (STALE if record.stale else 0))
        add = self.frames.add
        for frame in record.frames:
            self.frame_time.append(frame.time_ns - stamp)
            add(frame.frame_id, frame_flags(frame), frame.dlc, frame.data, frame.channel)

    def add_messages(
        self, node: str, messages: Sequence[can.Message], time_ns: int, lateness: float, skipped: int,
        overrun: bool, stale: bool, seq: int,
    ) -> None:
        """The recorder's hot path: a scan's input image as python-can messages, every frame at
        the scan's time (what `add` gets from `Recorder.record_inputs`' record), without it."""
        self.times.append(time_ns)
        self.seqs.append(seq)
        self.node.append(self.names.of(node))
        self.count.append(len(messages))
        self.lateness.append(lateness)
        self.skipped.append(skipped)
        self.marks.append((OVERRUN if overrun else 0) | (STALE if stale else 0))
        add, frame_time = self.frames.add, self.frame_time
        for msg in messages:
            frame_time.append(0)
            add(msg.arbitration_id, message_flags(msg), msg.dlc, bytes(msg.data), msg.channel)

    def _columns(self) -> dict[str, Any]:
        return {"node": self.node, "frames": self.count, "frame_time": self.frame_time,
                **self.frames.columns(_CHANNEL), "lateness": self.lateness, "skipped": self.skipped,
                "marks": self.marks}


# -- reading ---------------------------------------------------------------------------------


class WireBatch(Batch):
    MESSAGE = "WireTimingBatch"

    def __init__(self) -> None:
        super().__init__()
        self.id: list[int] = []
        self.extended: list[int] = []
        self.node: list[int] = []
        self.waited: list[int] = []
        self.on_wire: list[int] = []
        self.busy: list[float] = []
        self.losses: list[int] = []
        self.errors: list[int] = []

    def add(self, record: WireTiming, seq: int) -> None:
        self.times.append(record.time_ns)
        self.seqs.append(seq)
        self.id.append(record.frame_id)
        self.extended.append(1 if record.extended else 0)
        self.node.append(self.names.optional(record.node))
        self.waited.append(record.time_ns - record.queued_ns)
        self.on_wire.append(record.time_ns - record.started_ns)
        self.busy.append(record.busy_s)
        self.losses.append(record.losses)
        self.errors.append(record.errors)

    def _columns(self) -> dict[str, Any]:
        return {"id": self.id, "extended": self.extended, "node": self.node, "waited": self.waited,
                "on_wire": self.on_wire, "busy": self.busy, "losses": self.losses, "errors": self.errors}


def _parse(message: str, data: bytes) -> tuple[Any, list[int], list[int]]:
    try:
        batch = CLASSES[message].FromString(data)
    except DecodeError as exc:
        raise RecordError(f"not a {schema_name(message)} message: {exc}") from None
    times, seqs = sums(batch.time), sums(batch.seq)
    check_length("seq", seqs, len(times))
    return batch, times, seqs


def _frames(data: bytes) -> list[Entry]:
    batch, times, seqs = _parse(FrameBatch.MESSAGE, data)
    n = len(times)
    check_length("node", batch.node, n)
    nodes = optional_names_of(batch.strings, batch.node)
    ids, flags, dlcs, payloads, channels = frame_columns(batch, n)
    entries = []
    add = entries.append
    table = FLAG_TABLE
    columns = zip(times, seqs, ids, flags, dlcs, payloads, channels, nodes, strict=True)
    for t, s, i, f, d, p, c, node in columns:
        ext, rem, err, fd, brs, esi, direction = table[f]
        add((t, s, CanFrame(RawFrame(t, i, ext, rem, err, fd, brs, esi, d, p, c), node, direction)))
    return entries


def _frame_messages(data: bytes) -> list[Entry]:
    """The frames as the positional arguments of python-can messages (`can.Message(*value)`,
    what `TraceReader.frames()` yields), no record between, the data as a `bytearray` the message
    keeps. Tuples of plain values, which the garbage collector stops tracking: a reader holding a
    chunk's frames makes no collection slower (the reader's hot path, python-can's own BLF reader
    its measure)."""
    batch, times, seqs = _parse(FrameBatch.MESSAGE, data)
    n = len(times)
    check_length("node", batch.node, n)
    ids, flags, dlcs, payloads, channels = frame_columns(batch, n, mutable=True)
    table = MESSAGE_FLAGS
    ns = NS_PER_S
    entries = []
    add = entries.append
    for t, s, i, f, d, p, c in zip(times, seqs, ids, flags, dlcs, payloads, channels, strict=True):
        ext, rem, err, fd, rx, brs, esi = table[f]
        add((t, s, (t // ns + (t % ns) / ns, i, ext, rem, err, c, d, p, fd, rx, brs, esi)))
    return entries


def _decoded(data: bytes) -> list[Entry]:
    batch, times, seqs = _parse(DecodedBatch.MESSAGE, data)
    n = len(times)
    strings = batch.strings
    for name in ("id", "name", "node", "signals"):
        check_length(name, getattr(batch, name), n)
    counts = list(batch.signals)
    signal_names = names_of(strings, batch.signal)
    values = scalars_of(batch, strings)
    check_length("signal", signal_names, sum(counts))
    check_length("kind", values, sum(counts))
    names, nodes = names_of(strings, batch.name), optional_names_of(strings, batch.node)
    entries = []
    at = 0
    for t, s, frame_id, name, node, k in zip(times, seqs, batch.id, names, nodes, counts, strict=True):
        signals = dict(zip(signal_names[at:at + k], values[at:at + k], strict=True))
        at += k
        entries.append((t, s, CanDecoded(t, frame_id, name, node, signals)))
    return entries


def _gates(data: bytes) -> list[Entry]:
    batch, times, seqs = _parse(GateBatch.MESSAGE, data)
    strings = batch.strings
    controllers, signals = names_of(strings, batch.controller), names_of(strings, batch.signal)
    values = scalars_of(batch, strings)
    for name, column in (("controller", controllers), ("signal", signals), ("kind", values)):
        check_length(name, column, len(times))
    return [
        (t, s, NetGate(t, controller, signal, value))
        for t, s, controller, signal, value in zip(times, seqs, controllers, signals, values, strict=True)
    ]


def _inputs(data: bytes) -> list[Entry]:
    batch, times, seqs = _parse(InputsBatch.MESSAGE, data)
    n = len(times)
    check_length("frames", batch.frames, n)
    nodes = names_of(batch.strings, batch.node)
    check_length("node", nodes, n)
    counts = list(batch.frames)
    total = sum(counts)
    offsets = list(batch.frame_time)
    check_length("frame_time", offsets, total)
    ids, flags, dlcs, payloads, channels = frame_columns(batch, total)
    lateness, skipped, marks = list(batch.lateness), list(batch.skipped), list(batch.marks)
    for name, column in (("lateness", lateness), ("skipped", skipped), ("marks", marks)):
        check_length(name, column, n)
    if any(not late >= 0 for late in lateness) or any(mark > OVERRUN | STALE for mark in marks):
        raise RecordError("a damaged batch: a scan's lateness or marks out of range")
    entries = []
    at = 0
    table = FLAG_TABLE
    scans = zip(times, seqs, nodes, counts, lateness, skipped, marks, strict=True)
    for t, s, node, k, late, skip, mark in scans:
        frames = []
        for j in range(at, at + k):
            ext, rem, err, fd, brs, esi, direction = table[flags[j]]
            if direction == "tx":
                raise RecordError("a damaged batch: an input frame marked as sent")
            frames.append(RawFrame(t + offsets[j], ids[j], ext, rem, err, fd, brs, esi, dlcs[j], payloads[j],
                                   channels[j]))
        at += k
        entries.append((t, s, ControlInputs(
            t, node, tuple(frames), late, skip, mark & OVERRUN == OVERRUN, mark & STALE == STALE
        )))
    return entries


def _wire(data: bytes) -> list[Entry]:
    batch, times, seqs = _parse(WireBatch.MESSAGE, data)
    n = len(times)
    columns = {name: list(getattr(batch, name)) for name in
               ("id", "extended", "node", "waited", "on_wire", "busy", "losses", "errors")}
    for name, column in columns.items():
        check_length(name, column, n)
    nodes = optional_names_of(batch.strings, columns["node"])
    entries = []
    rows = zip(times, seqs, columns["id"], columns["extended"], nodes, columns["waited"], columns["on_wire"],
               columns["busy"], columns["losses"], columns["errors"], strict=True)
    for t, s, frame_id, extended, node, waited, on_wire, busy, losses, errors in rows:
        if extended > 1 or on_wire > waited or waited > t or not busy >= 0:
            raise RecordError("a damaged batch: a frame's wire times out of order")
        entries.append((t, s, WireTiming(t, frame_id, extended == 1, node, t - waited, t - on_wire, busy,
                                         losses, errors)))
    return entries


def _count(message: str) -> Callable[[bytes], tuple[int, int, int]]:
    def count(data: bytes) -> tuple[int, int, int]:
        """How many records, the earliest and the latest time: what a reader counts of a topic it
        does not decode."""
        _batch, times, _seqs = _parse(message, data)
        return len(times), min(times, default=0), max(times, default=0)

    return count


@dataclass(frozen=True)
class BatchCodec:
    """How one topic's records go into batches and come back."""

    kind: type[TraceRecord]
    batch: Callable[[], Batch]
    message: str
    records: Callable[[bytes], list[Entry]]
    messages: Callable[[bytes], list[Entry]] | None = None  # frames: python-can messages' arguments

    @property
    def schema_name(self) -> str:
        return schema_name(self.message)

    def count(self, data: bytes) -> tuple[int, int, int]:
        return _count(self.message)(data)

    def encode(self, records: Sequence[TraceRecord], seqs: Sequence[int]) -> tuple[int, bytes]:
        """Records (with their places in the write order) as one message: its log time and bytes."""
        batch = self.batch()
        for record, seq in zip(records, seqs, strict=True):
            batch.add(record, seq)
        return batch.log_time(), batch.encode()


CODECS: tuple[BatchCodec, ...] = (
    BatchCodec(CanFrame, FrameBatch, FrameBatch.MESSAGE, _frames, _frame_messages),
    BatchCodec(CanDecoded, DecodedBatch, DecodedBatch.MESSAGE, _decoded),
    BatchCodec(NetGate, GateBatch, GateBatch.MESSAGE, _gates),
    BatchCodec(ControlInputs, InputsBatch, InputsBatch.MESSAGE, _inputs),
    BatchCodec(WireTiming, WireBatch, WireBatch.MESSAGE, _wire),
)
