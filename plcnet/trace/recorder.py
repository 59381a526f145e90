"""Recording a run to one MCAP file: every frame, decoded signal, firing, scan statistic and event.

A recording is self-contained: run metadata (an MCAP Metadata record named "plcnet") and
attachments (the cell file, the DBC files) are written first, then the messages, in zstd-compressed
chunks. Every message is a record of `plcnet.trace.records` (one frozen dataclass per topic, its
JSON schema beside it); `write(record)` writes any of them, and the `record_*` methods build one
from what the runtime has at hand (a python-can message, a firing's commands, ...). Each message
carries its log time as `timestamp`. Every `record_*` method takes `log_time` in float seconds;
without it a frame uses its own timestamp and everything else the recorder's clock.

The busy topics (frames, decoded signals, gate changes, input images) go in protobuf batches,
many records per MCAP message (`plcnet.trace.codec`; metadata `trace_format` "plcnet-trace/2"),
the rest in JSON; `encoding="json"` writes every topic in JSON, as older recordings are. A batch
holds at most what fits a chunk (`chunk_size`), so a small chunk size keeps its meaning, and a
chunk is closed only once every batch in progress is in it: the complete chunks of a cut file hold
everything recorded before some moment, every topic alike.

A killed run (SIGKILL, power cut) loses at most what arrived since the last flush: a flush writes
the batches in progress, then the mcap Writer's public `flush()` closes the chunk in progress and
flushes the file, and a background thread flushes every `flush_interval_s` (and then fsyncs,
unless `fsync=False`), so an idle bus keeps neither a batch nor a chunk open. The recorder is safe
to call from several threads (one lock).
"""

from __future__ import annotations

import contextlib
import io
import os
import threading
import time
from collections.abc import Callable, Iterable, Mapping
from types import TracebackType
from typing import BinaryIO, Self

import can
from mcap.writer import CompressionType, Writer

from plcnet import __version__
from plcnet.errors import InputError
from plcnet.trace.codec import PROTOBUF
from plcnet.trace.codec import TRACE_FORMAT as BATCHED_FORMAT
from plcnet.trace.codec.writer import BATCH_RECORDS, UNCHUNKED_BY_SIZE, ChannelWriter
from plcnet.trace.records import (
    NS_PER_S,
    RECORD_TYPES,
    CanDecoded,
    CanRejected,
    CellEvent,
    Command,
    DeviceState,
    NetFiring,
    NetGate,
    RawFrame,
    ScanStats,
    TraceRecord,
    Workpiece,
    WorkpieceStep,
    event_kind,
    time_ns_of,
)
from plcnet.trace.streams import stream_name

METADATA_NAME = "plcnet"
TRACE_FORMAT = "plcnet-trace/1"  # every topic in JSON (encoding="json"); batched: BATCHED_FORMAT
DEFAULT_CHUNK_SIZE = 512 * 1024

Attachment = tuple[str, str, bytes]


def _output(target: str | os.PathLike[str] | BinaryIO) -> tuple[str, BinaryIO, io.RawIOBase | None]:
    """The name, the buffered file to write and the unbuffered file under it (if one was handed
    in) for a path (opened here) or a binary file object."""
    if isinstance(target, (str, os.PathLike)):
        path = os.fspath(target)
        try:
            return path, open(path, "wb"), None  # closed in Recorder.close()
        except OSError as exc:
            raise InputError(f"cannot write the recording: {exc.strerror}", path) from None
    name = stream_name(target)
    if isinstance(target, io.TextIOBase):
        raise TypeError(f"a recording is binary: {name} is a text file")
    if not target.seekable():  # MCAP's indexes hold each chunk's position in the file
        raise TypeError(f"a recording needs a file that knows its positions: {name} is not seekable")
    if target.tell() != 0:
        raise ValueError(f"{name} is at byte {target.tell()}: a recording starts at the file's first byte")
    if isinstance(target, io.RawIOBase):
        return name, io.BufferedWriter(target), target  # type: ignore[return-value]
    return name, target, None


