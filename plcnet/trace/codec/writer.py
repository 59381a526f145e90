"""Writing records to MCAP in their channel's encoding: batches for the binary topics, a JSON
message per record for the rest, every record numbered in the order it was written.

The number (`seq`) is what keeps equal-time order across topics once records wait in batches: a
frame batch is written after the JSON messages that came in while it filled, so the file order
no longer says which came first. Each batch holds its records' numbers; a JSON message carries
its number as the MCAP message's `sequence` (32 bits, unwrapped by the reader against the numbers
around it).
"""

from __future__ import annotations

from collections.abc import Iterable

import can
from mcap.writer import Writer

from plcnet.trace.codec import BINARY, JSON, PROTOBUF, SCHEMA_DATA, SEQ_MASK, Batch
from plcnet.trace.records import CanFrame, TraceRecord

BATCH_RECORDS = 512  # records per batch: per 100k frames about 200 messages, and 200 index entries


class ChannelWriter:
    """The channels of one recording on an mcap `Writer`; not thread-safe (the recorder locks)."""

    def __init__(
        self, writer: Writer, kinds: Iterable[type[TraceRecord]], encoding: str = PROTOBUF,
        batch_records: int = BATCH_RECORDS,
    ) -> None:
        if encoding not in (PROTOBUF, JSON):
            raise ValueError(f"a recording's encoding is {PROTOBUF!r} or {JSON!r}, not {encoding!r}")
        self._writer = writer
        self._batch_records = batch_records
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
        self._frames = self._batches.get(CanFrame)
        self._frames_channel = self._channels.get(CanFrame)

    def write(self, record: TraceRecord) -> None:
        kind = type(record)
        seq = self._seq
        self._seq += 1
        batch = self._batches.get(kind)
        if batch is None:
            stamp = record.time_ns
            sequence = seq & SEQ_MASK if self._numbered else 0
            self._writer.add_message(self._channels[kind], stamp, record.json_bytes(), stamp, sequence)
            return
        batch.add(record, seq)
        if len(batch) >= self._batch_records:
            self._write_batch(kind, batch)

    def write_frame(self, msg: can.Message, time_ns: int, node: str | None, direction: str) -> None:
        """A frame on `/can/frames` straight from a python-can message (the recorder's hot path)."""
        seq = self._seq
        self._seq += 1
        batch = self._frames
        if batch is None:
            data = CanFrame.encode(msg, time_ns, node, direction)
            self._writer.add_message(self._frames_channel, time_ns, data, time_ns, 0)  # type: ignore[arg-type]
            return
        batch.add_message(msg, time_ns, node, direction, seq)
        if len(batch) >= self._batch_records:
            self._write_batch(CanFrame, batch)

    def flush(self) -> None:
        """Write every batch in progress (before a chunk is closed, or the file finished)."""
        for kind, batch in self._batches.items():
            if len(batch):
                self._write_batch(kind, batch)

    def _write_batch(self, kind: type[TraceRecord], batch: Batch) -> None:
        stamp = batch.log_time()
        self._writer.add_message(
            self._channels[kind], stamp, batch.encode(), stamp, batch.seqs[0] & SEQ_MASK
        )
        fresh = BINARY[kind].batch()
        self._batches[kind] = fresh
        if kind is CanFrame:
            self._frames = fresh  # type: ignore[assignment]
