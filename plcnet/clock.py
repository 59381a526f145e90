"""Time for PLC scans and firmware: one scheduler, two clocks (real and simulated).

Controllers and emulated devices never call `time` themselves: they schedule callbacks on a
`Scheduler`. With a `RealClock` the scheduler sleeps until each absolute deadline (no drift: the
k-th run of a periodic task is due at start + k·period, whatever the previous run cost). With a
`SimClock` it jumps straight to the next deadline, so a cell runs deterministically and as fast as
the CPU allows. The same node code runs on both.
"""

from __future__ import annotations

import heapq
import itertools
import time
from collections.abc import Callable
from dataclasses import dataclass, field


class SimClock:
    """Discrete-event time: `sleep_until` just moves the clock."""

    realtime = False

    def __init__(self, start: float = 0.0) -> None:
        self._now = start

    def now(self) -> float:
        return self._now

    def sleep_until(self, when: float) -> None:
        if when > self._now:
            self._now = when


class RealClock:
    """Monotonic wall time; `sleep_until` sleeps to an absolute deadline."""

    realtime = True

    def __init__(self) -> None:
        self._origin = time.monotonic()

    def now(self) -> float:
        return time.monotonic() - self._origin

    def sleep_until(self, when: float) -> None:
        delay = when - self.now()
        if delay > 0:
            time.sleep(delay)


Clock = SimClock | RealClock


@dataclass(order=True)
class _Entry:
    due: float
    seq: int
    task: Task = field(compare=False)


@dataclass
class Task:
    """A scheduled callback; periodic when `period` is set. `cancel()` stops it."""

    callback: Callable[[], None]
    period: float | None = None
    name: str = ""
    origin: float = 0.0
    runs: int = 0
    index: int = 0  # which deadline (origin + index·period) is next, for periodic tasks
    skipped: int = 0  # deadlines missed entirely because a run overran (real clock only)
    cancelled: bool = False
    last_lateness: float = 0.0

    def cancel(self) -> None:
        self.cancelled = True


class Scheduler:
    """Runs callbacks at absolute deadlines, in (deadline, scheduling order) order.

    Ties run in the order they were scheduled, which makes simulated runs deterministic.
    A callback may schedule or cancel tasks. `lateness` of a task run is how much later than its
    deadline it started (always 0 on the simulated clock).
    """

    def __init__(self, clock: Clock) -> None:
        self.clock = clock
        self._heap: list[_Entry] = []
        self._seq = itertools.count()
        self._stopped = False

    def now(self) -> float:
        return self.clock.now()

    def at(self, when: float, callback: Callable[[], None], name: str = "") -> Task:
        task = Task(callback, None, name, when)
        heapq.heappush(self._heap, _Entry(when, next(self._seq), task))
        return task

    def after(self, delay: float, callback: Callable[[], None], name: str = "") -> Task:
        return self.at(self.now() + max(0.0, delay), callback, name)

    def every(
        self, period: float, callback: Callable[[], None], name: str = "", start: float | None = None
    ) -> Task:
        """Run `callback` at start + k·period for k = 0, 1, 2, ... (absolute deadlines)."""
        if period <= 0:
            raise ValueError("period must be positive")
        origin = self.now() if start is None else start
        task = Task(callback, period, name, origin)
        heapq.heappush(self._heap, _Entry(origin, next(self._seq), task))
        return task

    def stop(self) -> None:
        """Make `run` return after the callback that is running now."""
        self._stopped = True

    @property
    def next_due(self) -> float | None:
        while self._heap and self._heap[0].task.cancelled:
            heapq.heappop(self._heap)
        return self._heap[0].due if self._heap else None

    def run(self, until: float | None = None, stop: Callable[[], bool] | None = None) -> None:
        """Run tasks until time `until`, until `stop()` is true, or until `stop()` is called."""
        self._stopped = False
        while not self._stopped:
            due = self.next_due
            if due is None or (until is not None and due > until):
                if until is not None:
                    self.clock.sleep_until(until)
                return
            entry = heapq.heappop(self._heap)
            self.clock.sleep_until(entry.due)
            task = entry.task
            task.last_lateness = max(0.0, self.clock.now() - entry.due)
            task.runs += 1
            if task.period is not None:
                # The next deadline is absolute; a run that overran skips the deadlines it missed.
                task.index += 1
                next_due = task.origin + task.index * task.period
                now = self.clock.now()
                if next_due <= now and self.clock.realtime:
                    index = int((now - task.origin) // task.period) + 1
                    task.skipped += index - task.index
                    task.index = index
                    next_due = task.origin + index * task.period
                heapq.heappush(self._heap, _Entry(next_due, next(self._seq), task))
            task.callback()
            if stop is not None and stop():
                return
