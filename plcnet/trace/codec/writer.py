"""Writing records to MCAP in their channel's encoding: batches for the binary topics, a JSON
message per record for the rest, every record numbered in the order it was written.

The number (`seq`) is what keeps equal-time order across topics once records wait in batches: a
frame batch is written after the JSON messages that came in while it filled, so the file order
no longer says which came first. Each batch holds its records' numbers; a JSON message carries
its number as the MCAP message's `sequence` (32 bits, unwrapped by the reader against the numbers
around it).

Chunks are closed here, never by the mcap writer on its own: a chunk is closed only after every
batch in progress has been written into it, so the complete chunks of a cut file hold exactly the
records written before some moment, every topic alike (what a killed run leaves must verify as a
run that stopped there). The mcap `Writer` is made with `UNCHUNKED_BY_SIZE` as its chunk size.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence

import can
from mcap.writer import Writer

from plcnet.trace.codec import BINARY, JSON, PROTOBUF, SCHEMA_DATA, SEQ_MASK, Batch
from plcnet.trace.records import CanFrame, ControlInputs, RawFrame, TraceRecord

BATCH_RECORDS = 512  # records per batch: per 100k frames about 200 messages, and 200 index entries
RECORD_BYTES = 16  # about what a frame takes in a batch before compression (a decoded record more)
MESSAGE_BYTES = 31  # an MCAP message record's header and fields around its data
UNCHUNKED_BY_SIZE = 1 << 62  # the mcap writer's chunk size: it never closes a chunk by itself


def batch_limit(batch_records: int, chunk_size: int) -> int:
    """Records per batch: `batch_records`, fewer where a batch would outgrow a chunk, so a small
    chunk size still means what it says (a cut file loses at most about one chunk of records)."""
    return max(1, min(batch_records, chunk_size // RECORD_BYTES))


class ChannelWriter:
    """The channels of one recording on an mcap `Writer`, and its chunks of about `chunk_size`
    bytes (uncompressed); not thread-safe (the recorder locks)."""

    def __init__(
        self, writer: Writer, kinds: Iterable[type[TraceRecord]], encoding: str = PROTOBUF,
        batch_records: int = BATCH_RECORDS, chunk_size: int = 512 * 1024,
    ) -> None:
        if encoding not in (PROTOBUF, JSON):
            raise ValueError(f"a recording's encoding is {PROTOBUF!r} or {JSON!r}, not {encoding!r}")
        self._writer = writer
        self._batch_records = batch_limit(batch_records, chunk_size)
        self._chunk_size = chunk_size
        self._chunk_bytes = 0  # written into the chunk in progress
        self._channels: dict[type[TraceRecord], int] = {}
        self._batches: dict[type[TraceRecord], Batch] = {}
        self._numbered = encoding == PROTOBUF
        self._seq = 0
        for kind in kinds:
            topic = kind.TOPIC
            codec = BINARY.get(kind) if self._numbered else None
            if codec is None:
                schema = writer.register_schema(topic.schema_name, "jsonschema", topic.schema_bytes())
                self._channels[kind] = writer.register_channel(topic.topic, "json", schema)
            else:
                schema = writer.register_schema(codec.schema_name, "protobuf", SCHEMA_DATA)
                self._channels[kind] = writer.register_channel(topic.topic, "protobuf", schema)
                self._batches[kind] = codec.batch()
        self._frames_channel = self._channels.get(CanFrame)

    def write(self, record: TraceRecord) -> None:
        kind = type(record)
        seq = self._seq
        self._seq += 1
        batch = self._batches.get(kind)
        if batch is None:
            stamp = record.time_ns
            sequence = seq & SEQ_MASK if self._numbered else 0
            data = record.json_bytes()
            self._writer.add_message(self._channels[kind], stamp, data, stamp, sequence)
            self._chunk_bytes += len(data) + MESSAGE_BYTES
        else:
            batch.add(record, seq)
            if len(batch) >= self._batch_records:
                self._write_batch(kind, batch)
        if self._chunk_bytes >= self._chunk_size:
            self.close_chunk()

    def write_frame(self, msg: can.Message, time_ns: int, node: str | None, direction: str) -> None:
        """A frame on `/can/frames` straight from a python-can message (the recorder's hot path)."""
        seq = self._seq
        self._seq += 1
        batch = self._batches.get(CanFrame)  # (a written batch is replaced: never kept aside)
        if batch is None:
            data = CanFrame.encode(msg, time_ns, node, direction)
            self._writer.add_message(self._frames_channel, time_ns, data, time_ns, 0)  # type: ignore[arg-type]
            self._chunk_bytes += len(data) + MESSAGE_BYTES
        else:
            batch.add_message(msg, time_ns, node, direction, seq)
            if len(batch) < self._batch_records:
                return
            self._write_batch(CanFrame, batch)
        if self._chunk_bytes >= self._chunk_size:
            self.close_chunk()

    def write_inputs(
        self, node: str, messages: Sequence[can.Message], time_ns: int, lateness: float, skipped: int,
        overrun: bool, stale: bool,
    ) -> None:
        """A scan's input image on `/control/inputs` straight from python-can messages (a hot path:
        a controller's every scan that read something)."""
        batch = self._batches.get(ControlInputs)
        if batch is None:
            frames = tuple(RawFrame.from_message(msg, time_ns) for msg in messages)
            self.write(ControlInputs(time_ns, node, frames, lateness, skipped, overrun, stale))
            return
        seq = self._seq
        self._seq += 1
        batch.add_messages(node, messages, time_ns, lateness, skipped, overrun, stale, seq)
        if len(batch) < self._batch_records:
            return
        self._write_batch(ControlInputs, batch)
        if self._chunk_bytes >= self._chunk_size:
            self.close_chunk()

    def flush(self) -> None:
        """Write every batch in progress (before a chunk is closed, or the file finished)."""
        for kind, batch in self._batches.items():
            if len(batch):
                self._write_batch(kind, batch)

    def close_chunk(self) -> None:
        """Write every batch in progress, close the chunk and hand the file what is buffered (the
        mcap writer's `flush()`): everything written so far is in complete chunks."""
        self.flush()
        self._writer.flush()
        self._chunk_bytes = 0

    def _write_batch(self, kind: type[TraceRecord], batch: Batch) -> None:
        stamp = batch.log_time()
        data = batch.encode()
        self._writer.add_message(self._channels[kind], stamp, data, stamp, batch.seqs[0] & SEQ_MASK)
        self._chunk_bytes += len(data) + MESSAGE_BYTES
        fresh = BINARY[kind].batch()
        self._batches[kind] = fresh
