"""The `.mcap` log format for python-can: `can_logger -f x.mcap`, `can_player x.mcap`, `can.LogReader`.

Registered through python-can's entry points `can.io.message_writer` and `can.io.message_reader`
(see pyproject.toml), which `can.Logger` and `can.LogReader` look up by file suffix. The writer is
a `Recorder` that records frames only (topic `/can/frames`, node unknown); the reader plays the
`/can/frames` topic of any plcnet recording. `can_logger` finalises its file only on SIGINT, but the
recorder flushes complete chunks every half second, so a killed logger leaves a readable file.
"""

from __future__ import annotations

import logging
from collections.abc import Iterator
from typing import Any

import can
from can.io.generic import MessageReader, SizedMessageWriter

from plcnet.trace.reader import TraceReader
from plcnet.trace.recorder import Recorder

_log = logging.getLogger(__name__)


class McapWriter(SizedMessageWriter):
    """Writes every message it receives to `/can/frames` of a new plcnet recording."""

    def __init__(self, file: Any, append: bool = False, **kwargs: Any) -> None:
        if append:
            raise ValueError("appending to an MCAP recording is not supported")
        if not isinstance(file, str) and not hasattr(file, "__fspath__"):
            raise TypeError("McapWriter needs a file name, not a file object")
        self._recorder = Recorder(file, metadata={"writer": "python-can"})

    def on_message_received(self, msg: can.Message) -> None:
        self._recorder.record_frame(msg)

    def file_size(self) -> int:
        return self._recorder.file_size()

    def stop(self) -> None:
        self._recorder.close()


class McapReader(MessageReader):
    """Yields the recorded `/can/frames` as python-can messages, in time order."""

    def __init__(self, file: Any, **kwargs: Any) -> None:
        if not isinstance(file, str) and not hasattr(file, "__fspath__"):
            raise TypeError("McapReader needs a file name, not a file object")
        self._reader = TraceReader(file)

    def __iter__(self) -> Iterator[can.Message]:
        yield from self._reader.frames()
        if self._reader.truncation is not None:
            _log.warning("%s", self._reader.truncation.line())

    def stop(self) -> None:
        """Nothing to release: each iteration opens and closes the file itself."""
