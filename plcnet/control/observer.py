"""What controllers tell the outside world (the recorder, a live status line, tests).

Control never imports the trace layer: the runtime hands controllers an observer, and the
default one discards everything.
"""

from __future__ import annotations

from typing import Any, Protocol

import can

from plcnet.control.stats import ON_TIME, ScanSummary, ScanTiming
from plcnet.net.engine import Firing


class Observer(Protocol):
    """`inputs` gives every frame a controller's scan read (its input image, raw), so a replay
    can feed a controller exactly what it saw, scan by scan, with the scan's `timing` where it
    matters; `stale`: not a scan, what a resumed controller dropped unread."""

    def firing(self, time: float, node: str, firing: Firing, gid: str | None) -> None: ...

    def gate(self, time: float, node: str, signal: str, value: bool) -> None: ...

    def event(self, time: float, kind: str, node: str, text: str, **fields: Any) -> None: ...

    def frame(self, time: float, node: str, direction: str, msg: can.Message) -> None: ...

    def rejected(self, time: float, node: str, msg: can.Message, reason: str, detail: str) -> None: ...

    def inputs(self, time: float, node: str, messages: list[can.Message], *,
               timing: ScanTiming = ON_TIME, stale: bool = False) -> None: ...

    def scan_stats(self, time: float, summary: ScanSummary) -> None: ...


class NullObserver:
    """Discards everything."""

    def firing(self, time: float, node: str, firing: Firing, gid: str | None) -> None:
        pass

    def gate(self, time: float, node: str, signal: str, value: bool) -> None:
        pass

    def event(self, time: float, kind: str, node: str, text: str, **fields: Any) -> None:
        pass

    def frame(self, time: float, node: str, direction: str, msg: can.Message) -> None:
        pass

    def rejected(self, time: float, node: str, msg: can.Message, reason: str, detail: str) -> None:
        pass

    def inputs(self, time: float, node: str, messages: list[can.Message], *,
               timing: ScanTiming = ON_TIME, stale: bool = False) -> None:
        pass

    def scan_stats(self, time: float, summary: ScanSummary) -> None:
        pass


class FanOut:
    """Passes every call to each of `observers` (a list that may change while running)."""

    def __init__(self, *observers: Observer) -> None:
        self.observers: list[Observer] = list(observers)

    def firing(self, time: float, node: str, firing: Firing, gid: str | None) -> None:
        for o in self.observers:
            o.firing(time, node, firing, gid)

    def gate(self, time: float, node: str, signal: str, value: bool) -> None:
        for o in self.observers:
            o.gate(time, node, signal, value)

    def event(self, time: float, kind: str, node: str, text: str, **fields: Any) -> None:
        for o in self.observers:
            o.event(time, kind, node, text, **fields)

    def frame(self, time: float, node: str, direction: str, msg: can.Message) -> None:
        for o in self.observers:
            o.frame(time, node, direction, msg)

    def rejected(self, time: float, node: str, msg: can.Message, reason: str, detail: str) -> None:
        for o in self.observers:
            o.rejected(time, node, msg, reason, detail)

    def inputs(self, time: float, node: str, messages: list[can.Message], *,
               timing: ScanTiming = ON_TIME, stale: bool = False) -> None:
        for o in self.observers:
            o.inputs(time, node, messages, timing=timing, stale=stale)

    def scan_stats(self, time: float, summary: ScanSummary) -> None:
        for o in self.observers:
            o.scan_stats(time, summary)
