"""The system controller (paper §4): the conceptual net and the coordinator.

It receives every participant's reports and every node's heartbeat. Production rules: IF every
participant of G has reported its part enabled for the next firing of G (and the system's own
part of G is enabled in the conceptual net) THEN send one Fire for G and fire its own part in the
same scan. Conflicting ready global transitions are arbitrated by the conceptual net's rules
(the cell's arbitration). A node silent for 3 heartbeat periods, or reporting a fault, stops every
global transition: the cell goes to a hold that is latched, visible in the heartbeat and recorded,
until the node is back and an operator reset clears it. A fault of the system controller itself
(its scan failed, a frame it could not encode) is a hold of the cell too.

Restarts. A node's heartbeat says how often it started from its retained state (`Starts`) and
whether its protocol memory is new (`Fresh`: no report sent, no Fire acted on). A changed
`Starts` is a node that rejoined with its memory: the coordinator takes its counts as they come
and sends each Fire it missed again, at most REFIRE_LIMIT times in all, at most once a
heartbeat; a node that still misses Fires GIVE_UP_HEARTBEATS after that holds the cell instead of
a resend loop (a Fire still on its way behind a slow disk arrives meanwhile). A
node that is fresh although the coordinator has taken its reports lost its memory, and a node
that has acted on Fires while the coordinator has fired nothing means the coordinator lost its
own: either way the rounds of the two no longer match, the cell holds, and no reset clears it
until the controllers are restarted from a cell brought to rest (`plcnet home`).
"""

from __future__ import annotations

from collections import Counter, deque
from typing import Any

from plcnet.control.commit import commit
from plcnet.control.node import ControllerNode
from plcnet.control.plan import SYSTEM
from plcnet.control.protocol import CoordinatorSide
from plcnet.control.snapshot import ControllerCounts, ControllerSnapshot
from plcnet.fieldbus import (
    Frame,
    Function,
    NodeState,
    ReportState,
    controller_node,
    controller_of,
    message_name,
    parse_message_name,
    system_message,
)

SILENT_HEARTBEATS = 3
FIRE_LOG = 64  # Fires remembered per node, to send again what a heartbeat says it missed
REFIRE_MARGIN = 4  # older Fires sent again with the missing ones (they may be the lost ones)
REFIRE_LIMIT = 3  # sends of one Fire again to one node, in all, before the cell holds instead
GIVE_UP_HEARTBEATS = 10  # heartbeats after the last of them before a node still missing one holds
RESYNC_WAIT_HEARTBEATS = 2  # a node's heartbeats to answer a Resync before it is asked again
RESYNC_LIMIT = 3  # asks again after the first, at most (a node with no report pending never answers)


