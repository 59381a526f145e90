"""Scan timing statistics per node: lateness percentiles, overruns, skipped deadlines.

Lateness is how much later than its absolute deadline a scan started; an overrun is a scan whose
own execution took longer than the cycle. Both are what a PLC engineer reads off a cycle-time
monitor. Samples are kept in a bounded ring so a daemon that runs for weeks stays small.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass


@dataclass(frozen=True)
class ScanSummary:
    node: str
    cycle_s: float
    scans: int
    lateness_p50_s: float
    lateness_p99_s: float
    lateness_max_s: float
    overruns: int
    skipped: int
    execution_max_s: float

    def to_json(self) -> dict[str, float | int | str]:
        return {
            "node": self.node,
            "cycle_ms": self.cycle_s * 1e3,
            "scans": self.scans,
            "lateness_p50_ms": self.lateness_p50_s * 1e3,
            "lateness_p99_ms": self.lateness_p99_s * 1e3,
            "lateness_max_ms": self.lateness_max_s * 1e3,
            "overruns": self.overruns,
            "skipped": self.skipped,
            "execution_max_ms": self.execution_max_s * 1e3,
        }


def percentile(sorted_values: list[float], fraction: float) -> float:
    """Nearest-rank percentile of an already sorted list (0.0 for an empty one)."""
    if not sorted_values:
        return 0.0
    rank = min(len(sorted_values) - 1, max(0, round(fraction * (len(sorted_values) - 1))))
    return sorted_values[rank]


class ScanStats:
    """Accumulates one node's scan timings."""

    def __init__(self, node: str, cycle_s: float, window: int = 100_000) -> None:
        self.node = node
        self.cycle_s = cycle_s
        self.scans = 0
        self.overruns = 0
        self.skipped = 0
        self.lateness_max_s = 0.0
        self.execution_max_s = 0.0
        self._lateness: deque[float] = deque(maxlen=window)

    def add(self, lateness_s: float, execution_s: float, skipped: int = 0) -> None:
        self.scans += 1
        self._lateness.append(lateness_s)
        self.lateness_max_s = max(self.lateness_max_s, lateness_s)
        self.execution_max_s = max(self.execution_max_s, execution_s)
        if execution_s > self.cycle_s:
            self.overruns += 1
        self.skipped = skipped

    def summary(self) -> ScanSummary:
        ordered = sorted(self._lateness)
        return ScanSummary(
            node=self.node,
            cycle_s=self.cycle_s,
            scans=self.scans,
            lateness_p50_s=percentile(ordered, 0.50),
            lateness_p99_s=percentile(ordered, 0.99),
            lateness_max_s=self.lateness_max_s,
            overruns=self.overruns,
            skipped=self.skipped,
            execution_max_s=self.execution_max_s,
        )
