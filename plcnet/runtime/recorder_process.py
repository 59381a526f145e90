"""A run's recording written by a second process: the run's process only hands over what happened.

On the simulated clock the recorder's work (every frame decoded again for `/can/decoded`, the
batches, compression, the file) costs about as much CPU as the run itself, and it does not have to
be done where the run is: a forked child process does it, on another core. The run's process turns
each observer call into plain values (a frame's fields, not the frame), appends them to a list and
hands the list over a pipe every `HANDOVER_CALLS` calls. The child makes the same
`RecordingObserver` calls on the same `Recorder`, in the same order, so the recording holds the
same records as one written in the run's process (a test compares them).

It is for runs where nothing else feeds the recording: the simulated clock (no real-time thread of
the run's own), no bus monitor (every sender in this process), no other thread at the fork.
`recorder_process_fits` says whether a run is one. What the child cannot do (a file it cannot
write, a disk that fills) comes back as the `InputError` the recorder would have raised: when
it opens the file, before the run starts, and at `close()`. A run's process that dies leaves the
child with an ended pipe: it writes every record it was handed into complete chunks and leaves
the file without its summary, as a killed run's file is (what was not handed over yet is lost,
as the batches in progress of a killed run are).
"""

from __future__ import annotations

import multiprocessing
import pickle
import queue
import signal
import threading
from collections.abc import Callable, Iterable, Mapping
from multiprocessing.connection import Connection
from pathlib import Path
from types import TracebackType
from typing import Any, Self

import can
from cantools.database.can import Database

from plcnet.control.stats import ON_TIME, ScanSummary, ScanTiming
from plcnet.errors import InputError, InternalError
from plcnet.fieldbus.simbus import WireFrame
from plcnet.net.engine import Firing
from plcnet.runtime.recording import RecordingObserver
from plcnet.trace.recorder import Attachment, Recorder
from plcnet.trace.records import TraceRecord

HANDOVER_CALLS = 2048  # observer calls handed over at once (a pipe write and a pickle each)
FRAME, INPUTS, WIRE, CALL, WORKPIECE, WRITE = range(6)  # what a handed-over call is
STOPPED = ("failed", "the recorder process stopped")  # what an ended pipe says
QUEUED = 32  # handed-over lists the child holds before the run's process waits for it
_CLOSE = b"close"

# A frame as plain values: time, node, direction, then the python-can fields a recording keeps.
FrameValues = tuple[int, bool, bool, bool, bool, bool, bool, int, bytes, Any]


def recorder_process_fits(realtime: bool, monitored: bool) -> bool:
    """Whether a run's recording can be written by a forked process: on the simulated clock, with
    no bus monitor (its thread would call the observer beside the scans), where this system
    forks, and with no other thread running now (a fork copies only the calling thread, and any
    lock another one holds stays held in the child)."""
    return (
        not realtime and not monitored and "fork" in multiprocessing.get_all_start_methods()
        and threading.active_count() == 1
    )


def _values(msg: can.Message) -> FrameValues:
    return (msg.arbitration_id, msg.is_extended_id, msg.is_remote_frame, msg.is_error_frame, msg.is_fd,
            msg.bitrate_switch, msg.error_state_indicator, msg.dlc, bytes(msg.data), msg.channel)


def _message(values: FrameValues, timestamp: float) -> can.Message:
    frame_id, extended, remote, error, fd, brs, esi, dlc, data, channel = values
    return can.Message(
        timestamp=timestamp, arbitration_id=frame_id, is_extended_id=extended, is_remote_frame=remote,
        is_error_frame=error, channel=channel, dlc=dlc, data=data, is_fd=fd, bitrate_switch=brs,
        error_state_indicator=esi, check=False,
    )


class _WireView:
    """What `RecordingObserver.wire` reads of a `WireFrame`, as handed over."""

    __slots__ = ("arbitration_id", "busy_s", "errors", "is_extended_id", "losses", "queued_at", "sender",
                 "started_at", "timestamp")

    def __init__(self, values: tuple[Any, ...]) -> None:
        (self.timestamp, self.arbitration_id, self.is_extended_id, self.sender, self.queued_at,
         self.started_at, self.busy_s, self.losses, self.errors) = values


