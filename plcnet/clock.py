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
import math
import time
from collections.abc import Callable
from functools import partial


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


class WallStamps:
    """Wall-clock timestamps (`time.time()`, a kernel's receive time) moved onto a run's clock.

    The offset between the two clocks is measured with a clock read bracketed by two wall-clock
    reads; the narrowest bracket of a few tries wins, so a thread switch in between does not skew
    it. A bracket wider than `TIGHT_S` (a loaded machine, slow system calls) is measured again
    after `RETRY_S`, and a new measurement replaces the kept one only where it is the surer of the
    two: the kept one's uncertainty grows by the most a disciplined wall clock slews (`SLEW`, NTP's
    500 ppm) per second since it was taken. Measured again every `RECALIBRATE_S` in any case.
    """

    RECALIBRATE_S = 1.0
    RETRY_S = 0.05
    TIGHT_S = 0.0005
    TRIES = 12
    SLEW = 500e-6

    def __init__(self, clock: Callable[[], float], wall: Callable[[], float] = time.time) -> None:
        self.clock = clock
        self.wall = wall
        self._offset = 0.0
        self._width = math.inf  # the kept measurement's bracket
        self._measured_at = -math.inf  # when the kept measurement was taken (run clock)
        self._checked_at = -math.inf  # when a measurement was last tried

    def to_run(self, wall: float) -> float:
        since = self.clock() - self._checked_at
        if since > self.RECALIBRATE_S or (self._width > self.TIGHT_S and since > self.RETRY_S):
            self._measure()
        return wall + self._offset

    @property
    def uncertainty_s(self) -> float:
        """How far the kept offset may be off now: half its bracket, plus the slew since."""
        return self._width / 2 + self.SLEW * max(0.0, self.clock() - self._measured_at)

    def _measure(self) -> None:
        width, offset, at = math.inf, 0.0, 0.0
        for _ in range(self.TRIES):
            before = self.wall()
            run = self.clock()
            after = self.wall()
            if after - before < width:
                width, offset, at = after - before, run - (before + after) / 2, run
                if width <= self.TIGHT_S:
                    break
        self._checked_at = at
        kept = self._width / 2 + self.SLEW * max(0.0, at - self._measured_at)
        if width / 2 <= kept:
            self._offset, self._width, self._measured_at = offset, width, at


class Task:
    """A scheduled callback; periodic when `period` is set. `cancel()` stops it.

    A plain slotted class rather than a dataclass: the simulated wire and the event-driven scans
    make one for nearly every event, and its construction is on that path.
    """

    __slots__ = ("callback", "cancelled", "index", "last_lateness", "name", "origin", "period", "rank",
                 "runs", "settles", "skipped")

    def __init__(
        self,
        callback: Callable[[], None],
        period: float | None = None,
        name: str = "",
        origin: float = 0.0,
        rank: int = 0,  # order among the tasks due at one instant (0: one-shot timers, first)
        index: int = 0,  # which deadline (origin + index·period) is next, for periodic tasks
    ) -> None:
        self.callback = callback
        self.period = period
        self.name = name
        self.origin = origin
        self.rank = rank
        self.index = index
        self.runs = 0
        self.skipped = 0  # deadlines missed entirely because a run overran (real clock only)
        self.cancelled = False
        self.last_lateness = 0.0
        # Whether its run can change what `Scheduler.run`'s stop condition looks at (False: a
        # simulated wire moving frames, which only queues work for others; stop is not asked then).
        self.settles = True

    def __repr__(self) -> str:
        return f"Task({self.name or self.callback!r}, period={self.period}, origin={self.origin})"

    def cancel(self) -> None:
        self.cancelled = True


