"""How each topic of a recording is encoded: protobuf batches for the busy topics, JSON for the rest.

A recorder writes (by default) `/can/frames`, `/can/decoded`, `/net/gates` and
`/control/inputs` as protobuf batches (`plcnet.trace.codec.batches`: many records per MCAP
message, in columns; schema encoding "protobuf", a `FileDescriptorSet` Foxglove reads) and every
other topic as one JSON message per record, as recordings always were. `Recorder(...,
encoding="json")` writes every topic in JSON, the format of older recordings, which the reader
reads as before.

No code outside `plcnet.trace` sees this: the reader hands out the same records (and the same JSON
from `messages()`) whichever encoding a channel has.
"""

from __future__ import annotations

from plcnet.trace.codec.batches import CODECS, Batch, BatchCodec, Entry, FrameBatch
from plcnet.trace.codec.proto import SCHEMA_DATA
from plcnet.trace.records import TraceRecord

PROTOBUF, JSON = "protobuf", "json"
ENCODINGS = (PROTOBUF, JSON)
TRACE_FORMAT = "plcnet-trace/2"  # records carry their place in the write order (see the reader)
SEQ_MASK = 0xFFFF_FFFF  # an MCAP message's sequence is 32 bits

BINARY: dict[type[TraceRecord], BatchCodec] = {codec.kind: codec for codec in CODECS}
_BY_SCHEMA: dict[str, BatchCodec] = {codec.schema_name: codec for codec in CODECS}


def channel_codec(message_encoding: str, schema_name: str | None) -> BatchCodec | None:
    """The batch codec of a channel, None for one that is not a plcnet batch (JSON, or anything
    else)."""
    if message_encoding != PROTOBUF or schema_name is None:
        return None
    return _BY_SCHEMA.get(schema_name)


def unwrap(sequence: int, near: int) -> int:
    """A 32-bit MCAP sequence number as the full place in the write order closest to `near`."""
    return near + ((sequence - near + (1 << 31)) & SEQ_MASK) - (1 << 31)


__all__ = [
    "BINARY",
    "ENCODINGS",
    "JSON",
    "PROTOBUF",
    "SCHEMA_DATA",
    "SEQ_MASK",
    "TRACE_FORMAT",
    "Batch",
    "BatchCodec",
    "Entry",
    "FrameBatch",
    "channel_codec",
    "unwrap",
]