class RecorderProcess:
    """A `Recorder` and its `RecordingObserver` in a forked child; this object is both the run's
    observer and the recording's recorder (`write`, `close`, `path`). Use as a context manager.

    Not thread-safe: the run's scheduler thread is its only caller (see `recorder_process_fits`).
    """

    def __init__(
        self,
        path: str | Path,
        *,
        database: Database,
        places: Mapping[str, tuple[str, ...]],
        metadata: Mapping[str, str],
        attachments: Iterable[Attachment] = (),
        clock: Callable[[], float],
        recorder: Callable[..., Recorder] = Recorder,
    ) -> None:
        """`recorder`: what makes the child's recorder, given the path and the keywords
        `metadata`, `attachments` and `clock` (the class, or a partial of it with more)."""
        self.path = str(path)
        self.messages_written = 0  # known once closed
        self._calls: list[tuple[Any, ...]] = []
        self._failure: tuple[str, Any] | None = None  # what the child said when it stopped early
        self._closed = False
        context = multiprocessing.get_context("fork")
        ours, theirs = context.Pipe()
        self._link = ours
        opened = clock()  # the attachments' time, on the run's clock, as a recorder here gives them
        self._process = context.Process(
            target=_serve, name="plcnet-recorder", daemon=True,
            args=(theirs, ours, recorder, self.path, dict(metadata), list(attachments), opened, database,
                  dict(places)),
        )
        self._process.start()
        theirs.close()
        reply = self._reply()
        if reply[0] != "ready":
            self._process.join()
            raise InputError(*reply[1])

    # -- the observer: what the run tells it, as plain values -------------------------------

    def frame(self, time: float, node: str | None, direction: str, msg: can.Message) -> None:
        calls = self._calls
        calls.append((FRAME, time, node, direction, (
            msg.arbitration_id, msg.is_extended_id, msg.is_remote_frame, msg.is_error_frame, msg.is_fd,
            msg.bitrate_switch, msg.error_state_indicator, msg.dlc, bytes(msg.data), msg.channel)))
        if len(calls) >= HANDOVER_CALLS:
            self._hand_over()

    def inputs(self, time: float, node: str, messages: list[can.Message], *,
               timing: ScanTiming = ON_TIME, stale: bool = False) -> None:
        frames = [(msg.arbitration_id, msg.is_extended_id, msg.is_remote_frame, msg.is_error_frame, msg.is_fd,
                   msg.bitrate_switch, msg.error_state_indicator, msg.dlc, bytes(msg.data), msg.channel)
                  for msg in messages]  # `_values` of each, inline: a scan's every read is here
        timed = None if timing is ON_TIME else (timing.lateness_s, timing.skipped, timing.overrun)
        calls = self._calls
        calls.append((INPUTS, time, node, frames, timed, stale))
        if len(calls) >= HANDOVER_CALLS:
            self._hand_over()

    def wire(self, frame: WireFrame) -> None:
        calls = self._calls
        calls.append((WIRE, (frame.timestamp, frame.arbitration_id, frame.is_extended_id, frame.sender,
                             frame.queued_at, frame.started_at, frame.busy_s, frame.losses, frame.errors)))
        if len(calls) >= HANDOVER_CALLS:
            self._hand_over()

    def firing(self, time: float, node: str, firing: Firing, gid: str | None) -> None:
        self._call("firing", time, node, firing, gid)

    def gate(self, time: float, node: str, signal: str, value: bool) -> None:
        self._call("gate", time, node, signal, value)

    def event(self, time: float, kind: str, node: str, text: str, **fields: Any) -> None:
        self._calls.append((CALL, "event", (time, kind, node, text), fields))

    def rejected(self, time: float, node: str, msg: can.Message, reason: str, detail: str) -> None:
        self._call("rejected_values", time, node, _values(msg), msg.timestamp, reason, detail)

    def scan_stats(self, time: float, summary: ScanSummary) -> None:
        self._call("scan_stats", time, summary)

    def workpiece(self, part: Any, location: str, time: float, step: Any = None) -> None:
        """A plant listener, as `RecordingObserver.workpiece`: the part as it is now."""
        self._calls.append((WORKPIECE, part.id, location, time, step, len(part.route), bool(part.left)))

    # -- the recorder ------------------------------------------------------------------------

    def write(self, record: TraceRecord) -> None:
        """One record, on its topic, at its own time (after every call handed in before it)."""
        self._calls.append((WRITE, record))

    def close(self) -> None:
        """Hand over what is left, let the child finish the file and wait for it; a failure of
        the child is the `InputError` the recorder would have raised here. Idempotent."""
        if self._closed:
            return
        self._closed = True
        self._hand_over()
        reply = self._failure
        if reply is None:
            try:
                self._link.send_bytes(_CLOSE)
                reply = self._reply()
            except OSError:
                reply = STOPPED
        self._link.close()
        self._process.join()
        kind, said = reply
        if kind == "closed":
            self.messages_written = int(said)
            return
        if kind == "error":
            raise InputError(*said)
        if kind == "bug":
            raise InternalError(f"the recorder process failed: {said}")
        raise InputError(f"cannot write the recording: {said}", self.path)

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        traceback: TracebackType | None,
    ) -> None:
        self.close()

    # -- the pipe ----------------------------------------------------------------------------

    def _call(self, name: str, *args: Any) -> None:
        self._calls.append((CALL, name, args, {}))

    def _hand_over(self) -> None:
        calls, self._calls = self._calls, []
        if not calls or self._failure is not None:
            return
        try:
            self._link.send_bytes(pickle.dumps(calls, pickle.HIGHEST_PROTOCOL))
        except OSError:  # the child is gone: the run goes on, `close()` says why
            self._failure = STOPPED
            return
        if self._link.poll():  # the child said something before being asked: it failed
            self._failure = self._reply()

    def _reply(self) -> tuple[str, Any]:
        try:
            reply = self._link.recv()
        except (EOFError, OSError):
            return STOPPED
        return reply  # type: ignore[no-any-return]