class Scheduler:
    """Runs callbacks at absolute deadlines, in (deadline, scheduling order) order.

    Tasks due at the same instant run one-shot timers first, then periodic and cyclic tasks in
    the order they were created (a PLC's fixed task order), then by scheduling order; this makes
    simulated runs deterministic, and the same whether a cyclic task ran every cycle or on demand.
    A callback may schedule or cancel tasks. `lateness` of a task run is how much later than its
    deadline it started (always 0 on the simulated clock).
    """

    def __init__(self, clock: Clock) -> None:
        self.clock = clock
        # Entries (due time, rank, sequence number, task), ordered as tuples (in C): the unique
        # sequence number comes before the task, so a task is never compared.
        self._heap: list[tuple[float, int, int, Task]] = []
        self._seq = itertools.count()
        self._ranks = itertools.count(1)
        self._stopped = False
        self.running_rank = 0  # the rank of the task whose callback is running

    def now(self) -> float:
        return self.clock.now()

    def new_rank(self) -> int:
        return next(self._ranks)

    def at(self, when: float, callback: Callable[[], None], name: str = "", rank: int = 0) -> Task:
        task = Task(callback, None, name, when, rank)
        heapq.heappush(self._heap, (when, rank, next(self._seq), task))
        return task

    def again(self, task: Task, when: float) -> None:
        """Run a one-shot task (one that has run or is not queued) once more at `when`: for an
        event that recurs at irregular times, such as a simulated wire's frame ends, without a
        new task each time."""
        task.cancelled = False
        heapq.heappush(self._heap, (when, task.rank, next(self._seq), task))

    def after(self, delay: float, callback: Callable[[], None], name: str = "") -> Task:
        return self.at(self.now() + max(0.0, delay), callback, name)

    def every(
        self,
        period: float,
        callback: Callable[[], None],
        name: str = "",
        start: float | None = None,
        rank: int | None = None,
        index: int = 0,
    ) -> Task:
        """Run `callback` at start + k·period for k = index, index + 1, ... (absolute deadlines;
        `index` > 0 continues a grid that began earlier, e.g. a restored device's)."""
        if period <= 0:
            raise ValueError("period must be positive")
        origin = self.now() if start is None else start
        task = Task(callback, period, name, origin, self.new_rank() if rank is None else rank, index)
        heapq.heappush(self._heap, (origin + index * period if index else origin, task.rank,
                                    next(self._seq), task))
        return task

    def cyclic(
        self,
        period: float,
        callback: Callable[[], bool],
        name: str = "",
        start: float | None = None,
        on_demand: bool | None = None,
        index: int = 0,
    ) -> CyclicTask:
        """A cyclic task (see `CyclicTask`); on demand by default on the simulated clock; `index`:
        its first run at the earliest at start + index·period (a grid that began earlier)."""
        demand = (not self.clock.realtime) if on_demand is None else on_demand
        return CyclicTask(self, period, callback, name, start, demand, index)

    def stop(self) -> None:
        """Make `run` return after the callback that is running now."""
        self._stopped = True

    @property
    def next_due(self) -> float | None:
        heap = self._heap
        while heap and heap[0][3].cancelled:
            heapq.heappop(heap)
        return heap[0][0] if heap else None

    def run(self, until: float | None = None, stop: Callable[[], bool] | None = None) -> None:
        """Run tasks until time `until`, until `stop()` is true, or until `stop()` is called."""
        self._stopped = False
        kind = type(self.clock)
        if kind.now is SimClock.now and kind.sleep_until is SimClock.sleep_until:  # its time in `_now`
            self._run_simulated(until, stop)
            return
        while not self._stopped:
            due = self.next_due
            if due is None or (until is not None and due > until):
                if until is not None:
                    self.clock.sleep_until(until)
                return
            _due, rank, _seq, task = heapq.heappop(self._heap)
            self.clock.sleep_until(due)
            task.last_lateness = max(0.0, self.clock.now() - due)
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
                heapq.heappush(self._heap, (next_due, rank, next(self._seq), task))
            if self._dispatch(task, rank, stop):
                return

    def _run_simulated(self, until: float | None, stop: Callable[[], bool] | None) -> None:
        """`run` on the simulated clock: time jumps to each deadline, no task is ever late (the
        loop of `run` with what cannot happen here left out: it runs once per event)."""
        heap, clock, seq = self._heap, self.clock, self._seq
        pop, push = heapq.heappop, heapq.heappush
        while not self._stopped:
            while heap and heap[0][3].cancelled:
                pop(heap)
            if not heap or (until is not None and heap[0][0] > until):
                if until is not None:
                    clock.sleep_until(until)
                return
            due, rank, _seq, task = pop(heap)
            if due > clock._now:
                clock._now = due
            task.last_lateness = 0.0
            task.runs += 1
            if task.period is not None:
                task.index += 1
                push(heap, (task.origin + task.index * task.period, rank, next(seq), task))
            if self._dispatch(task, rank, stop):
                return

    def _dispatch(self, task: Task, rank: int, stop: Callable[[], bool] | None) -> bool:
        """Run the task's callback as the running task of `rank`; whether `stop()` says to return."""
        self.running_rank = rank
        try:
            task.callback()
        finally:
            self.running_rank = 0
        return stop is not None and task.settles and stop()