class SystemController(ControllerNode):
    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        nets = {c.name: c.net for c in self.plan.controllers}
        self.coordinator = CoordinatorSide(self.plan.globals, nets)
        self.machines = tuple(c.name for c in self.plan.controllers if c.name != SYSTEM)
        self.last_seen: dict[str, float] = {}
        self.node_state: dict[str, str] = {}
        self.faulted: set[str] = set()
        self.down: set[str] = set()
        self.waiting: set[str] = set()  # never heard from since the start: not up yet
        self.hold_reason: str | None = None
        self.global_firings = 0
        self.node_ids = {c.name: c.node_id for c in self.plan.controllers if c.name != SYSTEM}
        # Loss detection without retry traffic: what each node's heartbeat should count.
        self.reports_received: Counter[str] = Counter()
        self.reports_taken = 0  # Report frames read since it started (what makes a gid ready)
        self._nothing_ready: tuple[Any, ...] | None = None  # see `scan`
        self.fires_sent: Counter[str] = Counter()
        self.fires_at_beat: Counter[str] = Counter()  # fires_sent when the node's last heartbeat came
        self.fire_log: dict[str, deque[tuple[float, str, int]]] = {
            m: deque(maxlen=FIRE_LOG) for m in self.node_ids
        }
        self._system_parts = {
            g.part(SYSTEM): g.gid for g in self.coordinator.specs.values() if SYSTEM in g.participants
        }
        self.refired: dict[str, Counter[tuple[str, int]]] = {m: Counter() for m in self.node_ids}
        self.exhausted_at: dict[str, float] = {}  # when a node's Fires were all sent again in vain
        # A Resync not answered yet (it may be lost too): node -> (its Reports count when asked,
        # its heartbeats since, asks left).
        self.resync_asked: dict[str, tuple[int, int, int]] = {}
        self.starts_seen: dict[str, int] = {}  # each node's Starts, as its last heartbeat said
        self.heard_from: set[str] = set()  # nodes whose reports were ever taken
        # Machines whose heartbeat it had heard before it was restarted (from its retained state):
        # the cell was running with them, so one not heard again is silent, not "not up yet".
        self.up_before: set[str] = set()
        self.lost_memory: dict[str, str] = {}  # node -> why its rounds and ours no longer match
        self._fire_name = system_message(Function.FIRE)
        self._resync_name = system_message(Function.RESYNC)

    # -- retained state ----------------------------------------------------------------------

    @property
    def fresh(self) -> bool:
        return not self.coordinator.fired_any and not self.heard_from

    def retained(self) -> dict[str, Any]:
        return {
            **super().retained(),
            "coordinator": self.coordinator.retained(),
            "reports_received": dict(self.reports_received),
            "fires_sent": dict(self.fires_sent),
            "fire_log": {m: [[gid, seq] for _, gid, seq in log] for m, log in self.fire_log.items() if log},
            "heard_from": sorted(self.heard_from),
            "up": sorted(m for m in self.machines if m in self.last_seen or m in self.up_before),
            "global_firings": self.global_firings,
            "hold_reason": self.hold_reason,
            "faulted": sorted(self.faulted),
            "lost_memory": dict(self.lost_memory),
        }

    def restore(self, state: Any) -> None:
        super().restore(state)
        self.coordinator.restore(state["coordinator"])
        nodes = set(self.node_ids)
        for key in ("reports_received", "fires_sent", "fire_log"):
            unknown = set(state[key]) - nodes
            if unknown:
                raise ValueError(f"{key}: {sorted(unknown)} are not nodes of the cell")
        self.reports_received = Counter({str(m): int(n) for m, n in state["reports_received"].items()})
        self.fires_sent = Counter({str(m): int(n) for m, n in state["fires_sent"].items()})
        self.fires_at_beat = Counter(self.fires_sent)  # what was sent before is due at once
        for machine, log in state["fire_log"].items():
            self.fire_log[machine].extend((0.0, str(gid), int(seq)) for gid, seq in log)
        self.heard_from = {str(m) for m in state["heard_from"]}
        up = {str(m) for m in state.get("up", state["heard_from"])}  # (older states: who reported)
        if not up <= set(self.machines):
            raise ValueError(f"up: {sorted(up - set(self.machines))} are not machines of the cell")
        self.up_before = up
        self.global_firings = int(state["global_firings"])
        self.hold_reason = state["hold_reason"]
        self.faulted = {str(m) for m in state["faulted"]}
        self.lost_memory = {str(m): str(why) for m, why in state["lost_memory"].items()}

    def start(self, at: float | None = None, *, scheduled: bool = True) -> None:
        super().start(at, scheduled=scheduled)
        if self.restored and self.hold_reason is not None:  # on record in this run's file too
            self.observer.event(self.now(), "hold", self.name, f"{self.hold_reason} (retained)")

    def _start_state(self) -> NodeState:
        state = super()._start_state()
        return NodeState.HOLD if state is NodeState.RUN and self.hold_reason is not None else state

    def interest(self) -> set[str]:
        """Reports and fault frames; heartbeats are read at the next scan, whenever it is."""
        names = {controller_node(m) for m in self.machines}
        return {message_name(n, f) for n in names for f in (Function.REPORT, Function.FAULT)}

    def reads(self) -> set[str]:
        """What wakes it, and every machine controller's heartbeat (silence, counts, restarts)."""
        return self.interest() | self.read_on_arrival()

    def read_on_arrival(self) -> set[str]:
        """Every machine controller's heartbeat: each is read at the next cycle, as scanning every
        cycle reads it (a node's silence is measured from it, its counts compared at once)."""
        return {message_name(controller_node(m), Function.HEARTBEAT) for m in self.machines}

    scans_each_heartbeat = False  # it reads each heartbeat as it comes; its silence checks say when

    def next_check(self) -> float | None:
        """When a machine that was up falls silent, or one never heard from is waited for
        (`_watch`); nothing else it checks runs on its own clock."""
        limit = SILENT_HEARTBEATS * self.heartbeat_s
        due = [seen + limit for machine, seen in self.last_seen.items()
               if machine not in self.down and machine in self.machines]
        if any(m not in self.last_seen and m not in self.waiting and m not in self.down
               for m in self.machines):
            due.append(self.started_at + limit)
        return min(due, default=None)

    def snapshot(self) -> ControllerSnapshot:
        mine = super().snapshot()
        return ControllerSnapshot(mine.name, mine.state, mine.marking, mine.faults, mine.counts,
                                  hold_reason=self.hold_reason, suspended=mine.suspended)

    def counts(self) -> ControllerCounts:
        base = super().counts()
        return ControllerCounts(scans=base.scans, frames_sent=base.frames_sent, firings=base.firings,
                                global_firings=self.global_firings)

    @property
    def holding(self) -> bool:
        return self.hold_reason is not None

    # -- the scan ----------------------------------------------------------------------------

    def scan(self, now: float, frames: list[Frame]) -> None:
        for frame in frames:
            self._read(now, frame)
        self._watch(now)
        if self.reset_requested:
            self._reset(now)
        if self.state is not NodeState.RUN:
            return
        # Nothing is ready until a report, a firing or a node's health changes (heartbeats only
        # say it is alive, most of the time): the last look that found nothing still holds.
        excluded = self.down | self.faulted
        key = (self._activity, self.reports_taken, frozenset(excluded))
        if key == self._nothing_ready:
            return
        ready = self.coordinator.ready(set(self.engine.fireable), excluded)
        for gid in self._arbitrate(ready):
            self._fire(gid)
        self._nothing_ready = key if not ready else None

    def _read(self, now: float, frame: Frame) -> None:
        parsed = parse_message_name(frame.name)
        node = controller_of(frame.sender)
        if parsed is None or node is None:
            return
        function, signals = parsed.function, frame.signals
        if function is Function.HEARTBEAT and node != SYSTEM:
            self.last_seen[node] = now
            self.node_state[node] = str(signals.get("State"))
            if signals.get("State") == NodeState.FAULT:
                self._faulted(now, node, "reports fault in its heartbeat")
            if node in self.node_ids:
                self._check_memory(now, node, signals)
                self._check_counts(now, node, int(signals.get("Reports", 0)), int(signals.get("Fires", 0)))
        elif function is Function.FAULT and node != SYSTEM:
            self._faulted(now, node, f"fault {signals.get('Code')}")
        elif function is Function.REPORT:
            self.reports_received[node] += 1
            self.reports_taken += 1
            self.heard_from.add(node)
            spec = self.gids.get(int(signals["GlobalId"]))
            if spec is None:
                return
            verdict = self.coordinator.on_report(
                spec.gid, node, int(signals["Sequence"]), signals["State"] == ReportState.ENABLED
            )
            if verdict == "refire":
                self.send(self._fire_name, {"GlobalId": spec.number, "Sequence": int(signals["Sequence"])})
                self.observer.event(now, "refire", self.name, f"{spec.gid} sent again to {node}")

    def _check_memory(self, now: float, node: str, signals: dict) -> None:
        """A node that restarted: with its memory it rejoins; without, the rounds no longer match."""
        starts, fresh = int(signals.get("Starts", 0)), bool(signals.get("Fresh", 0))
        known = self.starts_seen.get(node)
        self.starts_seen[node] = starts
        if known is not None and starts != known:
            self.fires_at_beat[node] = self.fires_sent[node]  # every Fire sent so far is due
            self.refired[node].clear()
            self.observer.event(now, "rejoin", self.name,
                                f"{node} restarted from its retained state (start {starts}): "
                                f"{signals.get('Reports')} reports, {signals.get('Fires')} Fires acted on")
        if node in self.lost_memory:
            return
        if fresh and node in self.heard_from:
            why = f"{node} restarted without its retained state"
        elif not fresh and int(signals.get("Fires", 0)) and not self.coordinator.fired_any:
            why = f"the system controller has no record of the Fires {node} acted on"
        else:
            return
        self.lost_memory[node] = why
        self._hold(now, f"{why}: the rounds of {node} and the coordinator no longer match; stop the "
                   "cell's controllers, run `plcnet home`, start them again")

    def _check_counts(self, now: float, node: str, reports: int, fires: int) -> None:
        """A heartbeat's counts against ours: ask again for lost reports, send lost Fires again."""
        if (self.reports_received[node] - reports) % 256:
            self.reports_received[node] = reports  # the repeated reports will count from here
            self._ask_reports(now, node, reports, RESYNC_LIMIT, f"{node} lost a report: asked again")
        elif node in self.resync_asked:
            asked, beats, left = self.resync_asked[node]
            if reports != asked:  # it sent its reports again
                del self.resync_asked[node]
            elif beats + 1 < RESYNC_WAIT_HEARTBEATS:
                self.resync_asked[node] = (asked, beats + 1, left)
            elif left:  # no answer: the ask (or the bus) may have lost it
                self._ask_reports(now, node, reports, left - 1, f"{node} did not answer: asked again")
            else:  # nothing pending there, or its silence or counts will tell
                del self.resync_asked[node]
        # A heartbeat may leave before its node has read a Fire, so only the Fires that were
        # already sent when the previous heartbeat came in must all be counted by this one.
        due, self.fires_at_beat[node] = self.fires_at_beat[node], self.fires_sent[node]
        lost = (due - fires) % 256
        if not lost:
            self.refired[node].clear()
            self.exhausted_at.pop(node, None)
            return
        if lost > (self.fires_sent[node] - fires) % 256 or node in self.lost_memory:
            return
        # Which ones it missed is not said (it may have acted on later ones): send the recent
        # ones again; a participant ignores a Fire it has acted on, so extras change nothing.
        # Each at most REFIRE_LIMIT times: a node that does not take them is held, not flooded.
        recent = list(self.fire_log[node])
        end = len(recent) - (self.fires_sent[node] - due)
        budget = self.refired[node]
        again = [(gid, seq) for _, gid, seq in recent[max(0, end - lost - REFIRE_MARGIN):end]
                 if budget[(gid, seq)] < REFIRE_LIMIT]
        if not again:
            # Quiet from here. Fires still on their way (a busy disk delays what a scan sends
            # behind its retained state) come in and the counts match again; a node that still
            # misses them GIVE_UP_HEARTBEATS later holds the cell.
            since = self.exhausted_at.setdefault(node, now)
            if now - since >= GIVE_UP_HEARTBEATS * self.heartbeat_s and node not in self.faulted:
                self.faulted.add(node)  # an operator's reset clears it and sends them again
                self._hold(now, f"{node} still misses {lost} Fire(s), each sent again {REFIRE_LIMIT} "
                           "times")
            return
        for gid, seq in again:
            budget[(gid, seq)] += 1
            self.send(self._fire_name, {"GlobalId": self.numbers[gid], "Sequence": seq})
            self.observer.event(now, "refire", self.name, f"{gid} sent again to {node}")

    def _ask_reports(self, now: float, node: str, reports: int, left: int, text: str) -> None:
        """Ask `node` to send its pending reports again (Resync), and wait for its answer."""
        self.send(self._resync_name, {"Node": self.node_ids[node]})
        self.observer.event(now, "resync", self.name, text)
        self.resync_asked[node] = (reports % 256, 0, left)

    def _arbitrate(self, ready: list[str]) -> list[str]:
        """A maximal set of ready global transitions that do not conflict, by the cell's rules."""
        chosen: list[str] = []
        with_part = [g for g in ready if SYSTEM in self.coordinator.specs[g].participants]
        without = [g for g in ready if g not in with_part]
        candidates = [self.coordinator.specs[g].part(SYSTEM) for g in with_part]
        ordered: list[str] = []
        while candidates:
            best = self.engine.choose(candidates)
            if best is None:
                break
            candidates.remove(best)
            ordered.append(self._system_parts[best])
        for gid in ordered + without:
            if all(not self.coordinator.conflict(gid, other) for other in chosen):
                chosen.append(gid)
        return chosen

    def _fire(self, gid: str) -> None:
        spec = self.coordinator.specs[gid]
        seq = self.coordinator.fired(gid)
        self.send(self._fire_name, {"GlobalId": spec.number, "Sequence": seq})
        now = self.now()
        for machine in spec.machines:
            self.fires_sent[machine] += 1
            self.fire_log[machine].append((now, gid, seq))
        self.global_firings += 1
        if SYSTEM in spec.participants:
            self.fired(commit(self.engine, spec.part(SYSTEM)), gid)
        else:
            self.observer.event(self.now(), "global", self.name, f"{gid} fired", gid=gid)

    # -- health ------------------------------------------------------------------------------

    def _watch(self, now: float) -> None:
        """Silence of a node that was up is a hold; a node never heard from is not up yet.

        A cell's processes start in any order (systemd starts them in parallel): until a node's
        first heartbeat nothing involving it can fire anyway (it has reported nothing), so the
        system waits for it instead of holding the cell. A restarted system knows which machines
        were up before (`up_before`): one of them not heard since the restart is silent from it.
        """
        limit = SILENT_HEARTBEATS * self.heartbeat_s
        for machine in self.machines:
            seen = self.last_seen.get(machine)
            if seen is None and machine in self.up_before:
                seen = self.started_at
            if seen is None:
                if machine not in self.waiting and now - self.started_at > limit:
                    self.waiting.add(machine)
                    self.observer.event(now, "waiting", self.name, f"waiting for {machine} to come up")
                continue
            if machine in self.waiting:
                self.waiting.discard(machine)
                self.observer.event(now, "up", self.name, f"{machine} is up")
            silent = now - seen > limit
            if silent and machine not in self.down:
                self.down.add(machine)
                since = "" if machine in self.last_seen else " (not heard since this controller restarted)"
                self._hold(now, f"{machine} silent for {now - seen:.3f} s{since}")
            elif not silent and machine in self.down:
                self.down.discard(machine)
                self.observer.event(now, "back", self.name, f"{machine} is back")

    def fault(self, code: str, text: str, **fields: str) -> None:
        """The coordinator in fault fires nothing more: the cell holds, visibly and on record."""
        if self.state is NodeState.FAULT:
            return
        super().fault(code, text, **fields)
        self._hold(self.now(), f"system fault {code}: {text}")

    def _faulted(self, now: float, node: str, text: str) -> None:
        if node not in self.faulted:
            self.faulted.add(node)
            self._hold(now, f"{node} {text}")

    def _hold(self, now: float, reason: str) -> None:
        self.observer.event(now, "hold", self.name, reason)
        if self.hold_reason is None:
            self.hold_reason = reason
            if self.state is NodeState.RUN:
                self.state = NodeState.HOLD
            self.run_heartbeat()

    def _reset(self, now: float) -> None:
        """Clear the hold once every node is back and none reports a fault."""
        self.reset_requested = False
        healthy = not self.down and all(
            self.node_state.get(m) in (NodeState.RUN, None) for m in self.machines
        )
        if self.lost_memory:
            why = "; ".join(self.lost_memory.values())
            self.observer.event(now, "reset", self.name, f"reset refused: {why}")
            return
        if not healthy:
            self.observer.event(now, "reset", self.name, "reset refused: nodes still down or faulted")
            return
        self.faulted.clear()
        for budget in self.refired.values():
            budget.clear()
        self.exhausted_at.clear()
        self.hold_reason = None
        if self.state in (NodeState.HOLD, NodeState.FAULT):
            self.state = NodeState.RUN
        self.observer.event(now, "resume", self.name, "hold cleared, cell resumes")
