"""A controller as a PLC: a fixed-cycle scan on the scheduler, heartbeats, health, statistics.

Each scan reads the input image (every frame that arrived since the last scan, decoded and
checked, then frozen), evaluates, and writes the output image (commands, reports, fires). The scan
is due at start + k·cycle (absolute deadlines, `plcnet.clock`); how late it started and how long
it ran are measured, and a scan later than the watchdog limit is a fault of the node (the cell
holds).

Whatever a controller cannot do mid-run (a frame it cannot encode or send, an exception in a scan
or a heartbeat) is a fault of the node with code `internal`, not an exception out of the run: the
cell holds, the node keeps answering with heartbeats, and the exception with its traceback goes on
record in the fault event. A failure while the node is already in fault (the Fault frame itself
cannot be sent, the same scan failing again) is recorded once, never as a new fault.

Retained state (IEC 61131-3 RETAIN, `plcnet.control.retain`): with a `retain` sink, each scan
that changed what the controller must remember writes it before the scan's outputs leave (the
output image is written at the end of the scan), so a process killed at any moment restarts
from a state that covers every frame it sent. `restore` continues from such a state; the
heartbeat then says how often the node started from one (`Starts`) and whether its protocol
memory is still the initial one (`Fresh`), so the coordinator can resynchronise with it.

Stepping from outside: `start(scheduled=False)` starts a node without its scan and heartbeat
tasks, and whoever drives it (a replay, a test: `plcnet.control.stepping`) calls `run_scan`,
`run_heartbeat` and `request_reset` at the times it chooses; `snapshot()` reads what the node is.
The scheduled tasks call the very same methods.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping
from functools import partial
from typing import Any

import can

from plcnet.clock import CyclicTask, Scheduler, Task
from plcnet.control.conformance import Conformance
from plcnet.control.failure import detail, encode_problem, exception_text
from plcnet.control.observer import NullObserver, Observer
from plcnet.control.plan import CellPlan, ControllerPlan
from plcnet.control.retain import RetainSink
from plcnet.control.snapshot import ControllerCounts, ControllerSnapshot
from plcnet.control.stats import ON_TIME, ScanStats, ScanTiming
from plcnet.errors import InputError
from plcnet.fieldbus import BusPort, FaultCode, Frame, Function, NodeState, Rejected, bus_node, message_name
from plcnet.fieldbus.wire import Wire
from plcnet.net.engine import Engine, Firing

__all__ = ["ControllerNode", "NodeState"]  # NodeState: the heartbeat's words, `plcnet.fieldbus`'s


# A scan later than this many cycles, and at least WATCHDOG_MIN_S, trips the watchdog. The floor
# keeps a 1 ms node from tripping on a garbage-collector pause of a loaded host.
DEFAULT_WATCHDOG_CYCLES = 50
WATCHDOG_MIN_S = 0.25
# Distinct failures of a node already in fault that are still put on record (no event storm).
MAX_FAILURES_ON_RECORD = 16
STARTS_MODULO = 16  # the heartbeat's Starts signal: starts from a retained state, mod 16


class ControllerNode:
    """What every controller has: a port, an engine on its net, a scan task and a heartbeat."""

    def __init__(
        self,
        plan: CellPlan,
        me: ControllerPlan,
        port: BusPort,
        scheduler: Scheduler,
        observer: Observer | None = None,
        watchdog_s: float | None = None,
    ) -> None:
        self.plan = plan
        self.me = me
        self.name = me.name
        self.port = port
        self.scheduler = scheduler
        self.observer: Observer = observer or NullObserver()
        self.engine = Engine(me.net)
        self.conformance = Conformance(me.net)
        self.stats = ScanStats(self.name, me.cycle_s)
        self.state = NodeState.INIT
        if watchdog_s is None:
            watchdog_s = max(DEFAULT_WATCHDOG_CYCLES * me.cycle_s, WATCHDOG_MIN_S)
        self.watchdog_s = watchdog_s
        self.heartbeat_s = plan.heartbeat_s
        self.gids = plan.by_number()
        self.numbers = {g.gid: g.number for g in plan.globals}
        self.faults: list[str] = []
        self._failures: set[str] = set()  # internal failures already on record
        self.suspended = False  # a crashed node: silent until resumed
        self.started_at = 0.0
        self.reset_requested = False  # an operator's reset, handled at the next scan
        self.firings = 0  # transitions fired here, local ones and parts of global ones
        self._scan_task: CyclicTask | None = None
        self._heartbeat_task: Task | None = None
        self._activity = 0  # frames sent and transitions fired; a busy scan looks again next cycle
        self.retain: RetainSink | None = None  # where the retained state goes when it changes
        self.retain_writes = 0
        self.starts = 0  # starts from a retained state
        self.restored = False  # this run continues from a retained state
        self._restored_state = NodeState.RUN
        self.restored_from: dict[str, Any] = {}
        self._late_failure: tuple[str, BaseException] | None = None
        self._overran = False  # the last scan ran longer than the cycle (counted by the next)
        self._skipped_seen = 0  # deadlines the scan task had skipped at the last scan
        self._scan_now: float | None = None  # the time of the scan (or timer's work) that runs
        self._may_have_changed = True  # the scan that runs may have changed the retained state
        self._retained_last: dict[str, Any] | None = None
        self._outbox: list[tuple[can.Message, str, bool]] | None = None  # a scan's output image
        self._heartbeat_name = message_name(self.heartbeat_sender, Function.HEARTBEAT)
        self._fault_name = message_name(self.heartbeat_sender, Function.FAULT)

    @property
    def heartbeat_sender(self) -> str:
        """The DBC node this controller sends as (`SYS` for the system controller)."""
        return bus_node(self.name)

    def heartbeat_counts(self) -> dict[str, int]:
        """Reports sent and Fires acted on, mod 256, for the coordinator's loss check."""
        return {"Reports": 0, "Fires": 0}

    def now(self) -> float:
        """The time of the scan that runs, else the clock's: whatever one scan sends, fires or
        puts on record carries its time (the output image of one scan), as a replay re-executes it."""
        return self._scan_now if self._scan_now is not None else self.scheduler.now()

    @property
    def fresh(self) -> bool:
        """Whether its protocol memory is the initial one (no global part fired or promised)."""
        return True

    # -- retained state ----------------------------------------------------------------------

    def retained(self) -> dict[str, Any]:
        """What this controller must remember across a restart, as plain JSON data."""
        state = {
            "state": self.state.value,
            "faults": list(self.faults),
            "marking": sorted(self.engine.marking),
            "arbitration": list(self.engine.arbitration_state),
            "firings": self.firings,
            "starts": self.starts,
            # Alive counters of what the scans send (the heartbeat's moves on between scans: a
            # receiver takes its first one after a restart as one lost frame and goes on).
            "counters": {name: counter for name, counter in self.port.endpoint.tx_counters().items()
                         if name != self._heartbeat_name},
        }
        authenticator = self.port.endpoint.authenticator
        if authenticator is not None:  # a secured cell's: its freshness never goes back (secoc)
            state["freshness"] = authenticator.retained_floor()
        return state

    def restore(self, state: Mapping[str, Any]) -> None:
        """Continue from a retained state (before `start`); a malformed one raises KeyError,
        TypeError or ValueError, which the loader turns into a one-line error on its file."""
        self.engine.restore(state["marking"], state["arbitration"])
        self.faults = [str(f) for f in state["faults"]]
        self.firings = int(state["firings"])
        self.starts = int(state["starts"]) + 1
        self.port.endpoint.continue_counters(dict(state["counters"]))
        authenticator = self.port.endpoint.authenticator
        if authenticator is not None and "freshness" in state:
            authenticator.continue_from(int(state["freshness"]))
        self.restored = True
        self.restored_from = dict(state)  # what a recording attaches
        self._restored_state = NodeState(state["state"])
        self._retained_last = None  # the next scan writes the state with the new start count

    def _start_state(self) -> NodeState:
        """The state `start` begins in: a fault retained stays latched until an operator reset."""
        if self.restored and self._restored_state is NodeState.FAULT:
            return NodeState.FAULT
        return NodeState.RUN

    def _write_outputs(self) -> None:
        """End of a scan: the output image leaves once the retained state that covers it is
        written (the sink may do both on a thread of its own, so the scan never waits on a disk)."""
        outbox, self._outbox = self._outbox or [], None
        if self.retain is None:
            for msg, name, wake in outbox:
                self._transmit(msg, name, wake)
            return
        problem = self.retain.problem
        if problem is not None:  # a full disk holds the cell: restarting would lose a step
            self.internal(f"cannot retain state: {problem}", RuntimeError(problem))
        if not outbox and not self._may_have_changed:
            return
        state = self.retained()
        changed = state != self._retained_last
        if not changed and not outbox:
            return
        then = partial(self._transmit_all, outbox) if outbox else None
        try:
            self.retain.write(state if changed else None, then)
        except Exception as exc:
            self.internal(f"cannot retain state: {exception_text(exc)}", exc)
            if then is not None:
                then()
            return
        if changed:
            self._retained_last = state
            self.retain_writes += 1

    def _transmit_all(self, outbox: list[tuple[can.Message, str, bool]]) -> None:
        """Send a scan's output image (after its retained state: maybe on the sink's thread,
        so a failure is left for the next scan to put on record)."""
        for msg, name, wake in outbox:
            try:
                self.port.send_raw(msg, name, wake)
            except Exception as exc:
                self._late_failure = (f"cannot send {name}: {exception_text(exc)}", exc)

    def interest(self) -> set[str]:
        """The messages whose arrival should wake this node's scan on the simulated clock."""
        raise NotImplementedError

    def reads(self) -> set[str]:
        """Every message this node's scans act on: its acceptance filter (`BusPort.accept_only`);
        what wakes it (`interest`) and what it reads at its next scan anyway."""
        return self.interest()

    def read_on_arrival(self) -> set[str]:
        """The messages whose every frame wakes this node's scan, news or not (see `Wire`)."""
        return set()

    def attach(self, wire: Wire) -> None:
        """Take part in in-process wake-ups (event-driven scans on the simulated clock)."""
        self.port.wire = wire
        database = self.port.endpoint.database

        def ids(names: set[str]) -> set[int]:
            return {database.get_message_by_name(name).frame_id for name in names}

        wire.listen(ids(self.interest()), self.wake)
        if every := self.read_on_arrival():
            wire.listen(ids(every), self.wake, every_frame=True)

    def wake(self) -> None:
        if self._scan_task is not None:
            self._scan_task.wake()

    # Whether the scan runs at every heartbeat on the simulated clock: a node whose scans read
    # what does not wake it (the system: the machines' heartbeats) or whose checks on its own clock
    # have no `next_check`.
    scans_each_heartbeat = True

    def next_check(self) -> float | None:
        """When a check on this controller's own clock (a device's silence, a command's timeout
        or retry, a protocol retry) may act next with nothing new on the bus; None: none is due.
        On the simulated clock the scan runs then (a node that does not scan each heartbeat)."""
        return None

    def _arm_next_check(self) -> None:
        task = self._scan_task
        if task is None or self.scans_each_heartbeat or not task.on_demand:
            return
        when = self.next_check()
        if when is not None:
            task.wake_at(when)

    # -- life cycle --------------------------------------------------------------------------

    def start(self, at: float | None = None, *, scheduled: bool = True) -> None:
        """Run from `at` (default: now). `scheduled=False` starts no scan or heartbeat task: the
        caller steps the node with `run_scan` and `run_heartbeat` (a replay, a test)."""
        self.state = self._start_state()
        now = self.scheduler.now()  # once: the start event carries the time the node started at
        self.started_at = now if at is None else at
        if scheduled:
            on_demand = None if self.port.wire is not None else False
            self._scan_task = self.scheduler.cyclic(
                self.me.cycle_s, self.run_scan, f"{self.name} scan", at, on_demand
            )
            self._heartbeat_task = self.scheduler.every(
                self.heartbeat_s, self.run_heartbeat, f"{self.name} heartbeat", at
            )
        how = f" from its retained state (start {self.starts})" if self.restored else ""
        self.observer.event(now, "start", self.name, f"{self.name} started{how}")
        if scheduled:
            self.drop_stale(now)  # frames queued while it was being built (seconds on a slow start)

    def stop(self) -> None:
        for task in (self._scan_task, self._heartbeat_task):
            if task is not None:
                task.cancel()
        if self.retain is not None:
            self.retain.flush()  # what the last scans sent is written and on the bus
        if self.state is not NodeState.FAULT:
            self.state = NodeState.STOP
        self.stats.end(self._overran)
        self._overran = False
        self.observer.scan_stats(self.now(), self.stats.summary())

    def crash(self) -> None:
        """Fall silent (fault injection): no scans, no heartbeats, state kept (on record, so a
        replay falls silent there too)."""
        if self.suspended:
            return
        self.suspended = True
        self.observer.event(self.now(), "crash", self.name, f"{self.name} fell silent")

    def resume(self) -> None:
        """Back after falling silent: what arrived while it was down is stale, dropped unread (on
        record as a stale drain, so every frame on the bus is accounted for), counters forgotten."""
        if not self.suspended:
            return
        self.suspended = False
        now = self.now()
        self.drop_stale(now)
        self.observer.event(now, "recover", self.name, f"{self.name} runs again after falling silent")
        self._resumed(now)
        self.wake()  # its scans go on from the next cycle, as they would scanning every cycle

    def drop_stale(self, now: float) -> None:
        """What arrived while it was not running (before it started, while it was silent) is
        stale: dropped unread (on record as a stale drain, so every frame on the bus is accounted
        for) and its senders' counters forgotten, so the next scan reads the bus as it is now."""
        stale = self.port.discard()
        if stale:
            self.observer.inputs(now, self.name, stale, stale=True)
        self.port.endpoint.forget()

    def _resumed(self, now: float) -> None:
        """What its own clocks do as it runs again at `now`: the time on record, which a replay
        gives it too (the clock, read again, would be later on a real one)."""

    def request_reset(self) -> None:
        """The operator's reset (a signal to the process, not a frame): handled at the next scan."""
        self.reset_requested = True
        self.wake()

    def snapshot(self) -> ControllerSnapshot:
        """What this controller is now, read from outside."""
        return ControllerSnapshot(
            name=self.name,
            state=self.state,
            marking=self.engine.marking,
            faults=tuple(self.faults),
            counts=self.counts(),
            hold_reason=None,
            suspended=self.suspended,
        )

    def counts(self) -> ControllerCounts:
        return ControllerCounts(scans=self.stats.scans, frames_sent=self.port.sent, firings=self.firings)

    # -- the scan ----------------------------------------------------------------------------

    def run_scan(self, timing: ScanTiming | None = None) -> bool:
        """One scan now: read what the port received, evaluate, write the outputs.

        True when it sent or fired something (so the next cycle must look again: what it did may
        enable more); a scan that only read evaluated all it read. The scan task calls it
        every cycle (or on demand); a node started with `scheduled=False` is scanned by its caller,
        which gives the scan its `timing` (a replay: the recorded one; default: on time).

        The input image goes on record with the timing where it matters (`_timing_on_record`),
        and a scan that read nothing is on record too when its timing matters, so a replay
        given the recorded timings sends the same heartbeats and trips the same watchdog.
        """
        if self.suspended:
            return False
        activity = self._activity
        started = time.perf_counter()
        if timing is None:
            timing = self._measured_timing()
        # The scan's time is when its input image was read: every frame in it arrived before.
        received = self.port.receive()
        now = self._scan_now = self.scheduler.now()
        frames: list[Frame] = []
        on_record = self._timing_on_record(timing)
        if received or on_record is not ON_TIME:
            self.observer.inputs(now, self.name, [item.message for item in received], timing=on_record)
        self.stats.begin(timing)
        for item in received:
            if isinstance(item, Rejected):
                self.observer.rejected(now, self.name, item.message, str(item.reason), item.detail)
            else:
                frames.append(item)
        self._outbox = []
        # Only inputs, the scan's own sends and firings, or a reset change what it retains.
        self._may_have_changed = bool(received) or self.reset_requested or self._retained_last is None
        if self._late_failure is not None:
            (text, exc), self._late_failure = self._late_failure, None
            self.internal(text, exc)
        lateness = timing.lateness_s
        if lateness > self.watchdog_s and self.state is NodeState.RUN:
            # Before the evaluation: whatever this scan would find late (a device's silence) is
            # the node's own lateness, and it must not act on it as if it had run on time.
            self.fault(FaultCode.SCAN_OVERRUN, f"scan started {lateness * 1e3:.1f} ms late")
        try:
            self.scan(now, frames)
        except Exception as exc:  # a controller's bug holds the cell, it does not end the run
            self.internal(f"scan failed: {exception_text(exc)}", exc)
        self._write_outputs()
        self._scan_now = None
        execution = time.perf_counter() - started if self.scheduler.clock.realtime else 0.0
        self._overran = self.stats.executed(execution)
        self._arm_next_check()
        return self._activity != activity

    def _measured_timing(self) -> ScanTiming:
        """This scan's timing from its task: lateness, deadlines skipped since the last scan,
        and whether the last scan overran."""
        task = self._scan_task
        skipped = task.skipped if task else 0
        late = task.last_lateness if task else 0.0
        if not late and skipped == self._skipped_seen and not self._overran:
            return ON_TIME  # (every scan on the simulated clock)
        timing = ScanTiming(late, skipped - self._skipped_seen, self._overran)
        self._skipped_seen, self._overran = skipped, False
        return timing

    def _timing_on_record(self, timing: ScanTiming) -> ScanTiming:
        """What of a scan's timing changes what the node does or sends: a lateness that is a new
        maximum (the heartbeat's `Lateness`) or over the watchdog limit, skipped deadlines, an
        overrun (the heartbeat's `Overruns`). ON_TIME when none does."""
        if timing is ON_TIME:
            return ON_TIME
        late = timing.lateness_s
        matters = late > self.stats.lateness_max_s or late > self.watchdog_s
        if not matters and not timing.skipped and not timing.overrun:
            return ON_TIME
        return ScanTiming(late if matters else 0.0, timing.skipped, timing.overrun)

    def scan(self, now: float, frames: list[Frame]) -> None:
        """One scan over the frames of the input image; subclasses evaluate their nets here."""
        raise NotImplementedError

    # -- outputs -----------------------------------------------------------------------------

    def send(self, name: str, signals: dict, wake: bool = True) -> None:
        """Send a frame; one that cannot be encoded or sent is an internal fault, not an exception.

        Within a scan (or a timer's work) the frame goes into the output image, written when the
        scan ends, after the retained state. A send that times out is only counted
        (`BusPort.failed_sends`): the protocol repeats what matters (commands, reports, Fires)
        and heartbeats are periodic.
        """
        self._activity += 1
        try:
            msg = self.port.endpoint.encode(name, signals)
        except InputError as exc:
            why = encode_problem(self.port.endpoint.database, name, signals) or exception_text(exc)
            self.internal(f"cannot encode {name}: {why}", exc)
            return
        if self._outbox is not None:
            # On record in the order the scan made it; on the bus once the state is retained.
            self.observer.frame(self.now(), self.name, "tx", msg)
            self._outbox.append((msg, name, wake))
        elif self.retain is not None:
            # Behind the output images still being written: a heartbeat never overtakes the
            # frames its counts cover.
            self.observer.frame(self.now(), self.name, "tx", msg)
            self.retain.write(None, partial(self._transmit_all, [(msg, name, wake)]))
        elif self._transmit(msg, name, wake):
            self.observer.frame(self.now(), self.name, "tx", msg)

    def _transmit(self, msg: can.Message, name: str, wake: bool) -> bool:
        try:
            return self.port.send_raw(msg, name, wake)
        except Exception as exc:
            self.internal(f"cannot send {name}: {exception_text(exc)}", exc)
            return False

    def fired(self, firing: Firing, gid: str | None = None) -> None:
        """After every firing: record it and check the place invariants."""
        now = self.now()
        self._activity += 1
        self._may_have_changed = True
        self.firings += 1
        self.observer.firing(now, self.name, firing, gid)
        problem = self.conformance.violation(firing.marking)
        if problem:
            self.fault(FaultCode.INTERNAL, f"conformance: {problem}")

    def fault(self, code: str, text: str, **fields: str) -> None:
        """Latch a fault: heartbeat state fault, a Fault frame, an event on record.

        The state is latched before anything is sent, so a Fault frame that cannot be sent is
        a failure of a node in fault (recorded once), never a second fault or a recursion.
        """
        if self.state is NodeState.FAULT:
            return
        self.state = NodeState.FAULT
        self.faults.append(text)
        self.observer.event(self.now(), "fault", self.name, text, code=code, **fields)
        self.send(self._fault_name, {"Node": self.me.node_id, "Code": code, "Detail": 0})
        self.run_heartbeat()

    def internal(self, text: str, exc: BaseException) -> None:
        """Something this controller could not do: an `internal` fault, with the exception on record.

        Already in fault, a failure not seen before is recorded as information (at most
        MAX_FAILURES_ON_RECORD of them), and one seen before is not recorded again.
        """
        if self.state is not NodeState.FAULT:
            self._failures.add(text)
            self.fault(FaultCode.INTERNAL, text, **detail(exc))
            return
        if text in self._failures or len(self._failures) >= MAX_FAILURES_ON_RECORD:
            return
        self._failures.add(text)
        self.observer.event(self.now(), "info", self.name, f"in fault: {text}",
                            what="internal", **detail(exc))

    def guarded(self, what: str, action: Callable[[], object]) -> None:
        """Run `action` (a timer's work) as a scan runs: an exception in it is an internal fault
        naming `what`, and its outputs leave after the retained state."""
        outer = self._outbox is None
        if outer:
            self._outbox = []
            self._scan_now = self.scheduler.now()
            self._may_have_changed = True
        try:
            action()
        except Exception as exc:
            self.internal(f"{what} failed: {exception_text(exc)}", exc)
        if outer:
            self._write_outputs()
            self._scan_now = None

    def run_heartbeat(self) -> None:
        """Send the heartbeat now (the heartbeat task's work; a stepped node's caller calls it)."""
        if self.suspended:
            return
        try:
            summary_late = min(self.stats.lateness_max_s * 1e3, 6553.5)
            signals = {"State": self.state.value, "Lateness": round(summary_late, 1),
                       "Overruns": min(self.stats.overruns, 255), **self.heartbeat_counts(),
                       "Starts": self.starts % STARTS_MODULO, "Fresh": int(self.fresh)}
            self.send(self._heartbeat_name, signals, wake=False)
            if self.scans_each_heartbeat:
                self.wake()  # its checks (silence, retries) run at least once a heartbeat
        except Exception as exc:
            self.internal(f"heartbeat failed: {exception_text(exc)}", exc)