class CyclicTask:
    """A cyclic task on the grid start + k·period that can run only when there is work.

    On the real clock it runs every cycle, like a PLC task. On the simulated clock (`on_demand`)
    it runs at the next grid point after `wake()` (this one, if it has not run at it yet), and
    again at the following one while its callback returns True ("I did something, look again").
    A scan that would find nothing new changes nothing, so skipping it keeps the scan semantics
    and saves the work. Tasks of one instant run in the order they were created (see
    `Scheduler`), whether they were armed early or late, so skipping changes no order either.
    """

    def __init__(
        self,
        scheduler: Scheduler,
        period: float,
        callback: Callable[[], bool],
        name: str = "",
        start: float | None = None,
        on_demand: bool = False,
        index: int = 0,
    ) -> None:
        self.scheduler = scheduler
        self.period = period
        self.callback = callback
        self.name = name
        self.on_demand = on_demand
        self.origin = scheduler.now() if start is None else start
        self.rank = scheduler.new_rank()
        self._last_index = -1
        self._wanted: int | None = None  # the grid point it runs at next (None: idle)
        # Grid points with a run in the scheduler's queue: one that finds a later one wanted
        # passes it on, so a deadline moved later each scan costs no new entry each time.
        self._entries: dict[int, Task] = {}
        self._spare: list[Task] = []  # entries that have run, queued again for the next grid point
        self._periodic: Task | None = None
        if on_demand:
            self._arm(max(index, _ceil_index(scheduler.now() - self.origin, period)))
        else:
            self._periodic = scheduler.every(period, self._run_periodic, name, self.origin, rank=self.rank,
                                             index=index)

    @property
    def last_lateness(self) -> float:
        return self._periodic.last_lateness if self._periodic else 0.0

    @property
    def skipped(self) -> int:
        return self._periodic.skipped if self._periodic else 0

    @property
    def armed_index(self) -> int | None:
        """The grid point it runs at next on demand (None: idle until a wake-up)."""
        return self._wanted

    def wake(self) -> None:
        """Make sure the task runs at the next grid point where a fixed-cycle run would scan next.

        That is this instant only if, in the fixed task order, this task comes after the one that
        is running now; otherwise it already had its scan of this instant, and the next cycle's
        scan is the one that sees what just happened.
        """
        if not self.on_demand:
            return
        self._arm(self._first_index(self.scheduler.now()))

    def wake_at(self, when: float) -> None:
        """Make sure the task runs at the first grid point at or after `when` (a deadline: a
        check that may find something then with nothing new on the bus); now, if it is past."""
        if not self.on_demand:
            return
        self._arm(self._first_index(max(when, self.scheduler.now())))

    def _first_index(self, when: float) -> int:
        """The first grid point at or after `when` that a fixed-cycle run has still to reach.

        A grid point before the present (within float rounding of `when`) has had its run; at the
        present itself, so has this task if it comes first in the task order (see `Scheduler`).
        """
        index = max(self._last_index + 1, _ceil_index(when - self.origin, self.period))
        due, now = self.origin + index * self.period, self.scheduler.now()
        if due < now or (due == now and self.scheduler.running_rank >= self.rank):
            index += 1
        return index

    def _arm(self, index: int) -> None:
        """Run at grid point `index`, unless a run at or before it is armed already."""
        wanted = self._wanted
        if wanted is not None and wanted <= index:
            return
        self._wanted = index
        for entry in self._entries:
            if entry <= index:
                return
        self._enqueue(index)

    def _enqueue(self, index: int) -> None:
        when = self.origin + index * self.period
        if self._spare:
            run = self._spare.pop()
        else:
            run = Task(lambda: None, None, self.name, when, self.rank)
            run.callback = partial(self._run_armed, run)
        run.index = index  # the grid point it runs at (a one-shot task's index is free)
        self.scheduler.again(run, when)
        self._entries[index] = run

    def cancel(self) -> None:
        for task in (*self._entries.values(), self._periodic):
            if task is not None:
                task.cancel()
        self._entries.clear()
        self._wanted = None

    def _run_periodic(self) -> None:
        self.callback()

    def _run_armed(self, run: Task) -> None:
        index = run.index
        del self._entries[index]
        self._spare.append(run)  # off the queue now (a cancelled one is not reused: it may be on it)
        wanted = self._wanted
        if wanted is None:
            return
        if wanted > index:  # wanted later since this entry was queued: pass it on
            for entry in self._entries:
                if entry <= wanted:
                    return
            self._enqueue(wanted)
            return
        self._wanted = None
        self._last_index = index
        if self.callback():
            self.wake()


def _ceil_index(offset: float, period: float) -> int:
    """The first k with k·period >= offset, tolerant of float rounding."""
    k = int(offset // period)
    if offset - k * period > period * 1e-9:
        k += 1
    return max(0, k)
