"""One recorded controller re-executed from its recorded inputs and compared with its record.

The controller is built again on a stepping bus and clock (`plcnet.control.stepping`) and stepped
through its part of the recording, one log time at a time; at each recorded scan
(`/control/inputs`) it gets exactly the raw frames that scan read, through a real `Endpoint` (so
length, CRC and counter checks run again), at the recorded scan time. Where it sent a frame, fired
or logged an event at a time it had no recorded scan (a scan that read nothing and whose timing did
not matter records no inputs), the replay scans there without inputs. Each recorded scan gets the
timing the run measured (`ControlInputs.lateness`, `skipped`, `overrun`), so the replayed
controller's statistics, heartbeats and watchdog are the run's. The operator's reset reaches it at
the scan where the record shows it took effect (a reset is a signal to the process, not a frame),
and timers on its scheduler, if it sets any, run on the replay's clock. Where the record
shows it fell silent (a `crash` event) it falls silent, and where it runs again (`recover`) it
resumes, dropping the frames its stale drain on record shows. Where it was killed and started
again (a `/snapshot` of `RESTART_PART` naming it, after it fell silent), the new process is built
there from the retained-state document the snapshot holds, as the run's was, and re-executed on.

Compared in order, each stream on its own, what the re-execution produces ("expected") with what
the recording holds ("found"): every frame it sent, byte for byte (counters and CRCs included; in
recordings made before scan timings were recorded, metadata without `scan_timing`, heartbeats every
signal but their scan timing, `Lateness` and `Overruns`, and the CRC over them),
every firing (transition, global id, marking after), every gate change (`/net/gates`), every
frame its endpoint rejected (`/can/rejected`: reason, detail and the frame) and every event it
logged (`/cell/events`: kind, text and fields, but a traceback's, and time; not its start, stop,
falling silent and running again, which the replay itself steps).

The controller may be another program's (`plcnet.runtime.replay_external`): it is stepped the same
way, over the lockstep protocol, and compared by the same code (a rejection on its reason and frame).

On the simulated clock a scan's time is start + k·cycle, computed as the scheduler computes it, so
the controller sees the very same float the run saw (a recording keeps nanoseconds); on the real
clock the recorded times are used as they are.
"""

from __future__ import annotations

import json
from collections import deque
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from functools import partial
from typing import Any

import can
from cantools.database.can import Database

from plcnet.control.continuation import continue_live
from plcnet.control.observer import NullObserver
from plcnet.control.plan import CellPlan
from plcnet.control.retain import design_digest, opened
from plcnet.control.stats import ON_TIME, ScanTiming
from plcnet.control.stepping import SteppedController
from plcnet.errors import InputError
from plcnet.fieldbus import Function, function_of
from plcnet.fieldbus.e2e import CRC
from plcnet.fieldbus.secoc import Authenticator
from plcnet.net.engine import Firing
from plcnet.runtime.replay_base import Describer, Divergence, SendTimes, message_key
from plcnet.runtime.replay_external import ExternalController
from plcnet.trace.records import (
    RESTART_PART,
    CanFrame,
    CanRejected,
    CellEvent,
    ControlInputs,
    EventKind,
    NetFiring,
    NetGate,
    Snapshot,
    TraceRecord,
)
from plcnet.trace.replay import LIFE_EVENTS, OPERATOR_EVENTS, RecordGroup, seconds

SILENCE_EVENTS = frozenset({EventKind.CRASH, EventKind.RECOVER})  # logged outside scans
STEPPED_EVENTS = LIFE_EVENTS | SILENCE_EVENTS  # what the replay's stepping logs, not compared
UNCOMPARED_FIELDS = frozenset({"traceback"})  # where the code ran: the replay's, not the run's
TIMER_SLACK_S = 1e-6  # a recorded time is rounded to the nanosecond; timers due that close run first
GRID_SNAP_S = 1e-6  # a simulated-clock time this close to a scan deadline is that deadline
# What an old recording's heartbeats are not compared on: scan timing, not recorded per scan then.
HEARTBEAT_TIMING = frozenset({"Lateness", "Overruns", CRC})

FRAMES, FIRINGS = CanFrame.TOPIC.topic, NetFiring.TOPIC.topic
INPUTS = ControlInputs.TOPIC.topic
GATES, REJECTED = NetGate.TOPIC.topic, CanRejected.TOPIC.topic
EVENTS = CellEvent.TOPIC.topic


class RestartStateError(InputError):
    """A restart's state on record that its controller cannot load (the verify names the file)."""


