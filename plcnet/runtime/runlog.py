"""An in-memory record of a run, for tests and for the summary at the end."""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field
from typing import Any

import can

from plcnet.control.stats import ScanSummary
from plcnet.net.engine import Firing


@dataclass(frozen=True)
class FiringRecord:
    time: float
    node: str
    transition: str
    gid: str | None
    marking: frozenset[str]


@dataclass(frozen=True)
class EventRecord:
    time: float
    kind: str
    node: str
    text: str
    fields: tuple[tuple[str, Any], ...] = ()


@dataclass
class RunLog:
    """Keeps firings and events; counts frames and rejections (frames are not kept)."""

    keep_frames: bool = False
    firings: list[FiringRecord] = field(default_factory=list)
    events: list[EventRecord] = field(default_factory=list)
    frames: list[tuple[float, str, can.Message]] = field(default_factory=list)
    rejections: Counter[tuple[str, str]] = field(default_factory=Counter)  # (node, reason)
    frame_count: int = 0
    scan_summaries: dict[str, ScanSummary] = field(default_factory=dict)

    def firing(self, time: float, node: str, firing: Firing, gid: str | None) -> None:
        self.firings.append(FiringRecord(time, node, firing.transition, gid, firing.marking))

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

    def inputs(self, time: float, node: str, messages: list[can.Message]) -> None:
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
