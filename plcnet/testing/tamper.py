"""Altering a recording on purpose: one message, attachment or metadata record changed; everything else kept.

A verification is only as good as what it catches. `tamper` rewrites an MCAP recording with the
nth message of one topic (that `where` selects) replaced by what `change` makes of its decoded
JSON, and copies every other record as it was: the header, schemas, channels, messages (bytes,
log and publish times, sequence numbers, in file order), attachments and metadata. Chunking is the
writer's own, which changes no message. A test then runs `plcnet replay --verify` on the copy and
expects the change found at `Tampered.time_ns`.

A binary channel (plcnet's protobuf batches, many records per message) is tampered with record by
record, as if each were its own JSON message: `where` and `change` see a record's JSON
(`to_json()`), `nth` counts records, and the changed record goes back into its batch, which is
encoded again (the others, and every record's place in the write order, as they were).

The source may be cut (its writer killed): the copy holds what the stream reader read before the
cut, and is finished.
"""

from __future__ import annotations

import base64
import json
import os
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from mcap.records import Attachment, Channel, Header, Message, Metadata, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer

from plcnet.trace.codec import BatchCodec, channel_codec
from plcnet.trace.records import RecordError

JsonChange = Callable[[Any], Any]
NewMessage = tuple[bytes, int] | None  # a message's new data and log time, None: as it was


@dataclass(frozen=True)
class Tampered:
    """The message that was changed: its topic, place among that topic's messages, log time, and
    its JSON before and after."""

    topic: str
    index: int
    time_ns: int
    before: Any
    after: Any


class NothingToTamper(LookupError):
    """No message (or attachment) matched: a test asked for something the recording lacks."""