@dataclass(frozen=True)
class Output:
    """One thing a controller did, recorded or replayed: a frame sent or a transition fired."""

    time: float
    frame: can.Message | None = None
    firing: tuple[str, str | None, tuple[str, ...]] | None = None  # transition, gid, marking

    @property
    def topic(self) -> str:
        return FRAMES if self.frame is not None else FIRINGS


@dataclass(frozen=True)
class Gate:
    time: float
    signal: str
    value: object


@dataclass(frozen=True)
class Event:
    time: float
    kind: str
    text: str
    fields: tuple[tuple[str, str], ...]  # sorted, as text; UNCOMPARED_FIELDS left out

    @classmethod
    def of(cls, time: float, kind: str, text: str, fields: Mapping[str, Any]) -> Event:
        kept = tuple(sorted((str(k), str(v)) for k, v in fields.items() if k not in UNCOMPARED_FIELDS))
        return cls(time, str(kind), text, kept)


@dataclass(frozen=True)
class Rejection:
    time: float
    reason: str
    detail: str | None  # None: not told (a lockstep program tells the reason, not the wording)
    frame: can.Message


@dataclass
class NodeCounts:
    """What a replay compared: scans re-executed (the recording's scans with work), frames other
    than heartbeats (byte for byte), heartbeats, firings, gate changes and rejections."""

    scans: int = 0
    frames: int = 0
    heartbeats: int = 0
    firings: int = 0
    gates: int = 0
    rejections: int = 0
    events: int = 0


class _Capture(NullObserver):
    """Collects what the replayed controller sends, fires, sets and rejects, each in order."""

    def __init__(self, places: tuple[str, ...]) -> None:
        self.places = places
        self.out: deque[Output] = deque()
        self.gates: deque[Gate] = deque()
        self.rejections: deque[Rejection] = deque()
        self.events: deque[Event] = deque()

    def firing(self, time: float, node: str, firing: Firing, gid: str | None) -> None:
        marking = tuple(p for p in self.places if p in firing.marking)
        self.out.append(Output(time, firing=(firing.transition, gid, marking)))

    def frame(self, time: float, node: str, direction: str, msg: can.Message) -> None:
        if direction == "tx":
            self.out.append(Output(time, frame=msg))

    def gate(self, time: float, node: str, signal: str, value: bool) -> None:
        self.gates.append(Gate(time, signal, value))

    def rejected(self, time: float, node: str, msg: can.Message, reason: str, detail: str | None) -> None:
        self.rejections.append(Rejection(time, reason, detail, msg))

    def event(self, time: float, kind: str, node: str, text: str, **fields: Any) -> None:
        if kind not in STEPPED_EVENTS:
            self.events.append(Event.of(time, kind, text, fields))


