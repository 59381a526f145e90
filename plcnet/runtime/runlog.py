"""An in-memory record of a run, for tests and for the summary at the end.

A run that lasts weeks must not keep every firing: with `keep` set, the log holds the most recent
`keep` firings (at least that many, at most a quarter more: old ones are dropped in batches), with
`keep_events` the most recent events likewise, and counts every one, so the summary and the counts
stay whole while the lists are what a test or an operator reads as recent history. The recording,
not this log, holds the whole run. `complete` says whether nothing was dropped; an oracle that
judges a whole run needs that.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field
from typing import Any, Generic, TypeVar

import can

from plcnet.control.stats import ON_TIME, ScanSummary, ScanTiming
from plcnet.net.engine import Firing

T = TypeVar("T")

@dataclass(frozen=True, slots=True)
class FiringRecord:
    time: float
    node: str
    transition: str
    gid: str | None
    marking: frozenset[str]


@dataclass(frozen=True, slots=True)
class EventRecord:
    time: float
    kind: str
    node: str
    text: str
    fields: tuple[tuple[str, Any], ...] = ()


class Recent(list[T], Generic[T]):
    """A list that keeps its last `keep` items (None: all), dropping the oldest in batches.

    It stays a list (slices, `len`, comparisons work as before) and counts what it dropped;
    `append` is the only way in that keeps the bound.
    """

    def __init__(self, keep: int | None = None) -> None:
        super().__init__()
        if keep is not None and keep < 1:
            raise ValueError("keep must be at least 1 (or None: keep all)")
        self.keep = keep
        self._limit = None if keep is None else keep + max(1, keep // 4)
        self.dropped = 0

    def append(self, item: T) -> None:
        super().append(item)
        if self._limit is not None and len(self) > self._limit:
            assert self.keep is not None
            excess = len(self) - self.keep
            del self[:excess]
            self.dropped += excess

    @property
    def total(self) -> int:
        """Items ever appended: those held and those dropped."""
        return len(self) + self.dropped


@dataclass
class RunLog:
    """Keeps firings (the last `keep`, None: all) and events (the last `keep_events`, None: all);
    counts frames and rejections.

    Frames are kept only with `keep_frames` (every one: for tests and benchmarks that count them).
    """

    keep_frames: bool = False
    keep: int | None = None
    keep_events: int | None = None
    firings: Recent[FiringRecord] = field(init=False)
    events: Recent[EventRecord] = field(init=False)
    frames: list[tuple[float, str, can.Message]] = field(default_factory=list)
    rejections: Counter[tuple[str, str]] = field(default_factory=Counter)  # (node, reason)
    frame_count: int = 0
    scan_summaries: dict[str, ScanSummary] = field(default_factory=dict)
    # One frozenset per marking reached, shared by every record of it (a net reaches few), found
    # by the firing's marking bits, so a firing's marking is decoded once per marking, not per firing.
    _markings: dict[tuple[int, tuple[str, ...]], frozenset[str]] = field(
        default_factory=dict, init=False, repr=False)

    def __post_init__(self) -> None:
        self.firings = Recent(self.keep)
        self.events = Recent(self.keep_events)

    @property
    def firing_count(self) -> int:
        """Firings of the run, every one (held or dropped)."""
        return self.firings.total

    @property
    def event_count(self) -> int:
        return self.events.total

    @property
    def complete(self) -> bool:
        """Whether the log still holds every firing and event of the run."""
        return not (self.firings.dropped or self.events.dropped)

    def firing(self, time: float, node: str, firing: Firing, gid: str | None) -> None:
        key = (firing.marking_bits, firing.place_names)
        marking = self._markings.get(key)
        if marking is None:
            marking = self._markings[key] = firing.marking
        self.firings.append(FiringRecord(time, node, firing.transition, gid, marking))

    def gate(self, time: float, node: str, signal: str, value: bool) -> None:
        pass

    def event(self, time: float, kind: str, node: str, text: str, **fields: Any) -> None:
        self.events.append(EventRecord(time, kind, node, text, tuple(sorted(fields.items()))))

    def frame(self, time: float, node: str, direction: str, msg: can.Message) -> None:
        self.frame_count += 1
        if self.keep_frames:
            self.frames.append((time, node, msg))

    def rejected(self, time: float, node: str, msg: can.Message, reason: str, detail: str) -> None:
        self.rejections[(node, reason)] += 1

    def inputs(self, time: float, node: str, messages: list[can.Message], *,
               timing: ScanTiming = ON_TIME, stale: bool = False) -> None:
        pass

    def scan_stats(self, time: float, summary: ScanSummary) -> None:
        self.scan_summaries[summary.node] = summary

    # -- questions tests ask -----------------------------------------------------------------

    def firings_of(self, node: str) -> list[FiringRecord]:
        return [f for f in self.firings if f.node == node]

    def global_firings(self) -> dict[str, list[FiringRecord]]:
        """gid -> the part firings of it, in order."""
        result: dict[str, list[FiringRecord]] = {}
        for record in self.firings:
            if record.gid is not None:
                result.setdefault(record.gid, []).append(record)
        return result

    def events_of(self, kind: str) -> list[EventRecord]:
        return [e for e in self.events if e.kind == kind]
