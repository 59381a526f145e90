"""Reading a recording back: messages by topic with their JSON decoded, in log-time order.

The reader streams the file from the start with mcap's `StreamReader`, one chunk at a time, so it
needs no summary section and reads a recording whose writer was killed: every complete chunk is
kept, and the partial end is reported as a `Truncation` ("FILE: truncated after N messages (last
complete chunk at T s)", T counted from the first message) instead of an exception. A file that is
not MCAP at all is an `InputError`.

Log-time order without loading the whole file, like mcap's own indexed reader but streaming: the
start times of all chunks are known in advance (from the summary's chunk index, or from a quick
pass over the chunk headers when the file has no summary), so after reading chunk k every message
earlier than the earliest start of the chunks still to come can go. A recorder's chunks rarely
overlap, so about one chunk is held in memory. Equal times keep file order.
"""

from __future__ import annotations

import json
import math
import os
import struct
from bisect import bisect_left
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from operator import itemgetter
from typing import IO, Any, NamedTuple

import can
import zstandard
from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Attachment, Channel, Chunk, Footer, Message, Metadata
from mcap.stream_reader import MAGIC_SIZE, StreamReader, breakup_chunk

from plcnet.errors import InputError
from plcnet.trace.frames import NS_PER_S, message_from_json
from plcnet.trace.schemas import CAN_FRAMES

MCAP_MAGIC = b"\x89MCAP0\r\n"

# What mcap and its decompressors raise on a file that ends early or is damaged.
_READ_ERRORS = (
    McapError,
    ValueError,
    KeyError,
    struct.error,
    zstandard.ZstdError,
    RuntimeError,
    EOFError,
    OSError,
)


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
    """Where a recording stops being readable, and how much came before."""

    path: str
    messages: int
    last_chunk_s: float | None
    damaged_at: int | None = None
    detail: str = ""

    def line(self) -> str:
        where = (
            "no complete chunk"
            if self.last_chunk_s is None
            else f"last complete chunk at {self.last_chunk_s:.6f} s"
        )
        if self.damaged_at is None:
            return f"{self.path}: truncated after {self.messages} messages ({where})"
        return (
            f"{self.path}: damaged at byte {self.damaged_at} after {self.messages} messages "
            f"({where}): {self.detail}"
        )


@dataclass(frozen=True)
class _ChannelInfo:
    topic: str
    is_json: bool


class _Batch(list[TraceMessage]):
    """The wanted messages of one chunk (or of one message outside chunks)."""

    def __init__(self, messages: list[TraceMessage], chunked: bool, ordered: bool) -> None:
        super().__init__(messages)
        self.chunked = chunked
        self.ordered = ordered  # log times never decrease within the batch