class ControllerReplay:
    """One controller rebuilt on a stepping bus and clock, stepped through its part of the recording
    (a `Replayer`: it takes the records of every node and keeps its own)."""

    def __init__(
        self,
        plan: CellPlan,
        name: str,
        database: Database,
        describe: Describer,
        *,
        origin: float,
        on_grid: bool,
        retry_s: float,
        counter_gap: int,
        retained: Mapping[str, Any] | None = None,
        retaining: bool = False,
        timing_recorded: bool = True,
        filtered: bool = True,
        program: str | None = None,
        authenticator: Authenticator | None = None,
        sent: SendTimes | None = None,
    ) -> None:
        """`timing_recorded`: the recording has each scan's timing where it matters, so heartbeats
        are compared byte for byte (else on every signal but their timing); `program`: the
        controller is that program's, stepped over the lockstep protocol (`ExternalController`)."""
        self.name = name
        self.sent = sent
        self.timing_recorded = timing_recorded
        self.capture = _Capture(tuple(p.name for p in plan.controller(name).net.places))
        # The replay calls scans and heartbeats at the recorded times.
        self.stepped: SteppedController | ExternalController
        # How this controller's process is built: at the start, and again where it restarted.
        self._plan = plan
        self._build = partial(SteppedController, plan, name, database, self.capture, retry_s=retry_s,
                              counter_gap=counter_gap, retaining=retaining, filtered=filtered,
                              authenticator=authenticator)
        if program is not None:
            self.stepped = ExternalController(plan, name, database, self.capture, program=program,
                                              origin=origin, filtered=filtered)
        else:
            self.stepped = self._build(origin=origin, retained=retained)
        self.program = program
        self.origin = origin
        self.on_grid = on_grid
        self.describe = describe
        self.counts = NodeCounts()
        self.last_scan_ns: int | None = None

    def close(self) -> None:
        self.stepped.close()

    def went_on(self, live: Mapping[str, Any]) -> None:
        """The part begins with this controller running (a rotated recording's /snapshot): its
        live state as it was, and nothing its rebuild logged, which the run's process never did."""
        continue_live(self.stepped.node, dict(live))
        self.capture.events.clear()

    def end_state(self) -> dict[str, Any]:
        """The controller's retained state now, as its state file would give it back (not an
        external program's: see `external`)."""
        assert isinstance(self.stepped, SteppedController)
        return json.loads(json.dumps(self.stepped.node.retained()))

    @property
    def external(self) -> bool:
        """Whether another program runs it (then what it retains is not known)."""
        return self.program is not None

    # -- time --------------------------------------------------------------------------------

    def _exact(self, time_ns: int, period: float) -> float:
        """The float the run's scheduler had at this recorded time (on the simulated clock)."""
        t = seconds(time_ns)
        if self.on_grid:
            grid = self.origin + round((t - self.origin) / period) * period
            if abs(grid - t) <= GRID_SNAP_S:
                return grid
        return t

    def _advance(self, time_ns: int) -> None:
        """Run the controller's own timers that were due by this recorded time."""
        self.stepped.advance(seconds(time_ns) + TIMER_SLACK_S)

    # -- actions -----------------------------------------------------------------------------

    def _scan(
        self, time_ns: int, messages: Iterable[can.Message], reset: bool, timing: ScanTiming = ON_TIME
    ) -> None:
        self.stepped.scan(self._exact(time_ns, self.stepped.cycle_s), messages, reset=reset, timing=timing)
        self.last_scan_ns = time_ns
        self.counts.scans += 1

    def _silence(self, event: CellEvent) -> None:
        """The controller falls silent, or runs again, where the record says it did."""
        at = seconds(event.time_ns)
        if event.kind is EventKind.CRASH:
            self.stepped.crash(at)
        else:
            self.stepped.resume(at)

    def _timing_problem(self, record: ControlInputs) -> Divergence | None:
        """A scan on record that the controller could not have made: one while it was silent, or a
        lateness on record where it changed nothing (a controller records it only where it is a
        new maximum or over the watchdog limit)."""
        node = self.stepped.node
        time = seconds(record.time_ns)
        if node.suspended:
            return Divergence(time, self.name, INPUTS, "nothing (the controller had fallen silent)",
                              f"a scan reading {len(record.frames)} frame(s)")
        late = record.lateness
        if late and late <= node.stats.lateness_max_s and late <= node.watchdog_s:
            worst = node.stats.lateness_max_s
            expected = (f"no lateness, or one over {worst * 1e3:.6f} ms (the maximum so far) "
                        f"or {node.watchdog_s * 1e3:.1f} ms (the watchdog)")
            return Divergence(time, self.name, INPUTS, expected, f"lateness {late * 1e3:.6f} ms")
        return None

    def _heartbeat(self, time_ns: int) -> None:
        self.stepped.heartbeat(self._exact(time_ns, self.stepped.heartbeat_s))

    # -- one time step of the recording ------------------------------------------------------

    def step(self, records: RecordGroup) -> Divergence | None:
        """Replay this controller's records of one recorded time (in file order)."""
        mine = records.of(self.name)
        for index, record in enumerate(mine):
            self._advance(record.time_ns)
            divergence: Divergence | None = None
            if isinstance(record, ControlInputs):
                if record.stale:  # dropped unread where it recovers (the event that follows)
                    self.stepped.deliver(record.messages())  # or, running, where it started
                    if not self.stepped.node.suspended:
                        self.stepped.drop_stale(seconds(record.time_ns))
                    continue
                divergence = self._extra() or self._timing_problem(record)
                if divergence is None:
                    timing = ScanTiming(record.lateness, record.skipped, record.overrun)
                    self._scan(record.time_ns, record.messages(), _reset_follows(mine, index), timing)
            elif isinstance(record, CellEvent) and record.kind in SILENCE_EVENTS:
                divergence = self._extra()
                if divergence is None:
                    self._silence(record)
            elif isinstance(record, CellEvent):
                compared = record.kind not in STEPPED_EVENTS and not self.external
                logged = compared and bool(self.capture.events)  # already: at a start, by a timer
                if not logged and record.kind not in LIFE_EVENTS and self.last_scan_ns != record.time_ns:
                    divergence = self._extra()
                    if divergence is None:
                        self._scan(record.time_ns, (), _reset_follows(mine, index))
                if divergence is None and compared:
                    divergence = self._compare_event(record)
            elif isinstance(record, CanFrame | NetFiring):
                divergence = self._compare(mine, index)
            elif isinstance(record, NetGate):
                if not self.capture.gates and self.last_scan_ns != record.time_ns:
                    # A scan that read nothing (no inputs on record) set it: a first scan, or one
                    # before a frame on a timed wire arrived.
                    divergence = self._extra()
                    if divergence is None:
                        self._scan(record.time_ns, (), _reset_follows(mine, index))
                if divergence is None:
                    divergence = self._compare_gate(record)
            elif isinstance(record, CanRejected):
                divergence = self._compare_rejection(record)
            elif isinstance(record, Snapshot) and restarts(record, self.name):
                divergence = self._extra() or self._restart(record)
            if divergence is not None:
                return divergence
        return None

    def _restart(self, snapshot: Snapshot) -> Divergence | None:
        """The controller killed and started again here, from the state the snapshot says it came
        back with (an empty document: a cold start); one that had not fallen silent cannot be."""
        at = seconds(snapshot.time_ns)
        if not self.stepped.node.suspended:
            return Divergence(at, self.name, Snapshot.TOPIC.topic, "no restart (the controller was "
                              "running: a killed one falls silent first)", "a restart")
        if self.program is not None:
            raise InputError(f"--external: {self.name} restarted at t={at:.6f} s; external controllers "
                             f"verify runs without restarts (for now)")
        document = snapshot.controllers[self.name]
        where = f"/snapshot at t={at:.6f} s (the restart of {self.name})"
        try:
            # Its scan grid begins at the float the run had (the nanoseconds on record round it).
            origin = float(snapshot.live.get(self.name, {}).get("started_at", at))
            state = opened(document, design_digest(self._plan), self.name, where) if document else None
            stepped = self._build(origin=origin, retained=state)
        except InputError as exc:
            raise RestartStateError(f"{where}: {exc.message}") from None
        except (KeyError, TypeError, ValueError) as exc:
            why = f"{where}: the retained state does not fit its controller: {exc!r}"
            raise RestartStateError(why) from None
        self.stepped.close()
        self.stepped = stepped
        self.origin = origin
        return None

    def _compare(self, records: list[TraceRecord], index: int) -> Divergence | None:
        record = records[index]
        found = _recorded_output(record)
        is_beat = found.frame is not None and self._is_heartbeat(found.frame)
        produced = self.capture.out
        if not produced:
            if is_beat:
                self._heartbeat(record.time_ns)
            elif self.last_scan_ns != record.time_ns:
                self._scan(record.time_ns, (), _reset_follows(records, index))
        got = produced.popleft() if produced else None
        if got is None or not self._same(got, found, is_beat):
            topic = found.topic if got is None else got.topic
            return Divergence(found.time, self.name, topic, self._output(got), self._output(found))
        if got.frame is not None and self.sent is not None and not self.external:
            # (not an external program's: its times did not order the device replay's wire as the
            # run's floats did, tests/runtime/test_replay_external.py)
            self.sent.put(self.name, record.time_ns, got.frame, got.time)
        if is_beat:
            self.counts.heartbeats += 1
        elif found.frame is not None:
            self.counts.frames += 1
        else:
            self.counts.firings += 1
        return None

    def _compare_gate(self, record: NetGate) -> Divergence | None:
        got = self.capture.gates.popleft() if self.capture.gates else None
        time = seconds(record.time_ns)
        found = Gate(time, record.signal, record.value)
        same = got is not None and (got.signal, got.value) == (found.signal, found.value)
        if not same or abs(got.time - time) > 1e-9:
            return Divergence(time, self.name, GATES, _gate(got), _gate(found))
        self.counts.gates += 1
        return None

    def _compare_rejection(self, record: CanRejected) -> Divergence | None:
        got = self.capture.rejections.popleft() if self.capture.rejections else None
        time = seconds(record.time_ns)
        found = Rejection(time, record.reason, record.detail, record.frame.to_message())
        same = got is not None and got.reason == found.reason and got.detail in (None, found.detail) and (
            message_key(got.frame) == message_key(found.frame)) and abs(got.time - time) <= 1e-9
        if not same:
            return Divergence(time, self.name, REJECTED, self._rejection(got), self._rejection(found))
        self.counts.rejections += 1
        return None

    def _compare_event(self, record: CellEvent) -> Divergence | None:
        got = self.capture.events.popleft() if self.capture.events else None
        time = seconds(record.time_ns)
        found = Event.of(time, record.kind, record.text, record.fields)
        same = got is not None and (got.kind, got.text, got.fields) == (found.kind, found.text, found.fields)
        if not same or abs(got.time - time) > 1e-9:
            return Divergence(time, self.name, EVENTS, _event(got), _event(found))
        self.counts.events += 1
        return None

    def _is_heartbeat(self, msg: can.Message) -> bool:
        name = self.describe.name(msg)
        return name is not None and function_of(name) is Function.HEARTBEAT

    def _same(self, got: Output, found: Output, is_beat: bool) -> bool:
        if found.firing is not None or got.firing is not None:
            if found.firing is None or got.firing is None:
                return False
            (t1, g1, m1), (t2, g2, m2) = found.firing, got.firing
            return t1 == t2 and g1 == g2 and frozenset(m1) == frozenset(m2)
        assert found.frame is not None and got.frame is not None
        a, b = found.frame, got.frame
        if a.arbitration_id != b.arbitration_id:
            return False
        if is_beat and not self.timing_recorded:
            signals = self.describe.signals
            return _without(signals(a), HEARTBEAT_TIMING) == _without(signals(b), HEARTBEAT_TIMING)
        return message_key(a) == message_key(b)

    def _extra(self) -> Divergence | None:
        """Something the replay sent, fired, set or rejected that the recording does not have."""
        capture = self.capture
        if capture.out:
            got = capture.out[0]
            return Divergence(got.time, self.name, got.topic, self._output(got), "nothing")
        if capture.gates:
            gate = capture.gates[0]
            return Divergence(gate.time, self.name, GATES, _gate(gate), "nothing")
        if capture.rejections:
            rejection = capture.rejections[0]
            return Divergence(rejection.time, self.name, REJECTED, self._rejection(rejection), "nothing")
        if capture.events and not self.external:
            event = capture.events[0]
            return Divergence(event.time, self.name, EVENTS, _event(event), "nothing")
        return None

    def finish(self, truncated: bool) -> Divergence | None:
        """At the end of the recording: nothing produced may be left over (unless the file was cut)."""
        return None if truncated else self._extra()

    # -- words -------------------------------------------------------------------------------

    def _output(self, item: Output | None) -> str:
        if item is None:
            return "nothing"
        if item.frame is not None:
            return self.describe.frame(item.frame)
        assert item.firing is not None
        transition, gid, marking = item.firing
        part = f" of {gid}" if gid else ""
        return f"firing {transition}{part} -> {{{', '.join(marking)}}}"

    def _rejection(self, item: Rejection | None) -> str:
        if item is None:
            return "nothing"
        detail = "" if item.detail is None else f" ({item.detail})"
        return f"{item.reason}{detail} of {self.describe.frame(item.frame)}"


