"""A controller stepped from outside: its own clock and bus, no scan or heartbeat task.

A replay re-executes a recording scan by scan at the recorded times, and a test drives a controller
frame by frame; both need its scan, its heartbeat and the operator's reset when they say, at the
time they say, with the frames they choose as its input image. `SteppedController` is that: the
controller built by `build_controller` on a `StepBus` (what it receives is what was delivered) and
a `StepClock` (set to each step's time), started without tasks. Timers on its scheduler, if a
controller sets any (none does now), run when `advance` lets time pass.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable, Iterable, Mapping
from typing import Any

import can
from cantools.database.can import Database

from plcnet.clock import Scheduler, SimClock
from plcnet.control.build import build_controller, controller_port
from plcnet.control.machine import DEFAULT_RETRY_S
from plcnet.control.node import ControllerNode
from plcnet.control.observer import Observer
from plcnet.control.plan import CellPlan
from plcnet.control.snapshot import ControllerSnapshot
from plcnet.control.stats import ON_TIME, ScanTiming
from plcnet.fieldbus.bus import take_queued
from plcnet.fieldbus.e2e import NODE_COUNTER_GAP
from plcnet.fieldbus.secoc import Authenticator


class StepClock(SimClock):
    """Simulated time that its driver sets, forwards or back (a recorded time snapped to a grid
    may lie a hair before the last timer's); between settings it runs as a `SimClock`."""

    def set(self, when: float) -> None:
        self._now = when


class StepBus(can.BusABC):
    """A bus whose `recv` drains what was delivered to it and whose `send` only counts."""

    def __init__(self) -> None:
        super().__init__(channel="step")
        self._queue: deque[can.Message] = deque()
        self.sent = 0

    def deliver(self, messages: Iterable[can.Message]) -> None:
        self._queue.extend(messages)

    def drain(self, limit: int | None = None) -> list[can.Message]:
        """What `recv(0)` would return one call at a time, at once (`BusPort.receive` uses it;
        it sets no filters on a bus without them, so python-can's would pass every frame)."""
        return take_queued(self._queue, limit)

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        return (self._queue.popleft() if self._queue else None), False

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self.sent += 1


class _Discard:
    """A retained state's sink that keeps nothing: a replay retains as the run did, to nowhere."""

    problem: str | None = None

    def write(self, state: Mapping[str, Any] | None, then: Callable[[], None] | None = None) -> None:
        if then is not None:
            then()

    def flush(self) -> None:
        pass


class SteppedController:
    """Controller `name` of the plan, started at `origin`, driven step by step.

    What it sends and fires goes to `observer`, with the step's time; frames it sends go nowhere
    else (`bus.sent` counts them).
    """

    def __init__(
        self,
        plan: CellPlan,
        name: str,
        database: Database,
        observer: Observer | None = None,
        *,
        origin: float = 0.0,
        retry_s: float = DEFAULT_RETRY_S,
        counter_gap: int = NODE_COUNTER_GAP,
        retained: Mapping[str, Any] | None = None,
        retaining: bool = False,
        filtered: bool = True,
        authenticator: Authenticator | None = None,
    ) -> None:
        """`retained`: the state the controller continues from (a restarted run's); `retaining`:
        it retains its state as the run did (into nothing), so it begins by rejoining too;
        `filtered`: its port receives only what it reads, as the run's did (see `build_controller`)."""
        self.name = name
        self.clock = StepClock(origin)
        self.scheduler = Scheduler(self.clock)
        self.bus = StepBus()
        port = controller_port(database, name, self.bus, counter_gap)
        # A secured run's (`plcnet.runtime.replay_secoc`), its FD frames switching rate as the cell's did.
        try:
            port.endpoint.secure(authenticator, plan.cell.bus.data_bitrate is not None)
            self.node: ControllerNode = build_controller(plan, name, port, self.scheduler, observer,
                                                         retry_s=retry_s, filtered=filtered)
            if retained is not None:
                self.node.restore(retained)  # a malformed state raises: the caller says where
            if retaining:
                self.node.retain = _Discard()
            self.node.start(at=origin, scheduled=False)
        except BaseException:
            port.close()  # nobody else holds it: no bus left open behind the error
            raise

    @property
    def cycle_s(self) -> float:
        return self.node.me.cycle_s

    @property
    def heartbeat_s(self) -> float:
        return self.node.heartbeat_s

    def now(self) -> float:
        return self.clock.now()

    def deliver(self, messages: Iterable[can.Message]) -> None:
        """Frames for the next scan's input image (raw: the controller's endpoint checks them)."""
        self.bus.deliver(messages)

    def scan(
        self, at: float, messages: Iterable[can.Message] = (), *, reset: bool = False,
        timing: ScanTiming = ON_TIME,
    ) -> bool:
        """One scan at time `at` over what was delivered and `messages`; `reset`: the operator's
        reset reached the controller just before it; `timing`: how late it started (the run's,
        so its heartbeats and watchdog are the run's). True when the scan did something."""
        self.clock.set(at)
        if reset:
            self.node.request_reset()
        self.bus.deliver(messages)
        return self.node.run_scan(timing)

    def crash(self, at: float) -> None:
        """The controller falls silent at time `at` (as `ControllerNode.crash`)."""
        self.clock.set(at)
        self.node.crash()

    def resume(self, at: float) -> None:
        """It runs again at time `at`, dropping what was delivered meanwhile (`ControllerNode.resume`)."""
        self.clock.set(at)
        self.node.resume()

    def drop_stale(self, at: float) -> None:
        """What was delivered is dropped unread at time `at`, as a controller that starts drops
        what queued while it was being built (`ControllerNode.drop_stale`)."""
        self.clock.set(at)
        self.node.drop_stale(at)

    def heartbeat(self, at: float) -> None:
        """The heartbeat the periodic task would send at time `at`."""
        self.clock.set(at)
        self.node.run_heartbeat()

    def advance(self, until: float) -> None:
        """Let time pass to `until`: the controller's own timers due by then run."""
        self.scheduler.run(until=until)

    def snapshot(self) -> ControllerSnapshot:
        return self.node.snapshot()

    def close(self) -> None:
        self.node.port.close()
