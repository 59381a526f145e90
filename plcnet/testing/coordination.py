"""The global transitions of a recorded run, checked from the bus alone.

What the controllers log about themselves is not evidence; the frames on the wire are. This reads
a recording's `/can/frames`, decodes them with the DBC attached to the recording (the cell's
generated DBC, E2E checks included), and checks the coordination protocol against the cell's
coordinator table:

- coordinated: a round of G is one `Sequence` number; the coordinator's first Fire of a round
  comes after an enabled Report of that round from every machine participant; rounds follow one
  another (1, 2, ... 255, 1, ...), a Fire again for the round just fired is a re-send (counted),
  anything else is out of sequence; a participant reports the next round only after the Fire of
  the previous one (so it fired its part at most once per round); and each participant's heartbeat
  `Fires` count never exceeds the Fires sent before it and never lags behind those sent before
  its previous heartbeat (so it acted on every Fire exactly once);
- direct (two machines, Fig. 8): per round one request from the initiator to the responder (sent
  again only after the retry time without a reply) and exactly one reply, after the request.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import cantools

from plcnet.control.plan import SYSTEM, CellPlan, GlobalSpec, Via
from plcnet.control.protocol import next_seq
from plcnet.fieldbus import Endpoint, Frame, Function, function_of, system_message
from plcnet.fieldbus.secoc import Authenticator
from plcnet.trace.reader import TraceReader

FIRE = system_message(Function.FIRE)


@dataclass
class CoordinationCounts:
    """What the bus showed, per kind: rounds fired, frames sent, re-sends."""

    rounds: Counter[str] = field(default_factory=Counter)  # gid -> rounds
    reports: int = 0
    fires: int = 0
    refires: int = 0
    requests: int = 0
    repeated_requests: int = 0
    replies: int = 0
    heartbeats: int = 0
    rejected: Counter[str] = field(default_factory=Counter)  # reason -> frames failing E2E checks


@dataclass
class _Coordinated:
    spec: GlobalSpec
    fired: int = 0  # the last round fired (0: none)
    reported: dict[str, float] = field(default_factory=dict)  # machine -> time of its report


@dataclass
class _Direct:
    spec: GlobalSpec
    fired: int = 0
    requested: int | None = None  # the round requested and not answered yet
    requested_at: float = 0.0


def recording_database(reader: TraceReader, cell_name: str) -> cantools.database.can.Database:
    """The cell's generated DBC as attached to the recording."""
    text = reader.attachment(f"dbc/{cell_name}.generated.dbc").data.decode()
    return cantools.database.load_string(text, database_format="dbc")