def restarts(snapshot: Snapshot, name: str) -> bool:
    """Whether `snapshot` is the restart of controller `name` (not where a part begins)."""
    return snapshot.part == RESTART_PART and name in snapshot.controllers


def _gate(item: Gate | None) -> str:
    if item is None:
        return "nothing"
    return f"gate {item.signal}={json.dumps(item.value)} at t={item.time:.6f} s"


def _event(item: Event | None) -> str:
    if item is None:
        return "nothing"
    fields = "".join(f" {k}={v}" for k, v in item.fields)
    return f"{item.kind} event {item.text!r}{fields} at t={item.time:.6f} s"


def _without(signals: dict[str, Any], names: frozenset[str]) -> dict[str, Any]:
    return {k: v for k, v in signals.items() if k not in names}


def _recorded_output(record: TraceRecord) -> Output:
    if isinstance(record, CanFrame):
        return Output(seconds(record.time_ns), frame=record.to_message())
    assert isinstance(record, NetFiring)
    return Output(seconds(record.time_ns), firing=(record.transition, record.global_id, record.marking))


def _reset_follows(records: list[TraceRecord], index: int) -> bool:
    """Whether the scan that starts at `index` handled an operator reset (its event follows it)."""
    for record in records[index:]:
        if isinstance(record, ControlInputs) and record is not records[index]:
            return False
        if isinstance(record, CellEvent) and record.kind in OPERATOR_EVENTS:
            return True
    return False