class Recorder:
    """Writes one MCAP recording; use as a context manager, or call `close()`.

    `path` is a file name, or a binary file object at its start (MCAP's indexes count from the
    file's first byte); such a file stays its owner's, left open by `close()`."""

    def __init__(
        self,
        path: str | os.PathLike[str] | BinaryIO,
        *,
        metadata: Mapping[str, str] | None = None,
        attachments: Iterable[Attachment] = (),
        flush_interval_s: float = 0.5,
        chunk_size: int = DEFAULT_CHUNK_SIZE,
        fsync: bool = True,
        clock: Callable[[], float] = time.time,
        compression: CompressionType = CompressionType.ZSTD,
        encoding: str = PROTOBUF,
        batch_records: int = BATCH_RECORDS,
    ) -> None:
        self._clock = clock
        self._fsync = fsync
        self._lock = threading.Lock()
        self._owns_file = isinstance(path, (str, os.PathLike))
        # _raw: an unbuffered file handed in, written through a buffer of our own
        self.path, self._file, self._raw = _output(path)
        # the chunks are closed by the channels, after the batches in progress (see codec.writer);
        # the data section's CRC covers what no chunk CRC does (message indexes, attachments'
        # framing), so a flipped byte anywhere in a finished file is found (`TraceReader`)
        self._writer = Writer(self._file, chunk_size=UNCHUNKED_BY_SIZE, compression=compression,
                              enable_data_crcs=True)
        self._pending = 0
        self._closed = False
        self.messages_written = 0
        try:  # a file that takes no bytes (a full disk, /dev/full) is refused before the run starts
            self._writer.start(profile="", library=f"plcnet/{__version__}")
            now_ns = int(clock() * NS_PER_S)
            trace_format = BATCHED_FORMAT if encoding == PROTOBUF else TRACE_FORMAT
            info = {"trace_format": trace_format, "plcnet_version": __version__}
            info.update({str(key): str(value) for key, value in (metadata or {}).items()})
            self._writer.add_metadata(METADATA_NAME, info)
            for name, media_type, data in attachments:
                self._writer.add_attachment(now_ns, now_ns, name, media_type, data)
            # the busy topics in protobuf batches, the rest in JSON (encoding="json": all, as of old)
            self._channels = ChannelWriter(self._writer, RECORD_TYPES, encoding, batch_records, chunk_size)
            self._file.flush()  # a run killed before its first chunk still leaves a recognisable MCAP file
        except OSError as exc:
            if self._owns_file:
                with contextlib.suppress(OSError):
                    self._file.close()
            raise InputError(f"cannot write the recording: {exc.strerror or exc}", self.path) from None
        self._stop = threading.Event()
        self._flusher = threading.Thread(
            target=self._flush_periodically, args=(flush_interval_s,), name="plcnet-recorder", daemon=True
        )
        self._flusher.start()

    @property
    def file(self) -> BinaryIO:
        """The binary file being written (the one handed in, or the one opened for `path`)."""
        return self._raw if self._raw is not None else self._file  # type: ignore[return-value]

    @property
    def flushing(self) -> bool:
        """Whether the thread that flushes the file every `flush_interval_s` still runs."""
        return self._flusher.is_alive()

    def write(self, record: TraceRecord) -> None:
        """One record, on its topic, at its own time."""
        with self._lock:
            if self._closed:
                raise ValueError("the recorder is closed")
            self._channels.write(record)
            self._pending += 1
            self.messages_written += 1

    def _time_ns(self, log_time: float | None) -> int:
        return time_ns_of(self._clock() if log_time is None else log_time)

    # -- the hot path ------------------------------------------------------------------------

    def record_frame(
        self,
        msg: can.Message,
        node: str | None = None,
        direction: str | None = None,
        log_time: float | None = None,
    ) -> None:
        """One frame on the bus; `direction` defaults to the message's own (`is_rx`)."""
        if direction is None:
            direction = "rx" if msg.is_rx else "tx"
        elif direction != "rx" and direction != "tx":
            raise ValueError(f"direction must be 'rx' or 'tx', not {direction!r}")
        stamp = time_ns_of(msg.timestamp if log_time is None else log_time)
        with self._lock:
            if self._closed:
                raise ValueError("the recorder is closed")
            self._channels.write_frame(msg, stamp, node, direction)
            self._pending += 1
            self.messages_written += 1

    # -- everything else, from what the runtime has at hand -----------------------------------

    def record_decoded(
        self,
        name: str,
        signals: Mapping[str, object],
        *,
        frame_id: int,
        node: str | None = None,
        log_time: float | None = None,
    ) -> None:
        """The signals of a frame decoded with DBC message `name`."""
        self.write(CanDecoded(self._time_ns(log_time), frame_id, name, node, dict(signals)))  # type: ignore[arg-type]

    def record_rejected(
        self,
        msg: can.Message,
        *,
        node: str,
        reason: str,
        detail: str = "",
        sender: str | None = None,
        log_time: float | None = None,
    ) -> None:
        """A frame that receiving `node` counted and ignored, and why (at the frame's own time by
        default)."""
        frame = RawFrame.from_message(msg, time_ns_of(msg.timestamp if log_time is None else log_time))
        self.write(CanRejected(frame, node, sender, reason, detail))

    def record_firing(
        self,
        controller: str,
        transition: str,
        marking: Iterable[str],
        *,
        global_id: str | None = None,
        commands: Iterable[object] = (),
        scan: int | None = None,
        log_time: float | None = None,
    ) -> None:
        """A firing and the marking after it (places in the order the controller lists them);
        commands as mappings `{machine, code, params}` or objects with those attributes."""
        self.write(NetFiring(
            self._time_ns(log_time), controller, transition, global_id, scan, tuple(marking),
            tuple(Command.of(command) for command in commands),
        ))

    def record_gate(
        self, controller: str, signal: str, value: object, *, log_time: float | None = None
    ) -> None:
        self.write(NetGate(self._time_ns(log_time), controller, signal, value))  # type: ignore[arg-type]

    def record_scan_stats(
        self,
        node: str,
        *,
        cycle_s: float,
        scans: int,
        lateness_p50_s: float,
        lateness_p99_s: float,
        lateness_max_s: float,
        overruns: int,
        skipped: int = 0,
        log_time: float | None = None,
    ) -> None:
        """A node's scan timing (the fields of `plcnet.control.stats.ScanSummary`)."""
        self.write(ScanStats(
            self._time_ns(log_time), node, cycle_s, scans, lateness_p50_s, lateness_p99_s,
            lateness_max_s, overruns, skipped,
        ))

    def record_device_state(
        self, machine: str, state: Mapping[str, object], *, log_time: float | None = None
    ) -> None:
        self.write(DeviceState(self._time_ns(log_time), machine, dict(state)))

    def record_workpiece(
        self,
        workpiece: str | int,
        position: str,
        *,
        step: WorkpieceStep | None = None,
        log_time: float | None = None,
    ) -> None:
        """A workpiece moved; with `step`, an operation of its route was done to it."""
        self.write(Workpiece(self._time_ns(log_time), workpiece, position, step))

    def record_event(
        self, kind: str, node: str | None, text: str, *, log_time: float | None = None, **fields: object
    ) -> None:
        """An operator-visible event of one of the kinds of `EventKind`; any other kind is a
        `ValueError` (see `plcnet.trace.records.cell`)."""
        self.write(CellEvent(self._time_ns(log_time), event_kind(kind), node, text, fields))

    def record_inputs(
        self, node: str, messages: Iterable[can.Message], *, log_time: float | None = None,
        lateness: float = 0.0, skipped: int = 0, overrun: bool = False, stale: bool = False,
    ) -> None:
        """The raw frames one scan of controller `node` read, in the order it read them, each
        stamped with the scan's time: one clock in a recording (python-can stamps a received
        frame with the wall clock, which a simulated run does not run on); with the scan's timing
        where it matters, or `stale` for a resumed controller's drain (`ControlInputs`)."""
        stamp = self._time_ns(log_time)
        messages = messages if isinstance(messages, list | tuple) else list(messages)
        with self._lock:
            if self._closed:
                raise ValueError("the recorder is closed")
            self._channels.write_inputs(node, messages, stamp, lateness, skipped, overrun, stale)
            self._pending += 1
            self.messages_written += 1

    def add_attachment(self, name: str, media_type: str, data: bytes) -> None:
        """Attach a file later than at opening (attachments sit between chunks)."""
        now_ns = int(self._clock() * NS_PER_S)
        with self._lock:
            self._channels.close_chunk()  # the attachment goes after every record before it
            self._writer.add_attachment(now_ns, now_ns, name, media_type, data)

    # -- durability --------------------------------------------------------------------------

    def flush(self) -> None:
        """Close the chunk in progress and hand everything to the operating system (and disk)."""
        with self._lock:
            if self._closed:
                return
            if self._pending:
                self._channels.close_chunk()  # the batches in progress go into the chunk first
                self._pending = 0
        if self._fsync:
            with contextlib.suppress(OSError, ValueError):  # closed meanwhile, or not a real file
                os.fsync(self._file.fileno())

    def file_size(self) -> int:
        with self._lock:
            return self._file.tell()

    def _flush_periodically(self, interval_s: float) -> None:
        while not self._stop.wait(interval_s):
            self.flush()

    def close(self) -> None:
        """Finish the file: last chunk, summary and footer. Idempotent. A file opened for `path`
        is closed; a file object handed in is flushed (and fsynced, if it has a descriptor) but
        left open, for its owner to read back or close."""
        self._end(finished=True)

    def abandon(self) -> None:
        """Stop as a killed run stops, but with every record written so far in complete chunks:
        the chunk in progress closed, no summary and no footer (a reader finds a cut file, as
        a killed run leaves). For a writer whose run is gone before it said it had finished.
        The file is left as `close()` leaves it."""
        self._end(finished=False)

    def _end(self, finished: bool) -> None:
        if self._closed:
            return
        self._stop.set()
        if self._flusher is not threading.current_thread():
            self._flusher.join()
        with self._lock:
            self._closed = True
            if finished:
                self._channels.flush()
                self._writer.finish()
            else:
                self._channels.close_chunk()
            self._file.flush()
            if self._fsync and self._owns_file:
                os.fsync(self._file.fileno())
            elif self._fsync:
                with contextlib.suppress(OSError, ValueError):  # no descriptor (io.BytesIO)
                    os.fsync(self._file.fileno())
            if self._owns_file:
                self._file.close()
            elif self._raw is not None:
                self._file.detach()  # type: ignore[attr-defined]  # the buffer goes, the file stays open

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        traceback: TracebackType | None,
    ) -> None:
        self.close()