class _Checker:
    def __init__(self, plan: CellPlan, retry_s: float) -> None:
        self.plan = plan
        self.retry_s = retry_s
        self.by_number = plan.by_number()
        self.node_ids = {c.name: c.node_id for c in plan.controllers}
        self.coordinated = {g.gid: _Coordinated(g) for g in plan.globals if g.via is Via.COORDINATOR}
        self.direct = {g.gid: _Direct(g) for g in plan.globals if g.via is Via.DIRECT}
        self.machines = {c.name for c in plan.controllers if c.name != SYSTEM}
        self.problems: list[str] = []
        self.counts = CoordinationCounts()
        # Per machine: how many Fires it must act on went out so far; its last heartbeat's
        # (time, raw count, unwrapped count, Fires out before it).
        self.fires_to: Counter[str] = Counter()
        self.beat: dict[str, tuple[float, int, int, int]] = {}

    def problem(self, text: str) -> None:
        if len(self.problems) < 20:
            self.problems.append(text)

    def frame(self, time: float, frame: Frame) -> None:
        function = function_of(frame.name)
        if function is Function.REPORT:
            self.report(time, frame)
        elif frame.name == FIRE:  # the coordinator's; no other node sends a Fire
            self.fire(time, frame)
        elif function is Function.SYNC:
            self.sync(time, frame)
        elif function is Function.HEARTBEAT and frame.sender in self.machines:
            self.heartbeat(time, frame)

    # -- coordinated -------------------------------------------------------------------------

    def _spec(self, time: float, what: str, number: int) -> GlobalSpec | None:
        spec = self.by_number.get(number)
        if spec is None:
            self.problem(f"{time:.3f} s: {what} for GlobalId {number}, which the coordinator table lacks")
        return spec

    def report(self, time: float, frame: Frame) -> None:
        self.counts.reports += 1
        signals = frame.signals
        spec = self._spec(time, f"{frame.sender} Report", int(signals["GlobalId"]))
        if spec is None:
            return
        sender, seq = frame.sender, int(signals["Sequence"])
        state = self.coordinated.get(spec.gid)
        if state is None or sender not in spec.machines:
            self.problem(f"{time:.3f} s: {sender} reported {spec.gid} ({spec.via.value}, "
                         f"participants {', '.join(spec.participants)})")
            return
        if signals["State"] != "enabled":
            self.problem(f"{time:.3f} s: {sender} withdrew its report of {spec.gid} round {seq}")
            state.reported.pop(sender, None)
            return
        expected = next_seq(state.fired)
        if seq == expected:
            state.reported.setdefault(sender, time)
        elif seq != state.fired:  # the round just fired again: it missed the Fire (a re-send comes)
            self.problem(f"{time:.3f} s: {sender} reported {spec.gid} round {seq}, but the next "
                         f"round is {expected}")

    def fire(self, time: float, frame: Frame) -> None:
        self.counts.fires += 1
        seq = int(frame.signals["Sequence"])
        spec = self._spec(time, "Fire", int(frame.signals["GlobalId"]))
        if spec is None:
            return
        state = self.coordinated.get(spec.gid)
        if state is None:
            self.problem(f"{time:.3f} s: Fire for {spec.gid}, a direct synchronization")
            return
        if seq == state.fired and seq != 0:
            self.counts.refires += 1
            return
        if seq != next_seq(state.fired):
            self.problem(f"{time:.3f} s: Fire {spec.gid} round {seq} out of sequence "
                         f"(last fired {state.fired})")
            return
        missing = [m for m in spec.machines if m not in state.reported]
        if missing:
            self.problem(f"{time:.3f} s: Fire {spec.gid} round {seq} before the report of "
                         f"{', '.join(missing)}")
        state.fired = seq
        state.reported.clear()
        self.counts.rounds[spec.gid] += 1
        for machine in spec.machines:
            self.fires_to[machine] += 1

    def heartbeat(self, time: float, frame: Frame) -> None:
        """Fires are counted in the order frames went out (a Fire and the heartbeat counting it
        may carry the same time stamp)."""
        self.counts.heartbeats += 1
        machine = frame.sender
        raw = int(frame.signals["Fires"])
        before = self.beat.get(machine)
        total = raw if before is None else before[2] + (raw - before[1]) % 256
        sent = self.fires_to[machine]
        due = 0 if before is None else before[3]
        if total > sent:
            self.problem(f"{time:.3f} s: {machine}'s heartbeat counts {total} Fires acted on, "
                         f"{sent} were sent to it")
        elif total < due:
            self.problem(f"{time:.3f} s: {machine}'s heartbeat counts {total} Fires acted on, "
                         f"{due} were sent to it before its previous heartbeat")
        self.beat[machine] = (time, raw, total, sent)

    # -- direct ------------------------------------------------------------------------------

    def sync(self, time: float, frame: Frame) -> None:
        signals = frame.signals
        kind = signals["Kind"]
        if kind not in ("request", "reply"):
            return
        spec = self._spec(time, f"{frame.sender} Sync", int(signals["SyncId"]))
        if spec is None:
            return
        state = self.direct.get(spec.gid)
        if state is None:
            self.problem(f"{time:.3f} s: {frame.sender} Sync for {spec.gid}, a coordinated transition")
            return
        initiator, responder = spec.machines
        seq = int(signals["Sequence"])
        if kind == "request":
            self.counts.requests += 1
            self._request(time, state, frame.sender, initiator, responder, int(signals["Peer"]), seq)
        else:
            self.counts.replies += 1
            self._reply(time, state, frame.sender, initiator, responder, int(signals["Peer"]), seq)

    def _request(self, time: float, state: _Direct, sender: str, initiator: str, responder: str,
                 peer: int, seq: int) -> None:
        gid = state.spec.gid
        if sender != initiator or peer != self.node_ids[responder]:
            self.problem(f"{time:.3f} s: {gid} request from {sender} to node {peer}, expected "
                         f"{initiator} to {responder} (node {self.node_ids[responder]})")
            return
        if seq == next_seq(state.fired):
            if state.requested == seq:
                self.counts.repeated_requests += 1
                waited = time - state.requested_at
                if waited < self.retry_s - 1e-6:
                    self.problem(f"{time:.3f} s: {gid} round {seq} requested again after "
                                 f"{waited:.3f} s (retry after {self.retry_s:g} s)")
            state.requested, state.requested_at = seq, time
        elif seq == state.fired:
            self.counts.repeated_requests += 1  # our reply was lost: asked again
        else:
            self.problem(f"{time:.3f} s: {gid} request for round {seq}, the next is {next_seq(state.fired)}")

    def _reply(self, time: float, state: _Direct, sender: str, initiator: str, responder: str,
               peer: int, seq: int) -> None:
        gid = state.spec.gid
        if sender != responder or peer != self.node_ids[initiator]:
            self.problem(f"{time:.3f} s: {gid} reply from {sender} to node {peer}, expected "
                         f"{responder} to {initiator}")
            return
        if state.requested != seq:
            again = " again" if seq == state.fired else ""
            self.problem(f"{time:.3f} s: {gid} reply{again} for round {seq} without its request")
            return
        state.fired, state.requested = seq, None
        self.counts.rounds[gid] += 1

    def finish(self) -> None:
        never = [g.gid for g in self.plan.globals if not self.counts.rounds[g.gid]]
        if never:
            self.problem(f"never fired: {', '.join(never)}")


