"""Hold intervals of a recording, and the frames recorded during them by kind, against the rest.

A held cell must be quiet on the bus (DESIGN.md, Runtime): heartbeats, device Status frames and
answers only. This is what shows whether it was. A hold interval runs from the system
controller's first `hold` event to the `resume` that ends it (an operator's reset took effect),
or to the end of the recording; `hold` events inside it (another node faulting) add their
reasons, and a `resume` outside a hold (a reset of a running cell) changes nothing. Intervals are
half-open: a frame at the instant a hold begins counts in it, one at the instant of its resume
does not; one still open at the end takes in the recording's last message.

The counts are the frames this recording holds. A process records what it sent and what it
heard, so for a cell spread over processes they are the bus as that process saw it, and only
the system controller's process records holds at all. A hold that began before the recording's
first message (a later file of a rotated recording) is not seen.

Which kind a frame is comes from outside, as `FrameKinds` (an 11-bit identifier's kind), because
message names belong to the fieldbus layer, which this one does not import: `plcnet trace` reads
them from the recording's attached cell DBC. Without one every frame is "other".

`HoldSplitter` does its part inside the summary's single pass at no cost per frame: the summary
counts frames by identifier into a Counter, as it always did, and at each start or end of a hold
the splitter keeps that Counter as a segment and hands back a fresh one.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Any

from plcnet.trace.records import NS_PER_S, CellEvent, EventKind

HEARTBEAT, STATUS, FROM_COORDINATOR, REPORT, COMMAND, OTHER = (
    "heartbeat", "status", "coordinator", "report", "command", "other",
)
# Heartbeats of every node, device Status, the coordinator's Fire/Release/Resync, participants'
# Reports, controllers' Commands to their devices, and everything else (Sync, Fault, frames the
# cell's DBC lacks, 29-bit and error frames).
FRAME_KINDS: tuple[str, ...] = (HEARTBEAT, STATUS, FROM_COORDINATOR, REPORT, COMMAND, OTHER)
TOTAL = "total"
HOLD_EDGES = frozenset({EventKind.HOLD, EventKind.RESUME})

FrameKey = tuple[bool, int] | None  # (extended, identifier) as the summary counts it; None: error frame


@dataclass(frozen=True)
class FrameKinds:
    """The kind (one of FRAME_KINDS) of each 11-bit identifier, and where that was read."""

    source: str
    by_id: Mapping[int, str]

    def of(self, key: FrameKey) -> str:
        if key is None or key[0]:
            return OTHER
        return self.by_id.get(key[1], OTHER)


@dataclass(frozen=True)
class FrameRates:
    """The frames recorded over `duration_s` seconds, by kind (every kind of FRAME_KINDS)."""

    duration_s: float
    frames: dict[str, int]

    @property
    def total(self) -> int:
        return sum(self.frames.values())

    def per_s(self, kind: str = TOTAL) -> float | None:
        """Frames of `kind` (default: all) per second; None over no time at all."""
        if self.duration_s <= 0:
            return None
        count = self.total if kind == TOTAL else self.frames[kind]
        return count / self.duration_s

    def to_json(self) -> dict[str, Any]:
        return {
            "duration_s": self.duration_s,
            "frames": {**self.frames, TOTAL: self.total},
            "frames_per_s": {kind: self.per_s(kind) for kind in (*FRAME_KINDS, TOTAL)},
        }


@dataclass(frozen=True)
class HoldInterval:
    """One hold: when, why (its first hold event's reason, then any later ones'), until when."""

    start_s: float
    end_s: float
    node: str | None  # who recorded the hold (the system controller)
    reasons: tuple[str, ...]
    resumed: bool  # False: still holding when the recording ends
    bus: FrameRates

    @property
    def reason(self) -> str:
        return self.reasons[0]

    @property
    def duration_s(self) -> float:
        return self.bus.duration_s

    def to_json(self) -> dict[str, Any]:
        return {
            "start_s": self.start_s, "end_s": self.end_s, "duration_s": self.duration_s,
            "node": self.node, "reason": self.reason, "reasons": list(self.reasons),
            "until": "resume" if self.resumed else "end of recording", **self.bus.to_json(),
        }


@dataclass(frozen=True)
class HoldReport:
    """Every hold interval, the frames of all of them together, and of the time outside them."""

    intervals: tuple[HoldInterval, ...]
    holding: FrameRates
    running: FrameRates
    kinds_from: str | None  # where the frames' kinds were read; None: not told apart

    def to_json(self) -> dict[str, Any]:
        return {
            "kinds_from": self.kinds_from,
            "intervals": [interval.to_json() for interval in self.intervals],
            "holding": self.holding.to_json(),
            "running": self.running.to_json(),
        }


@dataclass
class _Hold:
    node: str | None
    reasons: list[str]


@dataclass
class _Segment:
    start_ns: int | None  # None: from the start of the recording
    end_ns: int | None  # None: to its end
    hold: _Hold | None  # None: running
    counts: Counter[FrameKey]


class HoldSplitter:
    """Splits the frame counts of one pass at every start and end of a hold (mutable; `finish`
    gives the result)."""

    def __init__(self) -> None:
        self._segments: list[_Segment] = []
        self._since: int | None = None
        self._hold: _Hold | None = None

    def split(
        self, event: CellEvent, counts: Counter[FrameKey], tail: Iterable[FrameKey]
    ) -> Counter[FrameKey]:
        """The Counter to count the next frames in, after `event` (a hold or resume); `tail` are
        the frames already counted in `counts` at the event's instant, which belong after it."""
        if event.kind is EventKind.HOLD and self._hold is not None:
            self._hold.reasons.append(event.text)
            return counts
        if event.kind is EventKind.RESUME and self._hold is None:
            return counts
        fresh: Counter[FrameKey] = Counter(tail)
        counts -= fresh
        self._segments.append(_Segment(self._since, event.time_ns, self._hold, counts))
        self._since = event.time_ns
        self._hold = _Hold(event.node, [event.text]) if event.kind is EventKind.HOLD else None
        return fresh

    def finish(
        self, counts: Counter[FrameKey], start_ns: int, end_ns: int, kinds: FrameKinds | None
    ) -> tuple[HoldReport, Counter[FrameKey]]:
        """The report, given the last Counter and the recording's first and last log time; and
        every frame counted, by key."""
        segments = [*self._segments, _Segment(self._since, None, self._hold, counts)]
        total: Counter[FrameKey] = Counter()
        intervals: list[HoldInterval] = []
        held: list[tuple[int, dict[str, int]]] = []
        running: list[tuple[int, dict[str, int]]] = []
        for segment in segments:
            total.update(segment.counts)
            begin = start_ns if segment.start_ns is None else segment.start_ns
            end = end_ns if segment.end_ns is None else segment.end_ns
            span, frames = max(0, end - begin), _by_kind(segment.counts, kinds)
            hold = segment.hold
            if hold is None:
                running.append((span, frames))
                continue
            held.append((span, frames))
            intervals.append(HoldInterval(
                (begin - start_ns) / NS_PER_S, (end - start_ns) / NS_PER_S, hold.node,
                tuple(hold.reasons), segment.end_ns is not None, FrameRates(span / NS_PER_S, frames),
            ))
        report = HoldReport(tuple(intervals), _together(held), _together(running),
                            None if kinds is None else kinds.source)
        return report, total


def _by_kind(counts: Counter[FrameKey], kinds: FrameKinds | None) -> dict[str, int]:
    out = dict.fromkeys(FRAME_KINDS, 0)
    for key, n in counts.items():
        if n > 0:
            out[OTHER if kinds is None else kinds.of(key)] += n
    return out


def _together(parts: list[tuple[int, dict[str, int]]]) -> FrameRates:
    """Stretches of time (ns, frames by kind) as one."""
    frames = dict.fromkeys(FRAME_KINDS, 0)
    for _, counts in parts:
        for kind, n in counts.items():
            frames[kind] += n
    return FrameRates(sum(span for span, _ in parts) / NS_PER_S, frames)
