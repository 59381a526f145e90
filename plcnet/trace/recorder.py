"""Recording a run to one MCAP file: every frame, decoded signal, firing, scan statistic and event.

A recording is self-contained: run metadata (an MCAP Metadata record named "plcnet") and
attachments (the cell file, the DBC files) are written first, then the messages, in zstd-compressed
chunks. Every channel is JSON with a JSON schema (see `plcnet.trace.schemas`). The topics:

- `/can/frames`: every CAN frame as seen on the bus, once per frame on the wire: `timestamp`,
  `id`, `extended`, `remote`, `error`, `fd`, `brs`, `esi`, `dlc`, `data` (base64), `channel`,
  `node` (the sender, if known, else null) and `direction` ("tx" when the recording process sent
  it, "rx" otherwise).
- `/can/decoded`: `id`, `name` (the DBC message), `node` (sender), `signals` (name -> value).
- `/can/rejected`: the frame fields, `node` (the receiving node that rejected it), `sender`,
  `reason` (short and machine-readable: `unknown_id`, `bad_length`, `bad_counter`,
  `bad_checksum`, ...) and `detail` (one line for a person).
- `/net/firings`: `controller`, `transition`, `global` (the global transition id, or null),
  `scan` (scan number, or null), `marking` (places marked after the firing), `commands` sent
  (`{machine, code, params}`).
- `/net/gates`: `controller`, `signal`, `value`.
- `/scan/stats`: `node`, `cycle_s`, `scans`, `overruns`, `skipped` (counts since the node started),
  `lateness_p50_s`, `lateness_p99_s`, `lateness_max_s` (over the node's recent window); the last
  record of a node describes its whole run.
- `/device/state`: `machine`, `state` (what the firmware reports, as an object).
- `/cell/workpieces`: `workpiece` (id), `position` (its positional state).
- `/cell/events`: `kind` (start, stop, fault, hold, resume, reset, info), `node`, `text`, `fields`.
- `/control/inputs`: `node` (a controller) and `frames`, every raw frame one of its scans drained
  from its port (accepted or rejected, in order; each with the frame fields), at the scan's time:
  what `plcnet replay --verify` feeds the controller again.

Each message also carries its log time as `timestamp`. Every method takes `log_time` in float
seconds; without it a frame uses its own timestamp and everything else the recorder's clock.

A killed run (SIGKILL, power cut) loses at most what arrived since the last flush: the mcap
Writer's public `flush()` closes the chunk in progress and flushes the file, and a background
thread calls it every `flush_interval_s` (and then fsyncs, unless `fsync=False`), so an idle bus
does not keep a chunk open. The recorder is safe to call from several threads (one lock).
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import os
import threading
import time
from collections.abc import Callable, Iterable, Mapping
from types import TracebackType
from typing import Any, BinaryIO, Self

import can
from mcap.writer import CompressionType, Writer

from plcnet import __version__
from plcnet.errors import InputError
from plcnet.trace import schemas
from plcnet.trace.frames import NS_PER_S, FrameEncoder, frame_fields, split_time

METADATA_NAME = "plcnet"
TRACE_FORMAT = "plcnet-trace/1"
DEFAULT_CHUNK_SIZE = 512 * 1024

Attachment = tuple[str, str, bytes]


def _jsonable(value: object) -> object:
    """`json.dumps` fallback: cantools' NamedSignalValue as its name, dataclasses as dicts."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return dataclasses.asdict(value)
    name = getattr(value, "name", None)
    if isinstance(name, str):
        return name
    if isinstance(value, (set, frozenset, tuple)):
        return list(value)
    if isinstance(value, bytes):
        return value.hex()
    return str(value)


def _command(command: object) -> dict[str, Any]:
    """A command as `{machine, code, params}`, from a mapping or an object with those attributes."""
    if isinstance(command, Mapping):
        return dict(command)
    params = getattr(command, "params", ())
    return {
        "machine": str(getattr(command, "machine", "")),
        "code": str(getattr(command, "code", command)),
        "params": dict(params) if params else {},
    }


