"""Reading a recording back: typed records in log-time order, and a cut file told from a damaged one.

`TraceReader.records(NetFiring, CellEvent)` yields the records of those topics (every plcnet
topic without arguments), `frames()` the CAN frames as python-can messages, and `messages()` the
raw JSON of any topic, plcnet's or not, for tools that want it.

The reader streams the file from its start with mcap's public `StreamReader`, one top-level record
(a chunk) at a time, so it needs no summary section and reads a recording whose writer was killed.
When reading stops early it decides why:

- cut: the file is not finished (it does not end with the MCAP magic) and it ends inside the
  record that failed, so that record never reached the disk whole. Every complete chunk is
  yielded and `truncation` says "FILE: cut at byte N after M messages (last complete
  chunk at T s)", T counted from the first message.
- damaged: anything else, a record that is all there but does not decode (a chunk's CRC does not
  match, its compressed data or its records are broken, a message is not JSON or lacks a field its
  schema requires). That is a `CorruptRecording`, an `InputError` naming the file, the topic and
  the log time (for a damaged chunk: its first byte and the log times it covers), raised after
  every message before it in log-time order was yielded. It is never taken for a cut.

A file that is not MCAP at all is an `InputError` when the reader is made. Only mcap's public API
is used (`StreamReader`, `make_reader`, the record classes, `ReadDataStream` for the 9-byte header
of the record a cut went through).

Log-time order without loading the whole file, like mcap's own indexed reader but streaming: the
start times of all chunks are known in advance (from the summary's chunk index, or from a pass
over the chunk records when the file has no summary), so after reading the chunk that ends at
byte E every message earlier than the earliest start of the chunks after E can go. A recorder's
chunks rarely overlap, so about one chunk is held in memory. Equal times keep file order.
"""

from __future__ import annotations

import contextlib
import io
import json
import math
import os
import struct
import zlib
from bisect import bisect_left, bisect_right
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from operator import itemgetter
from typing import IO, Any, BinaryIO, NamedTuple, TypeVar

import can
import zstandard
from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Attachment, Channel, Chunk, DataEnd, Footer, Message, Metadata, Schema
from mcap.stream_reader import CRCValidationError, StreamReader
from mcap.summary import Summary

from plcnet.errors import InputError
from plcnet.trace.codec import BatchCodec, Entry, channel_codec, unwrap
from plcnet.trace.records import NS_PER_S, RECORD_TYPES, CanFrame, RecordError, TraceRecord
from plcnet.trace.streams import stream_name

MCAP_MAGIC = b"\x89MCAP0\r\n"
RECORD_HEADER = 9  # an MCAP record's opcode (1 byte) and length (8 bytes)
CHUNK_OPCODE = 0x06
FOOTER_OPCODE = 0x02
FOOTER_LENGTH = RECORD_HEADER + 8 + 8 + 4  # summary start, summary offset start, summary CRC

# What mcap and its decompressors raise on a file that ends early or is damaged; which of the two
# it was is decided from where the file ends (see `TraceReader._is_cut`). A damaged length field
# makes them ask for more bytes than exist or fit: OverflowError, or a MemoryError at once.
_READ_ERRORS = (McapError, ValueError, KeyError, struct.error, zstandard.ZstdError, RuntimeError, EOFError,
                OverflowError, MemoryError)
# What decoding one message's JSON into its record raises when the message is damaged.
_DECODE_ERRORS = (ValueError, TypeError, IndexError, KeyError, RecordError)

R = TypeVar("R", bound=TraceRecord)
Decoder = Callable[[bytes], Any]
Item = tuple[int, int, Any]  # (log time, place in the write order, value): a batch's entries as they are
_JSON = json.JSONDecoder()


class TraceMessage(NamedTuple):
    """One recorded message: its topic, log time in nanoseconds and decoded JSON (raw if not JSON)."""

    topic: str
    log_time_ns: int
    data: Any

    @property
    def log_time(self) -> float:
        return self.log_time_ns / NS_PER_S


@dataclass(frozen=True)
class TraceAttachment:
    name: str
    media_type: str
    data: bytes
    log_time_ns: int


