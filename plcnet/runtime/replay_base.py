"""What every part of `plcnet replay --verify` shares: a divergence, a replayer, frames in words.

A replayer is one re-execution or cross-check stepped through the recording (`Replayer`): the
verification walks the recording once, in log-time order, and hands each replayer every record of
one log time (`step`), then tells it the recording ended (`finish`); the first divergence any of
them returns is the verdict. A divergence names the time, the node, the topic where the recording
disagrees, what the check expected there and what the recording holds ("found").
"""

from __future__ import annotations

from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import can
from cantools.database.can import Database

from plcnet.fieldbus import messages_by_id
from plcnet.fieldbus.decoded import DecodedSignals
from plcnet.fieldbus.e2e import CRC
from plcnet.trace.records import RawFrame, TraceRecord

FrameKey = tuple[int, bool, bool, bool, bool, bool, bool, int, bytes]


@dataclass(frozen=True)
class Divergence:
    """Where the recording disagrees with a re-execution or with another of its views."""

    time: float
    node: str
    topic: str
    expected: str
    found: str

    def line(self) -> str:
        return f"t={self.time:.6f} s {self.node} {self.topic}: expected {self.expected}, found {self.found}"


class Replayer(Protocol):
    """One re-execution or cross-check, stepped through the recording by `verify_recording`."""

    def step(self, records: Sequence[TraceRecord]) -> Divergence | None:
        """Every record of one log time (file order); the first divergence it shows, if any."""
        ...

    def finish(self, truncated: bool) -> Divergence | None:
        """The recording ended (cut, if `truncated`): what must not be left over."""
        ...


class SendTimes:
    """The float at which each re-executed controller sent a frame of the log time being stepped:
    the recording keeps nanoseconds, and a frame put on the device replay's wire a float off the
    run's would arbitrate with other frames the run's did not meet (a late scan, a timer's retry).
    The controllers' replays step each log time before the devices' replay: it takes them there."""

    def __init__(self) -> None:
        self._time_ns = -1
        self._sent: dict[tuple[str, FrameKey], deque[float]] = {}

    def put(self, node: str, time_ns: int, msg: can.Message, at: float) -> None:
        if time_ns != self._time_ns:  # only the log time being stepped is kept
            self._sent.clear()
            self._time_ns = time_ns
        self._sent.setdefault((node, message_key(msg)), deque()).append(at)

    def take(self, node: str, time_ns: int, frame: RawFrame) -> float | None:
        if time_ns != self._time_ns:
            return None
        sent = self._sent.get((node, frame_key(frame)))
        return sent.popleft() if sent else None


def frame_key(frame: RawFrame) -> FrameKey:
    """What makes two records the same frame on the wire: identifier, flags, length and bytes
    (not the time, which each view stamps itself, nor the channel name a bus adds)."""
    return (frame.frame_id, frame.extended, frame.remote, frame.error, frame.fd, frame.brs, frame.esi,
            frame.dlc, frame.data)


def message_key(msg: can.Message) -> FrameKey:
    return frame_key(RawFrame.from_message(msg, 0))


class Describer:
    """Frames and firings as one readable phrase, with the DBC's names."""

    def __init__(self, database: Database) -> None:
        self.messages = messages_by_id(database)
        self._decoded = DecodedSignals(database)  # cantools' decodes, remembered

    def name(self, msg: can.Message) -> str | None:
        message = self.messages.get(msg.arbitration_id)
        return None if message is None or msg.is_extended_id else message.name

    def signals(self, msg: can.Message) -> dict[str, Any]:
        """The frame's signals (choices as names), as the recorder decodes them; {} when it does not
        decode (unknown id, extended, too short)."""
        if msg.is_extended_id:
            return {}
        return self.signals_of(msg.arbitration_id, bytes(msg.data))

    def signals_of(self, frame_id: int, data: bytes) -> dict[str, Any]:
        """`signals` of a base frame's identifier and payload (a fresh dict each time)."""
        try:
            return self._decoded.of(frame_id, data) or {}
        except Exception:  # a frame that does not decode is described by its bytes alone
            return {}

    def frame(self, msg: can.Message) -> str:
        values = " ".join(f"{k}={v}" for k, v in self.signals(msg).items() if k != CRC)
        name = self.name(msg) or f"0x{msg.arbitration_id:03X}"
        return f"{name} {values} [{bytes(msg.data).hex(' ')}]".replace("  ", " ")

    def raw(self, frame: RawFrame) -> str:
        return self.frame(frame.to_message())