def _serve(
    link: Connection, runs_end: Connection, make: Callable[..., Recorder], path: str,
    metadata: dict[str, str], attachments: list[Attachment], opened: float, database: Database,
    places: dict[str, tuple[str, ...]],
) -> None:
    """The child: open the recorder, then make every handed-over call until told to close."""
    runs_end.close()  # the run's end of the pipe, copied by the fork: else the pipe never ends
    # Signals for the run (Ctrl-C, a stop, an operator's reset, also sent to the whole process
    # group) are the run's to handle: the child ends when the pipe says so, and the handlers
    # the fork copied are the run's.
    for name in ("SIGINT", "SIGTERM", "SIGHUP", "SIGUSR1", "SIGUSR2"):
        signal.signal(getattr(signal, name), signal.SIG_IGN)
    try:
        recorder = make(path, metadata=metadata, attachments=attachments, clock=lambda: opened)
    except InputError as exc:
        link.send(("error", (exc.message, exc.file, exc.where, exc.rule)))
        return
    link.send(("ready", None))
    observer = _ChildObserver(recorder, database, places)
    # The pipe is read on a thread of its own, so the run's process never waits on its writes
    # while calls handed over before are being made (at most QUEUED lists ahead: then it does).
    received: queue.Queue[bytes | None] = queue.Queue(QUEUED)
    threading.Thread(target=_receive, args=(link, received), name="plcnet-recorder-pipe", daemon=True).start()
    try:
        while True:
            data = received.get()
            if data is None:  # the run's process is gone without closing: a cut file, as it leaves
                recorder.abandon()
                return
            if data == _CLOSE:
                recorder.close()
                link.send(("closed", recorder.messages_written))
                return
            observer.make(pickle.loads(data))
    except OSError as exc:
        recorder.abandon()
        link.send(("failed", exc.strerror or str(exc)))
    except Exception as exc:  # a bug: the file keeps what was written, the run is told at close
        recorder.abandon()
        link.send(("bug", f"{type(exc).__name__}: {exc}"))


def _receive(link: Connection, received: queue.Queue[bytes | None]) -> None:
    while True:
        try:
            data = link.recv_bytes()
        except (EOFError, OSError):
            received.put(None)
            return
        received.put(data)
        if data == _CLOSE:
            return


class _ChildObserver(RecordingObserver):
    """The `RecordingObserver` of the child, making the calls as they were handed over."""

    def make(self, calls: list[tuple[Any, ...]]) -> None:
        for call in calls:
            kind = call[0]
            if kind == FRAME:
                _, time, node, direction, values = call
                self.frame(time, node, direction, _message(values, time))
            elif kind == INPUTS:
                _, time, node, frames, timed, stale = call
                timing = ON_TIME if timed is None else ScanTiming(*timed)
                self.inputs(time, node, [_message(values, time) for values in frames], timing=timing,
                            stale=stale)
            elif kind == WIRE:
                self.wire(_WireView(call[1]))  # type: ignore[arg-type]
            elif kind == WORKPIECE:
                self.workpiece_moved(*call[1:])
            elif kind == WRITE:
                self.recorder.write(call[1])
            else:
                _, name, args, fields = call
                getattr(self, name)(*args, **fields)

    def rejected_values(
        self, time: float, node: str, values: FrameValues, timestamp: float, reason: str, detail: str,
    ) -> None:
        self.rejected(time, node, _message(values, timestamp), reason, detail)