class TraceReader:
    """A recording on disk. Each `messages()` call reads the file again from its start."""

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = os.fspath(path)
        self.truncation: Truncation | None = None
        self.message_count: int | None = None
        try:
            with open(self.path, "rb") as file:
                head = file.read(MAGIC_SIZE)
        except OSError as exc:
            raise InputError(f"cannot read the recording: {exc.strerror}", self.path) from None
        if not head:
            raise InputError("empty file, not an MCAP recording", self.path)
        if head != MCAP_MAGIC[: len(head)]:
            raise InputError("not an MCAP recording (bad magic bytes)", self.path)

    # -- messages ----------------------------------------------------------------------------

    def messages(self, topics: Iterable[str] | None = None) -> Iterator[TraceMessage]:
        """Every message (of `topics`, if given) in log-time order, JSON decoded.

        After the iteration ends, `truncation` tells whether the file ended early and
        `message_count` how many messages (of all topics) it held.
        """
        wanted = None if topics is None else frozenset(topics)
        later = self._later_chunk_starts()
        held: list[TraceMessage] = []
        by_time = itemgetter(1)
        chunks_read = 0
        for batch in self._batches(wanted):
            chunks_read += batch.chunked
            if batch:
                overlaps = bool(held) and batch[0][1] < held[-1][1]
                held.extend(batch)
                if overlaps or not batch.ordered:
                    held.sort(key=by_time)
            if not held:
                continue
            # Unknown chunks (more than the index listed, or unchunked messages) hold everything.
            watermark = later[chunks_read] if batch.chunked and chunks_read < len(later) else -1
            if watermark > held[-1][1]:
                yield from held
                held = []
                continue
            cut = bisect_left(held, watermark, key=by_time)
            if cut:
                yield from held[:cut]
                del held[:cut]
        yield from held

    def first_log_time_ns(self) -> int | None:
        """The earliest log time of any chunk, None for a recording without a complete chunk."""
        return min(self._chunk_starts(), default=None)

    def _later_chunk_starts(self) -> list[float]:
        """later[k]: the earliest message start time of chunks k, k+1, ... (inf past the last)."""
        starts = self._chunk_starts()
        later: list[float] = [math.inf] * (len(starts) + 1)
        for index in range(len(starts) - 1, -1, -1):
            later[index] = min(starts[index], later[index + 1])
        return later

    def _chunk_starts(self) -> list[int]:
        """Every chunk's first log time in file order: from the summary, else a header scan."""
        with open(self.path, "rb") as file:
            try:
                summary = make_reader(file).get_summary()
                if summary is not None and summary.chunk_indexes:
                    return [index.message_start_time for index in summary.chunk_indexes]
            except _READ_ERRORS:
                pass
            file.seek(0)
            starts: list[int] = []
            try:
                for record in StreamReader(file, emit_chunks=True).records:
                    if isinstance(record, Chunk):
                        starts.append(record.message_start_time)
            except _READ_ERRORS:
                pass
            return starts

    def frames(self) -> Iterator[can.Message]:
        """The recorded CAN frames as python-can messages, in time order."""
        for message in self.messages([CAN_FRAMES.topic]):
            yield message_from_json(message.data)

    def _batches(self, wanted: frozenset[str] | None) -> Iterator[_Batch]:
        """The messages chunk by chunk in file order; sets `truncation` where reading stops."""
        channels: dict[int, _ChannelInfo | None] = {}
        count = 0
        first_ns: int | None = None
        last_chunk_ns: int | None = None
        self.truncation = None
        self.message_count = None
        with open(self.path, "rb") as file:
            size = os.fstat(file.fileno()).st_size
            records = StreamReader(file, emit_chunks=True).records
            try:
                for record in records:
                    if isinstance(record, Chunk):
                        batch, read, ordered = self._decode(
                            breakup_chunk(record, validate_crc=True), channels, wanted
                        )
                        count += read
                        if first_ns is None or record.message_start_time < first_ns:
                            first_ns = record.message_start_time
                        last_chunk_ns = record.message_end_time
                        yield _Batch(batch, chunked=True, ordered=ordered)
                    elif isinstance(record, Message):
                        batch, _, _ = self._decode([record], channels, wanted)
                        count += 1
                        if first_ns is None or record.log_time < first_ns:
                            first_ns = record.log_time
                        last_chunk_ns = record.log_time
                        yield _Batch(batch, chunked=False, ordered=True)
                    elif isinstance(record, Channel):
                        channels[record.id] = self._channel(record, wanted)
                    elif isinstance(record, Footer):
                        break
            except _READ_ERRORS as exc:
                self.truncation = self._truncation(file, size, count, first_ns, last_chunk_ns, exc)
        self.message_count = count

    def _truncation(
        self,
        file: IO[bytes],
        size: int,
        count: int,
        first_ns: int | None,
        last_ns: int | None,
        exc: BaseException,
    ) -> Truncation:
        last_s = None if last_ns is None or first_ns is None else (last_ns - first_ns) / NS_PER_S
        position = file.tell()
        if position >= size:
            return Truncation(self.path, count, last_s)
        detail = str(exc) or type(exc).__name__
        return Truncation(self.path, count, last_s, damaged_at=position, detail=detail)

    @staticmethod
    def _channel(channel: Channel, wanted: frozenset[str] | None) -> _ChannelInfo | None:
        if wanted is not None and channel.topic not in wanted:
            return None
        return _ChannelInfo(channel.topic, channel.message_encoding == "json")

    @staticmethod
    def _decode(
        records: list[Any], channels: dict[int, _ChannelInfo | None], wanted: frozenset[str] | None
    ) -> tuple[list[TraceMessage], int, bool]:
        """The wanted messages among a chunk's records, how many messages it held, and whether
        the wanted ones are in log-time order already."""
        out: list[TraceMessage] = []
        append = out.append
        decode = _JSON.decode
        make = tuple.__new__  # TraceMessage(...) without NamedTuple's Python-level __new__
        count = 0
        latest = -1
        ordered = True
        for record in records:
            kind = type(record)
            if kind is Message:
                count += 1
                info = channels[record.channel_id]
                if info is not None:
                    stamp = record.log_time
                    if stamp < latest:
                        ordered = False
                    latest = stamp
                    data = decode(record.data.decode()) if info.is_json else record.data
                    append(make(TraceMessage, (info.topic, stamp, data)))
            elif kind is Channel:
                channels[record.id] = TraceReader._channel(record, wanted)
        return out, count, ordered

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
        """Attachment or Metadata records: through the summary's index, else by a scan."""
        with open(self.path, "rb") as file:
            try:
                reader = make_reader(file)
                if reader.get_summary() is not None:
                    if kind is Attachment:
                        return list(reader.iter_attachments())
                    return list(reader.iter_metadata())
            except _READ_ERRORS:
                pass
            file.seek(0)
            found: list[Any] = []
            try:
                for record in StreamReader(file, emit_chunks=True).records:
                    if isinstance(record, kind):
                        found.append(record)
            except _READ_ERRORS:
                pass
            return found
