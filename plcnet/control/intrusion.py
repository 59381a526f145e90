"""Intrusion detection: a burst of secured frames of one identifier refused holds the cell.

Why: a frame that fails its MAC or freshness is rejected and never acted on, so one of them
harms nothing; many from one identifier in a short time are someone trying every value (or
playing an old recording back) on the cell's bus, which an operator must see and clear before the
machines move on. The watch sees the rejections a controller puts on record (it is one of the
controller's observers), so a replay re-executes the same fault at the same frame.
"""

from __future__ import annotations

from collections import deque
from typing import Protocol

import can

from plcnet.control.observer import NullObserver
from plcnet.fieldbus import FaultCode

BURST = 3  # refused secured frames of one identifier ...
WINDOW_S = 1.0  # ... within this long are an intrusion
SECURITY_REASONS = frozenset({"bad_mac", "stale"})


class Faulting(Protocol):
    def fault(self, code: str, text: str, **fields: str) -> None: ...


class IntrusionWatch(NullObserver):
    """Counts the secured frames a controller refused, per identifier; a burst is a fault."""

    def __init__(self, node: Faulting | None = None, burst: int = BURST, window_s: float = WINDOW_S) -> None:
        self.node = node
        self.burst = burst
        self.window_s = window_s
        self._refused: dict[int, deque[float]] = {}
        self.intrusions: list[int] = []  # identifiers found in a burst, in order

    def rejected(self, time: float, node: str, msg: can.Message, reason: str, detail: str) -> None:
        if reason not in SECURITY_REASONS:
            return
        frame_id = msg.arbitration_id
        times = self._refused.setdefault(frame_id, deque())
        times.append(time)
        while times and time - times[0] > self.window_s:
            times.popleft()
        if len(times) >= self.burst and self.node is not None:
            count = len(times)
            self.intrusions.append(frame_id)
            times.clear()  # the next burst, after an operator's reset, is another intrusion
            self.node.fault(
                FaultCode.INTRUSION,
                f"intrusion: {count} frames of 0x{frame_id:03X} refused ({reason}) within "
                f"{self.window_s:g} s",
                frame_id=f"0x{frame_id:03X}", reason=reason,
            )
