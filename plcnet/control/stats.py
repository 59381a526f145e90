"""Scan timing statistics per node: lateness percentiles, overruns, skipped deadlines.

Lateness is how much later than its absolute deadline a scan started; an overrun is a scan whose
own execution took longer than the cycle. Both are what a PLC engineer reads off a cycle-time
monitor. A scan's timing (`ScanTiming`) is taken when it starts: its lateness, the deadlines its
task skipped since the scan before, and whether the scan before overran (known only when that one
ended, so it is counted here). Whatever a node sends (the heartbeat's `Lateness` and `Overruns`,
a watchdog fault) then follows from its scans' timings, which a recording keeps and a replay
gives back. Lateness samples are kept in a ring of the last `window` scans: one float64 array, filled
when the node is made, so a daemon that runs for weeks has the same size from its first scan (a
ring of Python floats would cost four times as much and grow until the ring is full).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np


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


def percentiles(values: Iterable[float], fractions: Sequence[float]) -> tuple[float, ...]:
    """Nearest-rank percentiles (numpy's "nearest": a value that occurred), 0.0 for no values."""
    data = values if isinstance(values, np.ndarray) else np.fromiter(values, dtype=float)
    if not data.size:
        return tuple(0.0 for _ in fractions)
    return tuple(float(v) for v in np.percentile(data, [100 * f for f in fractions], method="nearest"))


@dataclass(frozen=True)
class ScanTiming:
    """When one scan ran, as its task measured it (or a replay gives it back from the record)."""

    lateness_s: float = 0.0  # how much later than its deadline it started
    skipped: int = 0  # deadlines the task missed since the scan before
    overrun: bool = False  # the scan before ran longer than the cycle


ON_TIME = ScanTiming()

WINDOW = 100_000  # scans the lateness percentiles are taken over (~17 min at a 10 ms cycle)


class ScanStats:
    """Accumulates one node's scan timings; the percentiles are over the last `window` scans."""

    def __init__(self, node: str, cycle_s: float, window: int = WINDOW) -> None:
        if window < 1:
            raise ValueError("window must be at least 1")
        self.node = node
        self.cycle_s = cycle_s
        self.scans = 0
        self.overruns = 0
        self.skipped = 0
        self.lateness_max_s = 0.0
        self.execution_max_s = 0.0
        # Written now (np.full touches every page), so the ring is resident before the first scan.
        self._lateness = np.full(window, 0.0)
        self._samples = 0  # lateness samples written to the ring, ever

    def begin(self, timing: ScanTiming) -> None:
        """A scan starts: its lateness, the deadlines skipped before it, the overrun before it."""
        self.scans += 1
        lateness_s = timing.lateness_s
        self._lateness[self._samples % self._lateness.size] = lateness_s
        self._samples += 1
        if lateness_s > self.lateness_max_s:
            self.lateness_max_s = lateness_s
        self.overruns += timing.overrun
        self.skipped += timing.skipped

    def executed(self, execution_s: float) -> bool:
        """A scan ended after `execution_s`; True when it overran (counted by the next `begin`)."""
        if execution_s > self.execution_max_s:
            self.execution_max_s = execution_s
        return execution_s > self.cycle_s

    def end(self, overran: bool) -> None:
        """No scan follows (the node stops): an overrun of the last scan is counted now."""
        self.overruns += overran

    def add(self, lateness_s: float, execution_s: float, skipped: int = 0) -> None:
        """One whole scan at once (its overrun counted at once)."""
        self.begin(ScanTiming(lateness_s, skipped))
        self.end(self.executed(execution_s))

    def recent_lateness(self) -> np.ndarray:
        """The lateness of the last `window` scans (in ring order, not time order: a view)."""
        return self._lateness[:min(self._samples, self._lateness.size)]

    def summary(self) -> ScanSummary:
        p50, p99 = percentiles(self.recent_lateness(), (0.50, 0.99))
        return ScanSummary(
            node=self.node,
            cycle_s=self.cycle_s,
            scans=self.scans,
            lateness_p50_s=p50,
            lateness_p99_s=p99,
            lateness_max_s=self.lateness_max_s,
            overruns=self.overruns,
            skipped=self.skipped,
            execution_max_s=self.execution_max_s,
        )