def flip_base64_bit(text: str, bit: int = 0) -> str:
    """Base64 bytes (a frame's "data") with one bit flipped: bit 0 is the lowest of byte 0."""
    data = bytearray(base64.b64decode(text))
    if not data:
        raise NothingToTamper("no bytes to flip a bit of")
    data[bit // 8] ^= 1 << (bit % 8)
    return base64.b64encode(bytes(data)).decode()


def _copy(
    source: str | os.PathLike[str],
    target: str | os.PathLike[str],
    on_message: Callable[[Channel, Message, BatchCodec | None], NewMessage],
    on_attachment: Callable[[Attachment], bytes | None],
    on_metadata: Callable[[Metadata], dict[str, str] | None] = lambda _metadata: None,
) -> None:
    """Copy every record of `source` to `target`; the callbacks may return new bytes (or, for a
    metadata record, new values) for one."""
    with open(source, "rb") as src, open(target, "wb") as dst:
        writer = Writer(dst, compression=CompressionType.ZSTD)
        schemas: dict[int, int] = {}
        channels: dict[int, int] = {}
        by_id: dict[int, Channel] = {}
        codecs: dict[int, BatchCodec | None] = {}
        schema_names: dict[int, str] = {}
        started = False
        try:
            for record in StreamReader(src, skip_magic=False).records:
                if isinstance(record, Header):
                    writer.start(profile=record.profile, library=record.library)
                    started = True
                elif isinstance(record, Schema):
                    if record.id not in schemas:
                        schemas[record.id] = writer.register_schema(record.name, record.encoding, record.data)
                        schema_names[record.id] = record.name
                elif isinstance(record, Channel):
                    if record.id not in channels:
                        channels[record.id] = writer.register_channel(
                            record.topic, record.message_encoding, schemas.get(record.schema_id, 0),
                            dict(record.metadata),
                        )
                        by_id[record.id] = record
                        codecs[record.id] = channel_codec(
                            record.message_encoding, schema_names.get(record.schema_id)
                        )
                elif isinstance(record, Message):
                    new = on_message(by_id[record.channel_id], record, codecs[record.channel_id])
                    data, log_time = (record.data, record.log_time) if new is None else new
                    publish_time = record.publish_time if log_time == record.log_time else log_time
                    writer.add_message(
                        channels[record.channel_id], log_time, data, publish_time, record.sequence
                    )
                elif isinstance(record, Attachment):
                    data = on_attachment(record)
                    writer.add_attachment(
                        record.log_time, record.create_time, record.name, record.media_type,
                        record.data if data is None else data,
                    )
                elif isinstance(record, Metadata):
                    values = on_metadata(record)
                    writer.add_metadata(record.name, dict(record.metadata) if values is None else values)
        except Exception:  # a cut source: keep what was read before the cut
            if not started:
                raise
        writer.finish()


def tamper(
    source: str | os.PathLike[str],
    target: str | os.PathLike[str],
    topic: str,
    change: JsonChange,
    *,
    where: Callable[[Any], bool] | None = None,
    nth: int = 0,
) -> Tampered:
    """Write `target`: `source` with the `nth` message of `topic` that `where` selects (file order)
    replaced by `change(its JSON)`, re-encoded as compact JSON (in a binary channel: the `nth`
    record, re-encoded in its batch). `NothingToTamper` if none is."""
    seen = 0
    done: list[Tampered] = []

    def in_batch(message: Message, codec: BatchCodec) -> NewMessage:
        nonlocal seen
        entries = codec.records(message.data)
        for index, (time_ns, _seq, record) in enumerate(entries):
            value = record.to_json()
            if where is not None and not where(value):
                continue
            seen += 1
            if seen <= nth:
                continue
            before = record.to_json()
            after = change(value)
            try:
                changed = codec.kind.from_json(after)
            except (RecordError, ValueError, TypeError) as exc:
                detail = f"{topic} is binary, it holds records only: the change is not one ({exc})"
                raise ValueError(detail) from None
            done.append(Tampered(topic, seen - 1, time_ns, before, after))
            records = [entry[2] for entry in entries]
            records[index] = changed
            log_time, data = codec.encode(records, [entry[1] for entry in entries])
            return data, log_time
        return None

    def on_message(channel: Channel, message: Message, codec: BatchCodec | None) -> NewMessage:
        nonlocal seen
        if done or channel.topic != topic:
            return None
        if codec is not None:
            return in_batch(message, codec)
        value = json.loads(message.data)
        if where is not None and not where(value):
            return None
        seen += 1
        if seen <= nth:
            return None
        before = json.loads(message.data)
        after = change(value)
        done.append(Tampered(topic, seen - 1, message.log_time, before, after))
        return json.dumps(after, separators=(",", ":")).encode(), message.log_time

    _copy(source, target, on_message, lambda _attachment: None)
    if not done:
        raise NothingToTamper(f"{os.fspath(source)}: {seen} message(s) of {topic} match, not {nth + 1}")
    if done[0].before == done[0].after:
        raise NothingToTamper(f"{os.fspath(source)}: the change left message {nth} of {topic} as it was")
    return done[0]


def tamper_attachment(
    source: str | os.PathLike[str],
    target: str | os.PathLike[str],
    name: str,
    change: Callable[[bytes], bytes],
) -> None:
    """Write `target`: `source` with attachment `name` replaced by `change(its bytes)`."""
    found: list[str] = []

    def on_attachment(attachment: Attachment) -> bytes | None:
        if attachment.name != name or found:
            return None
        found.append(name)
        return change(attachment.data)

    _copy(source, target, lambda _channel, _message, _codec: None, on_attachment)
    if not found:
        raise NothingToTamper(f"{os.fspath(source)}: no attachment {name!r}")


def tamper_metadata(
    source: str | os.PathLike[str],
    target: str | os.PathLike[str],
    name: str,
    change: Callable[[dict[str, str]], dict[str, str]],
) -> None:
    """Write `target`: `source` with the values of metadata record `name` replaced by `change(them)`."""
    found: list[str] = []

    def on_metadata(metadata: Metadata) -> dict[str, str] | None:
        if metadata.name != name or found:
            return None
        found.append(name)
        return change(dict(metadata.metadata))

    _copy(source, target, lambda _channel, _message, _codec: None, lambda _attachment: None, on_metadata)
    if not found:
        raise NothingToTamper(f"{os.fspath(source)}: no metadata {name!r}")