@dataclass(frozen=True)
class Truncation:
    """Where a cut recording stops (`cut_at`, its size), where its incomplete record began
    (`record_at`), and how much came before: the log time the last complete chunk ends at (on
    the run's clock, as every time a replay names) and how far into the file that is (a part of a
    rotated recording begins late in its run)."""

    path: str
    cut_at: int
    record_at: int
    messages: int
    last_chunk_s: float | None  # into the file: from its first message's log time
    last_chunk_ns: int | None = None  # the log time itself

    def line(self) -> str:
        if self.last_chunk_s is None:
            where = "no complete chunk"
        elif self.last_chunk_ns is None:
            where = f"last complete chunk at {self.last_chunk_s:.6f} s"
        else:
            where = (f"last complete chunk ends at t={_time_text(self.last_chunk_ns)}, "
                     f"{self.last_chunk_s:.6f} s into the file")
        return f"{self.path}: cut at byte {self.cut_at} after {self.messages} messages ({where})"


def _time_text(time_ns: int) -> str:
    sec, nsec = divmod(time_ns, NS_PER_S)
    return f"{sec}.{nsec:09d} s"


class CorruptRecording(InputError):
    """A record that is all in the file but does not decode: never a cut, always an error."""

    def __init__(
        self,
        path: str,
        detail: str,
        *,
        topic: str | None = None,
        log_time_ns: int | None = None,
        offset: int | None = None,
        span_ns: tuple[int, int] | None = None,
    ) -> None:
        if log_time_ns is not None:
            on = f" on {topic}" if topic else ""
            where = f"corrupt record{on} at log time {_time_text(log_time_ns)}"
        else:
            where = f"corrupt record at byte {offset}"
            if span_ns is not None:
                where += f" (a chunk of log times {_time_text(span_ns[0])} to {_time_text(span_ns[1])})"
        super().__init__(f"{where}: {detail}", path)
        self.topic = topic
        self.log_time_ns = log_time_ns
        self.offset = offset


@dataclass(frozen=True)
class _Channel:
    """How the messages of one channel are read: one value each (`decode`), many (`batch`: a
    plcnet batch), or only counted (a topic not asked for; `count` for a batch's records)."""

    topic: str
    decode: Decoder | None = None
    batch: Callable[[bytes], list[Entry]] | None = None
    count: Callable[[bytes], tuple[int, int, int]] | None = None


View = Callable[[Channel, BatchCodec | None], _Channel]


def _counted(channel: Channel, codec: BatchCodec | None) -> _Channel:
    return _Channel(channel.topic, count=None if codec is None else codec.count)


@dataclass(frozen=True)
class _Layout:
    """Each chunk's end offset and first log time in file order, and how far the layout is known."""

    ends: list[int]
    starts: list[int]
    spans: dict[int, tuple[int, int, int]]  # end offset -> (start offset, first and last log time)
    known_to: float  # where the pass over the chunks stopped (a cut file); beyond it: unknown
    message_count: int | None = None  # what the summary's statistics count (None: no statistics)

    def later_start(self, end: int) -> float:
        """The earliest first log time of the chunks after byte `end` (-1: unknown, hold)."""
        if end > self.known_to:
            return -1
        index = bisect_right(self.ends, end)
        return min(self.starts[index:], default=math.inf)


def _damage(exc: BaseException) -> str:
    if isinstance(exc, MemoryError | OverflowError):
        return "a length field in it claims more bytes than the file holds"
    if isinstance(exc, CRCValidationError) and isinstance(exc.record, DataEnd):
        # every chunk passed its own CRC: what changed lies between them (a message index, ...)
        return "the data section fails its CRC (a byte outside every chunk changed)"
    return " ".join(str(exc).split()) or type(exc).__name__


def _size(file: IO[bytes]) -> int:
    """How long the file is now (a file object need not have a descriptor to ask)."""
    return file.seek(0, os.SEEK_END)


