"""The `.mcap` log format for python-can: `can_logger -f x.mcap`, `can_player x.mcap`, `can.LogReader`.

Registered through python-can's entry points `can.io.message_writer` and `can.io.message_reader`
(see pyproject.toml), which `can.Logger` and `can.LogReader` look up by file suffix. The writer is
a `Recorder` that records frames only (topic `/can/frames`, node unknown); the reader plays the
`/can/frames` topic of any plcnet recording. `can_logger` finalises its file only on SIGINT, but the
recorder flushes complete chunks every half second, so a killed logger leaves a readable file.

Both keep python-can's contract for its binary formats (`BinaryIOMessageWriter` and
`BinaryIOMessageReader`, so `x.mcap.gz` works too): they take a path or a binary file object,
expose it as `file`, and `stop()` (or leaving the `with` block) closes it, a file object handed in
included; the reader also closes it once it has yielded the last message. Appending is refused
(an MCAP file ends in its summary). Every field python-can's `Message.equals` compares comes back
as written: the timestamp to the nanosecond (the very same float for a Unix time), id and its
width, remote, error, CAN FD with BRS and ESI, dlc, data, channel as str or int, and direction
(`is_rx`). A text file opened on a binary one (python-can's tests open files in text mode unless
told otherwise) is used through its binary buffer, since MCAP is binary.
"""

from __future__ import annotations

import io
import logging
import os
from collections.abc import Iterator
from typing import Any, BinaryIO

import can
from can.io.generic import BinaryIOMessageReader, BinaryIOMessageWriter

from plcnet.errors import InputError
from plcnet.trace.reader import TraceReader
from plcnet.trace.recorder import Recorder
from plcnet.trace.streams import stream_name

_log = logging.getLogger(__name__)


def _binary(file: Any) -> Any:
    """The binary file to read or write: the file itself, or the buffer under a text file."""
    if isinstance(file, io.TextIOBase):
        buffer = getattr(file, "buffer", None)
        if buffer is None:
            raise TypeError(f"MCAP is binary: {stream_name(file)} is a text stream with no binary buffer")
        file.flush()
        return buffer
    return file


class McapWriter(BinaryIOMessageWriter):
    """Writes every message it receives to `/can/frames` of a new plcnet recording."""

    file: BinaryIO

    def __init__(self, file: Any, append: bool = False, **kwargs: Any) -> None:
        if append:
            raise ValueError("appending to an MCAP recording is not supported")
        if isinstance(file, (str, os.PathLike)):
            self._recorder = Recorder(file, metadata={"writer": "python-can"})
            self.file = self._recorder.file
        else:
            self._recorder = Recorder(_binary(file), metadata={"writer": "python-can"})
            self.file = file

    def on_message_received(self, msg: can.Message) -> None:
        self._recorder.record_frame(msg)

    def file_size(self) -> int:
        return self._recorder.file_size()

    def stop(self) -> None:
        """Finish the recording and close its file. Idempotent."""
        self._recorder.close()
        self.file.close()


class McapReader(BinaryIOMessageReader):
    """Yields the recorded `/can/frames` as python-can messages, in time order, once."""

    file: BinaryIO

    def __init__(self, file: Any, **kwargs: Any) -> None:
        opened = isinstance(file, (str, os.PathLike))
        try:
            self.file = open(file, "rb") if opened else file  # noqa: SIM115 - closed in stop()
        except OSError as exc:
            raise InputError(f"cannot read the recording: {exc.strerror}", os.fspath(file)) from None
        try:
            self._reader = TraceReader(_binary(self.file))
        except BaseException:
            if opened:
                self.file.close()
            raise

    def __iter__(self) -> Iterator[can.Message]:
        yield from self._reader.frames()
        if self._reader.truncation is not None:
            _log.warning("%s", self._reader.truncation.line())
        self.stop()

    def stop(self) -> None:
        """Close the file. Idempotent."""
        self.file.close()