class Recorder:
    """Writes one MCAP recording; use as a context manager, or call `close()`."""

    def __init__(
        self,
        path: str | os.PathLike[str],
        *,
        metadata: Mapping[str, str] | None = None,
        attachments: Iterable[Attachment] = (),
        flush_interval_s: float = 0.5,
        chunk_size: int = DEFAULT_CHUNK_SIZE,
        fsync: bool = True,
        clock: Callable[[], float] = time.time,
    ) -> None:
        self.path = os.fspath(path)
        self._clock = clock
        self._fsync = fsync
        self._lock = threading.Lock()
        try:
            self._file: BinaryIO = open(self.path, "wb")  # noqa: SIM115 - closed in close()
        except OSError as exc:
            raise InputError(f"cannot write the recording: {exc.strerror}", self.path) from None
        self._writer = Writer(self._file, chunk_size=chunk_size, compression=CompressionType.ZSTD)
        self._writer.start(profile="", library=f"plcnet/{__version__}")
        self._pending = 0
        self._closed = False
        self.messages_written = 0
        now_ns = int(clock() * NS_PER_S)
        info = {"trace_format": TRACE_FORMAT, "plcnet_version": __version__}
        info.update({str(key): str(value) for key, value in (metadata or {}).items()})
        self._writer.add_metadata(METADATA_NAME, info)
        for name, media_type, data in attachments:
            self._writer.add_attachment(now_ns, now_ns, name, media_type, data)
        self._channels: dict[str, int] = {}
        for topic in schemas.TOPICS:
            schema_id = self._writer.register_schema(topic.schema_name, "jsonschema", topic.schema_bytes())
            self._channels[topic.topic] = self._writer.register_channel(topic.topic, "json", schema_id)
        self._file.flush()  # a run killed before its first chunk still leaves a recognisable MCAP file
        self._frames_channel = self._channels[schemas.CAN_FRAMES.topic]
        self._encoder = FrameEncoder()
        self._json = json.JSONEncoder(separators=(",", ":"), default=_jsonable).encode
        self._stop = threading.Event()
        self._flusher = threading.Thread(
            target=self._flush_periodically, args=(flush_interval_s,), name="plcnet-recorder", daemon=True
        )
        self._flusher.start()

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
        sec, nsec = split_time(msg.timestamp if log_time is None else log_time)
        data = self._encoder.encode(msg, sec, nsec, node, direction)
        stamp = sec * NS_PER_S + nsec
        with self._lock:
            if self._closed:
                raise ValueError("the recorder is closed")
            self._writer.add_message(self._frames_channel, stamp, data, stamp)
            self._pending += 1
            self.messages_written += 1

    # -- everything else ---------------------------------------------------------------------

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
        self._record(
            schemas.CAN_DECODED,
            log_time,
            {"id": frame_id, "name": name, "node": node, "signals": dict(signals)},
        )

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
        """A frame that receiving `node` counted and ignored, and why."""
        fields = frame_fields(msg)
        del fields["timestamp"]  # the log time, which defaults to the frame's own time
        fields.update(node=node, sender=sender, reason=reason, detail=detail)
        self._record(schemas.CAN_REJECTED, msg.timestamp if log_time is None else log_time, fields)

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
        """A firing and the marking after it (places in the order the controller lists them)."""
        self._record(
            schemas.NET_FIRINGS,
            log_time,
            {
                "controller": controller,
                "transition": transition,
                "global": global_id,
                "scan": scan,
                "marking": list(marking),
                "commands": [_command(command) for command in commands],
            },
        )

    def record_gate(
        self, controller: str, signal: str, value: object, *, log_time: float | None = None
    ) -> None:
        self._record(
            schemas.NET_GATES, log_time, {"controller": controller, "signal": signal, "value": value}
        )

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
        **_ignored: object,
    ) -> None:
        """A node's scan timing (the fields of `plcnet.control.stats.ScanSummary`; extras ignored)."""
        self._record(
            schemas.SCAN_STATS,
            log_time,
            {
                "node": node,
                "cycle_s": cycle_s,
                "scans": scans,
                "lateness_p50_s": lateness_p50_s,
                "lateness_p99_s": lateness_p99_s,
                "lateness_max_s": lateness_max_s,
                "overruns": overruns,
                "skipped": skipped,
            },
        )

    def record_device_state(
        self, machine: str, state: Mapping[str, object], *, log_time: float | None = None
    ) -> None:
        self._record(schemas.DEVICE_STATE, log_time, {"machine": machine, "state": dict(state)})

    def record_workpiece(
        self, workpiece: str | int, position: str, *, log_time: float | None = None, **step: object
    ) -> None:
        """A workpiece moved; with `step` (operation, subtask, workplace, machines, program, step,
        left: the schema's fields) an operation of its route was done to it."""
        fields = {"workpiece": workpiece, "position": position, **step}
        self._record(schemas.CELL_WORKPIECES, log_time, fields)

    def record_event(
        self, kind: str, node: str | None, text: str, *, log_time: float | None = None, **fields: object
    ) -> None:
        """An operator-visible event: start, stop, fault, hold, resume, reset or info."""
        if kind not in schemas.EVENT_KINDS:
            raise ValueError(f"event kind must be one of {', '.join(schemas.EVENT_KINDS)}, not {kind!r}")
        self._record(
            schemas.CELL_EVENTS, log_time, {"kind": kind, "node": node, "text": text, "fields": fields}
        )

    def record_inputs(
        self, node: str, messages: Iterable[can.Message], *, log_time: float | None = None
    ) -> None:
        """The raw frames one scan of controller `node` read, in the order it read them."""
        self._record(
            schemas.CONTROL_INPUTS, log_time, {"node": node, "frames": [frame_fields(m) for m in messages]}
        )

    def add_attachment(self, name: str, media_type: str, data: bytes) -> None:
        """Attach a file later than at opening (attachments sit between chunks)."""
        now_ns = int(self._clock() * NS_PER_S)
        with self._lock:
            self._writer.add_attachment(now_ns, now_ns, name, media_type, data)

    def _record(self, topic: schemas.Topic, log_time: float | None, body: dict[str, Any]) -> None:
        sec, nsec = split_time(self._clock() if log_time is None else log_time)
        data = self._json({"timestamp": {"sec": sec, "nsec": nsec}, **body}).encode()
        stamp = sec * NS_PER_S + nsec
        with self._lock:
            if self._closed:
                raise ValueError("the recorder is closed")
            self._writer.add_message(self._channels[topic.topic], stamp, data, stamp)
            self._pending += 1
            self.messages_written += 1

    # -- durability --------------------------------------------------------------------------

    def flush(self) -> None:
        """Close the chunk in progress and hand everything to the operating system (and disk)."""
        with self._lock:
            if self._closed:
                return
            if self._pending:
                self._writer.flush()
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
        """Finish the file: last chunk, summary and footer. Idempotent."""
        if self._closed:
            return
        self._stop.set()
        if self._flusher is not threading.current_thread():
            self._flusher.join()
        with self._lock:
            self._closed = True
            self._writer.finish()
            self._file.flush()
            if self._fsync:
                os.fsync(self._file.fileno())
            self._file.close()

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        traceback: TracebackType | None,
    ) -> None:
        self.close()