class TraceReader:
    """A recording on disk, or in a seekable binary file object. Each `records()`, `messages()` or
    `frames()` reads the file again (a file name: opening it each time; a file object: from its
    first byte, where the recording starts).

    A file object stays its owner's: the reader never closes it, and names it in errors by its
    file name, or its type when it has none ("<BytesIO>"). Cut or damaged, it is judged as a file
    on disk is, by where its data ends."""

    def __init__(self, path: str | os.PathLike[str] | BinaryIO) -> None:
        self._source: BinaryIO | None = None
        if isinstance(path, (str, os.PathLike)):
            self.path = os.fspath(path)
        else:
            self.path = stream_name(path)
            if isinstance(path, io.TextIOBase):
                raise TypeError(f"a recording is binary: {self.path} is a text file")
            if not path.seekable():
                raise TypeError(f"reading a recording seeks: {self.path} is not seekable")
            self._source = path
        self.truncation: Truncation | None = None
        # The file's size when a pass over its attachments or metadata ran into its cut end (those
        # found are those before the cut; a missing one may be past it).
        self.cut_before_end: int | None = None
        self.message_count: int | None = None
        self.topic_counts: dict[str, int] = {}
        self.log_times: tuple[int, int] | None = None
        try:
            with self._open() as file:
                head = file.read(len(MCAP_MAGIC))
        except OSError as exc:
            reason = exc.strerror or _damage(exc)
            raise InputError(f"cannot read the recording: {reason}", self.path) from None
        if not head:
            raise InputError("empty file, not an MCAP recording", self.path)
        if head != MCAP_MAGIC[: len(head)]:
            raise InputError("not an MCAP recording (bad magic bytes)", self.path)

    @contextlib.contextmanager
    def _open(self) -> Iterator[IO[bytes]]:
        """The file at its first byte: opened for the path (and closed after), or the file object
        (left open; an unbuffered one read through a buffer that is detached after)."""
        source = self._source
        if source is None:
            with open(self.path, "rb") as file:
                yield file
            return
        if isinstance(source, io.RawIOBase):
            buffered = io.BufferedReader(source)
            try:
                buffered.seek(0)
                yield buffered
            finally:
                buffered.detach()
            return
        source.seek(0)
        yield source

    # -- records -----------------------------------------------------------------------------

    def records(self, *kinds: type[R]) -> Iterator[R]:
        """The records of `kinds` (default: every plcnet topic) in log-time order; messages of
        other topics are skipped. A damaged record raises `CorruptRecording` once the records read
        before it are yielded. After the iteration, `truncation` tells whether the file was cut,
        `message_count` how many messages (of all topics) it held, `topic_counts` how many of each
        topic and `log_times` the first and last log time of any of them."""
        by_topic = {kind.TOPIC.topic: kind for kind in (kinds or RECORD_TYPES)}

        def view(channel: Channel, codec: BatchCodec | None) -> _Channel:
            kind = by_topic.get(channel.topic)
            if kind is None:
                return _counted(channel, codec)
            if codec is not None and codec.kind is kind:
                return _Channel(channel.topic, batch=codec.records)
            if channel.message_encoding != "json":
                encoding = channel.message_encoding

                def not_json(_data: bytes) -> Any:
                    raise RecordError(f"the channel's encoding is {encoding!r}, not json")

                return _Channel(channel.topic, not_json)
            from_json = kind.from_json
            decode = _JSON.decode
            return _Channel(channel.topic, lambda data: from_json(decode(data.decode())))

        for item in self._ordered(view):
            yield item[2]

    def frames(self) -> Iterator[can.Message]:
        """The recorded CAN frames as python-can messages, in time order (from a binary channel
        straight to the messages, no record between)."""
        topic = CanFrame.TOPIC.topic

        def view(channel: Channel, codec: BatchCodec | None) -> _Channel:
            if channel.topic != topic:
                return _counted(channel, codec)
            if codec is not None and codec.kind is CanFrame and codec.messages is not None:
                return _Channel(topic, batch=codec.messages)
            if channel.message_encoding != "json":
                encoding = channel.message_encoding

                def not_json(_data: bytes) -> Any:
                    raise RecordError(f"the channel's encoding is {encoding!r}, not json")

                return _Channel(topic, not_json)
            decode = _JSON.decode
            from_json = CanFrame.from_json
            return _Channel(topic, lambda data: from_json(decode(data.decode())).to_message())

        message = can.Message
        for item in self._ordered(view):
            value = item[2]  # a batch's frame: the message's arguments (see `codec.batches`)
            yield message(*value) if type(value) is tuple else value

    def messages(self, topics: Iterable[str] | None = None) -> Iterator[TraceMessage]:
        """Every message (of `topics`, if given) in log-time order, JSON decoded (raw bytes for
        channels not in JSON): the view for tools that read any MCAP file, not only plcnet's."""
        wanted = None if topics is None else frozenset(topics)
        decode = _JSON.decode

        def view(channel: Channel, codec: BatchCodec | None) -> _Channel:
            if wanted is not None and channel.topic not in wanted:
                return _counted(channel, codec)
            topic = channel.topic  # each value: (topic, its JSON)
            if codec is not None:
                records = codec.records
                return _Channel(topic, batch=lambda data: [
                    (stamp, seq, (topic, record.to_json())) for stamp, seq, record in records(data)
                ])
            if channel.message_encoding == "json":
                return _Channel(topic, lambda data: (topic, decode(data.decode())))
            return _Channel(topic, lambda data: (topic, bytes(data)))

        make = tuple.__new__  # TraceMessage(...) without NamedTuple's Python-level __new__
        return (make(TraceMessage, (item[2][0], item[0], item[2][1])) for item in self._ordered(view))

    def first_log_time_ns(self) -> int | None:
        """The earliest log time of any chunk, None for a recording without a complete chunk."""
        return min(self._layout().starts, default=None)

    # -- log-time order ----------------------------------------------------------------------

    def _ordered(self, view: View) -> Iterator[Item]:
        """Every wanted item in log-time order, and at equal times in the order it was written
        (its place in the write order where the recording numbers its records, else file order)."""
        layout = self._layout()
        held: list[Item] = []
        by_time = itemgetter(0)
        by_order = itemgetter(0, 1)
        damage: list[CorruptRecording] = []
        for end, batch, ordered in self._batches(view, layout, damage):
            if batch:
                overlaps = bool(held) and by_order(batch[0]) < by_order(held[-1])
                held.extend(batch)
                if overlaps or not ordered:
                    held.sort(key=by_order)
            if not held:
                continue
            watermark = layout.later_start(end)
            if watermark > held[-1][0]:
                yield from held
                held = []
                continue
            cut = bisect_left(held, watermark, key=by_time)
            if cut:
                yield from held[:cut]
                del held[:cut]
        yield from held
        if damage:
            raise damage[0]

    def _batches(
        self, view: View, layout: _Layout, damage: list[CorruptRecording]
    ) -> Iterator[tuple[int, list[Item], bool]]:
        """The wanted messages of each top-level record (a chunk, or a message outside chunks),
        with the byte it ends at and whether their log times never decrease; sets `truncation`
        or appends to `damage` where reading stops."""
        channels: dict[int, _Channel] = {}
        schemas: dict[int, str] = {}
        numbered = False  # a recording with plcnet batches numbers its JSON messages too
        near = 0  # the last place in the write order read, to unwrap a message's 32-bit sequence
        per_channel: dict[int, int] = {}
        count = 0
        messages = 0  # MCAP message records (a batch is one), against the summary's statistics
        first_ns: int | None = None
        last_ns = -1
        last_complete_ns: int | None = None  # the last log time of the last record read whole
        self.truncation = None
        self.message_count = None
        self.topic_counts = {}
        self.log_times = None
        damaged: CorruptRecording | None = None
        batch: list[Item] = []
        batch_end = len(MCAP_MAGIC)  # where the last record read whole ends
        latest = -1  # of the wanted messages of the record being read
        record_last = -1  # of all its messages
        ordered = True
        shared = self._source is not None  # others may move the file while a batch is out
        with self._open() as file:
            tell = file.tell
            # validate_crcs: mcap checks each chunk's CRC (and the data section's, where written)
            records = StreamReader(file, emit_chunks=False, validate_crcs=True).records
            error: BaseException | None = None
            stopped_at = 0
            try:
                for record in records:
                    here = tell()
                    if here != batch_end:
                        if record_last >= 0:
                            last_complete_ns, record_last = record_last, -1
                        if batch:
                            yield batch_end, batch, ordered
                            batch = []
                            if shared:
                                file.seek(here)
                        batch_end = here
                        latest = -1
                        ordered = True
                    kind = type(record)
                    if kind is Message:
                        messages += 1
                        channel_id = record.channel_id
                        info = channels.get(channel_id)
                        if info is None:
                            detail = f"a message on channel {channel_id}, never defined"
                            damaged = CorruptRecording(self.path, detail, log_time_ns=record.log_time)
                            break
                        stamp = record.log_time
                        if info.batch is not None or info.count is not None:
                            # a plcnet batch: its records are counted, and their times
                            try:
                                entries = self._entries(info, record)
                            except _DECODE_ERRORS as exc:
                                damaged = CorruptRecording(
                                    self.path, _damage(exc), topic=info.topic, log_time_ns=stamp
                                )
                                break
                            if not entries:
                                continue
                            n, low, high = entries[0]
                            count += n
                            per_channel[channel_id] += n
                            if first_ns is None or low < first_ns:
                                first_ns = low
                            if high > last_ns:
                                last_ns = high
                            if high > record_last:
                                record_last = high
                            if len(entries) > 1:
                                batch.extend(entries[1])  # no copy: fewer objects for the collector
                                near = entries[1][0][1]
                                ordered = False
                            continue
                        count += 1
                        per_channel[channel_id] += 1
                        if first_ns is None or stamp < first_ns:
                            first_ns = stamp
                        if stamp > last_ns:
                            last_ns = stamp
                        if stamp > record_last:
                            record_last = stamp
                        if info.decode is None:
                            continue
                        try:
                            value = info.decode(record.data)
                        except _DECODE_ERRORS as exc:
                            damaged = CorruptRecording(
                                self.path, _damage(exc), topic=info.topic, log_time_ns=stamp
                            )
                            break
                        own = getattr(value, "time_ns", stamp)  # a record's own time (plcnet's topics)
                        if own != stamp:
                            damaged = CorruptRecording(
                                self.path, f"the record's own time {_time_text(own)} is not its "
                                f"message's log time", topic=info.topic, log_time_ns=stamp)
                            break
                        if stamp < latest:
                            ordered = False
                        latest = max(latest, stamp)
                        seq = 0
                        if numbered:
                            seq = near = unwrap(record.sequence, near)
                        batch.append((stamp, seq, value))
                    elif kind is Channel:
                        codec = channel_codec(record.message_encoding, schemas.get(record.schema_id))
                        numbered = numbered or codec is not None
                        channels[record.id] = view(record, codec)
                        per_channel.setdefault(record.id, 0)
                    elif kind is Schema:
                        schemas[record.id] = record.name
                    elif kind is DataEnd or kind is Footer:
                        break
            except _READ_ERRORS as exc:
                error, stopped_at = exc, tell()
            if record_last >= 0:
                last_complete_ns = record_last
            if batch:
                yield batch_end, batch, ordered
            self.message_count = count
            self.log_times = None if first_ns is None else (first_ns, last_ns)
            for channel_id, seen in per_channel.items():
                if seen:
                    topic = channels[channel_id].topic
                    self.topic_counts[topic] = self.topic_counts.get(topic, 0) + seen
            if damaged is None:
                stop = self._stop_reason(file, error, stopped_at, batch_end, layout)
                if isinstance(stop, CorruptRecording):
                    damaged = stop
                elif stop is None and layout.message_count not in (None, messages):
                    damaged = CorruptRecording(
                        self.path, f"the data section holds {messages} messages, its summary counts "
                        f"{layout.message_count}", offset=len(MCAP_MAGIC))
                elif stop is not None:
                    last_s = None
                    if last_complete_ns is not None and first_ns is not None:
                        last_s = (last_complete_ns - first_ns) / NS_PER_S
                    self.truncation = Truncation(self.path, stop, batch_end, count, last_s,
                                                 last_complete_ns if last_s is not None else None)
            if damaged is not None:
                damage.append(damaged)

    @staticmethod
    def _entries(info: _Channel, record: Message) -> tuple[Any, ...]:
        """A batch message's (count, earliest, latest time), and its entries if they are wanted.
        A record earlier than its message's log time is damage: the chunk's start time, which
        the log-time order relies on, would not bound it."""
        if info.batch is None:
            counted = info.count(record.data)  # type: ignore[misc]
            entries: list[Entry] | None = None
        else:
            entries = info.batch(record.data)
            times = [entry[0] for entry in entries]
            counted = (len(entries), min(times, default=0), max(times, default=0))
        if not counted[0]:
            return ()
        if counted[1] < record.log_time:
            raise RecordError("a record of the batch is earlier than the batch's log time")
        return (counted,) if entries is None else (counted, entries)

    def _stop_reason(
        self, file: IO[bytes], error: BaseException | None, stopped_at: int, record_at: int, layout: _Layout
    ) -> int | CorruptRecording | None:
        """Why reading stopped before the end of a finished file: the byte the file was cut at, the
        damage it met, or None (it did not)."""
        size = _size(file)
        if error is None:
            return None if self._finished(file, size) else size  # cut after its last message
        if self._is_cut(file, size, record_at):
            return size
        span = layout.spans.get(stopped_at)  # a chunk read whole and then refused
        return CorruptRecording(
            self.path, _damage(error), offset=record_at if span is None else span[0],
            span_ns=None if span is None else (span[1], span[2]),
        )

    @staticmethod
    def _finished(file: IO[bytes], size: int) -> bool:
        """Whether the file ends with the MCAP magic, as a writer that finished leaves it."""
        if size < 2 * len(MCAP_MAGIC):
            return False
        file.seek(size - len(MCAP_MAGIC))
        return file.read(len(MCAP_MAGIC)) == MCAP_MAGIC

    @staticmethod
    def _is_cut(file: IO[bytes], size: int, start: int) -> bool:
        """Whether the file ends inside the record that begins at byte `start`, so that record
        never reached the disk whole (a killed writer) rather than being damaged. A finished file
        (ending with the MCAP magic) is never cut. Only the record's opcode and length are read,
        with mcap's public `ReadDataStream`."""
        if TraceReader._finished(file, size):
            return False
        if start >= size:
            return True
        file.seek(start)
        stream = ReadDataStream(file)
        try:
            stream.read1()
            length = stream.read8()
        except (McapError, struct.error):
            return True  # the cut is inside the record's header
        return start + RECORD_HEADER + length > size

    def _summary(self, file: IO[bytes]) -> Summary | None:
        """The summary section of a finished file, None without one (or with a damaged one: the
        records themselves are read then)."""
        if not self._finished(file, _size(file)):
            return None
        self._check_summary_crc(file)
        file.seek(0)
        try:
            return make_reader(file).get_summary()
        except _READ_ERRORS:
            return None

    def _layout(self) -> _Layout:
        """Every chunk's place and first log time: from the summary, else a pass over the chunk
        records (without decompressing them) as far as the file reads."""
        with self._open() as file:
            summary = self._summary(file)
            statistics = None if summary is None else summary.statistics
            counted = None if statistics is None else statistics.message_count
            if summary is not None and summary.chunk_indexes:
                self._check_chunk_places(file, summary)
                spans = {
                    index.chunk_start_offset + index.chunk_length: (
                        index.chunk_start_offset, index.message_start_time, index.message_end_time
                    )
                    for index in summary.chunk_indexes
                }
                ends = sorted(spans)
                return _Layout(ends, [spans[end][1] for end in ends], spans, math.inf, counted)
            file.seek(0)
            spans = {}
            known_to: float = math.inf
            begin = len(MCAP_MAGIC)
            try:
                for record in StreamReader(file, emit_chunks=True).records:
                    end = file.tell()
                    if isinstance(record, Chunk):
                        spans[end] = (begin, record.message_start_time, record.message_end_time)
                    begin = end
                    if isinstance(record, (DataEnd, Footer)):
                        break
            except _READ_ERRORS:
                known_to = begin
            return _Layout(list(spans), [span[1] for span in spans.values()], spans, known_to, counted)

    def _check_summary_crc(self, file: IO[bytes]) -> None:
        """The summary section and the footer's fields before it against the footer's CRC (mcap's
        reader checks none): a summary damaged in place is an error, not an index read as true.
        For a finished file only (a cut one has no footer)."""
        size = _size(file)
        if size < len(MCAP_MAGIC) * 2 + FOOTER_LENGTH:
            raise CorruptRecording(self.path, "too short for a footer before the closing magic", offset=0)
        file.seek(size - len(MCAP_MAGIC) - FOOTER_LENGTH)
        footer = file.read(FOOTER_LENGTH)
        length = int.from_bytes(footer[1:RECORD_HEADER], "little")
        if footer[0] != FOOTER_OPCODE or length != FOOTER_LENGTH - RECORD_HEADER:
            raise CorruptRecording(self.path, "no footer record before the closing magic",
                                   offset=size - len(MCAP_MAGIC) - FOOTER_LENGTH)
        summary_start = int.from_bytes(footer[9:17], "little")
        expected = int.from_bytes(footer[25:29], "little")
        if not expected:
            return  # a writer that wrote no CRC
        if not len(MCAP_MAGIC) <= summary_start <= size - len(MCAP_MAGIC) - FOOTER_LENGTH:
            summary_start = size - len(MCAP_MAGIC) - FOOTER_LENGTH  # a start out of the file: damaged
        file.seek(summary_start)
        covered = file.read(size - len(MCAP_MAGIC) - FOOTER_LENGTH - summary_start) + footer[:25]
        if zlib.crc32(covered) != expected:
            raise CorruptRecording(self.path, "the summary section fails its CRC", offset=summary_start)

    def _check_chunk_places(self, file: IO[bytes], summary: Summary) -> None:
        """Each chunk the summary indexes is a chunk record of its length where the index says: a
        damaged opcode or length there would have a reader skip the chunk as a record it does not
        know, and its messages would be gone without a word."""
        for index in summary.chunk_indexes:
            file.seek(index.chunk_start_offset)
            head = file.read(RECORD_HEADER)
            if (len(head) == RECORD_HEADER and head[0] == CHUNK_OPCODE
                    and int.from_bytes(head[1:], "little") == index.chunk_length - RECORD_HEADER):
                continue
            span = (index.message_start_time, index.message_end_time)
            detail = f"not the chunk record of {index.chunk_length} bytes the summary's index places there"
            raise CorruptRecording(self.path, detail, offset=index.chunk_start_offset, span_ns=span)

    # -- attachments and metadata ------------------------------------------------------------

    def attachments(self) -> list[TraceAttachment]:
        return [
            TraceAttachment(item.name, item.media_type, bytes(item.data), item.log_time)
            for item in self._records_of(Attachment)
        ]

    def attachment(self, name: str) -> TraceAttachment:
        for item in self.attachments():
            if item.name == name:
                return item
        raise InputError(f"no attachment named {name!r}", self.path)

    def metadata(self) -> dict[str, dict[str, str]]:
        """Metadata records by name (a recorder's own is under "plcnet")."""
        return {item.name: dict(item.metadata) for item in self._records_of(Metadata)}

    def _records_of(self, kind: type) -> list[Any]:
        """Attachment or Metadata records: through the summary's index, else by a pass over the
        file's records (chunks not opened), as far as the file reads; damage there is an error."""
        with self._open() as file:
            summary = self._summary(file)
            if summary is not None:
                try:
                    reader = make_reader(file)
                    if kind is Attachment:
                        found = list(reader.iter_attachments())
                        self._check_attachments(file, [(ix.offset, ix.length, ix.name)
                                                       for ix in summary.attachment_indexes])
                        return found
                    return list(reader.iter_metadata())
                except _READ_ERRORS:
                    pass  # a damaged index: read the records themselves
            file.seek(0)
            found = []
            places: list[tuple[int, int, str]] = []
            begin = len(MCAP_MAGIC)
            try:
                for record in StreamReader(file, emit_chunks=True).records:
                    start, begin = begin, file.tell()
                    if isinstance(record, kind):
                        found.append(record)
                        if kind is Attachment:
                            places.append((start, begin - start, record.name))
                    if isinstance(record, (DataEnd, Footer)):
                        break
            except _READ_ERRORS as exc:
                size = _size(file)
                if not self._is_cut(file, size, begin):
                    raise CorruptRecording(self.path, _damage(exc), offset=begin) from None
                self.cut_before_end = size
            self._check_attachments(file, places)
            return found

    def _check_attachments(self, file: IO[bytes], places: list[tuple[int, int, str]]) -> None:
        """Each attachment record against its CRC (mcap's reader checks none): a cell file or DBC
        damaged in a recording is an error, not a different cell rebuilt from it."""
        for offset, length, name in places:
            file.seek(offset)
            raw = file.read(length)
            if len(raw) != length or length < 13 or raw[0] != 0x09:  # not an attachment record there
                continue
            body = raw[9:]
            expected = int.from_bytes(body[-4:], "little")
            if expected and zlib.crc32(body[:-4]) != expected:
                raise CorruptRecording(self.path, f"attachment {name!r} fails its CRC", offset=offset)