def frame_problems(
    frames: Iterable[tuple[float, Frame]], plan: CellPlan, retry_s: float = 1.0, every_gid: bool = True
) -> tuple[list[str], CoordinationCounts]:
    """The protocol problems of decoded frames in the order they went out (time, frame);
    `every_gid`: a global transition that never fired is a problem too."""
    checker = _Checker(plan, retry_s)
    for time, frame in frames:
        checker.frame(time, frame)
    if every_gid:
        checker.finish()
    return checker.problems, checker.counts


def coordination_problems(
    path: str | Path, plan: CellPlan, retry_s: float = 1.0, key: bytes | None = None
) -> tuple[list[str], CoordinationCounts]:
    """Every way the recorded frames break the protocols (empty when none), and what they showed.

    `plan` supplies the coordinator table (participants, via, parts) and the node ids; every
    frame comes from the recording, decoded (E2E checks included) with the DBC attached to it.
    `key`: the cell's key, for a secured run's frames (their MACs checked, each identifier's
    freshness rising; a frame that fails is counted as rejected, not taken as the protocol's).
    """
    reader = TraceReader(path)
    endpoint = Endpoint(recording_database(reader, plan.cell.name))
    if key is not None:
        endpoint.secure(Authenticator(key, clock=lambda: 0))
    rejected: Counter[str] = Counter()

    def decoded() -> Iterator[tuple[float, Frame]]:
        for message in reader.frames():
            item = endpoint.decode(message)
            if isinstance(item, Frame):
                yield message.timestamp, item
            else:
                rejected[str(item.reason)] += 1

    problems, counts = frame_problems(decoded(), plan, retry_s)
    counts.rejected = rejected
    if reader.truncation is not None:
        problems.append(reader.truncation.line())
    return problems, counts
