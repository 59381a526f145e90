"""The global-transition protocols as pure state machines (no bus, no clock, no engine).

Coordinated global transitions (paper §4): every participant that finds its part enabled reports
it once and reserves the part's tokens; when every participant has reported for the same firing
sequence number, the coordinator sends one Fire and every participant fires its part. A
participant never withdraws a report on its own: a report is a promise, kept until Fire or
Release. Sequence numbers make a lost, repeated or stale frame harmless:

- a Fire whose sequence number is not the one a participant reported for is ignored (a duplicate
  or a stale one), so no part fires twice;
- a report that arrives for a firing the coordinator has already done means that participant
  missed the Fire: the coordinator sends that Fire again (idempotent), so no firing stays partial;
- a lost report or a lost Fire costs nothing while nothing is lost: every heartbeat carries how
  many Report frames its node has sent and how many Fires it has acted on, the coordinator
  compares them with what it received and sent, and asks for the reports again (Resync) or sends
  the missing Fires again. A global transition costs one frame per machine participant plus the
  Fire, and no more.

Direct synchronisation (Fig. 8) between two machine controllers needs no coordinator: the
initiator reports to its peer with a request and reserves; the responder, once its part is
enabled too, fires and replies; the initiator fires on the reply. The same sequence numbers make
requests and replies idempotent; a request without a reply is repeated after `retry_s`.

Both sides drop a report when a conflicting part of the same participant fired (their parts share
an input place); the rule is structural, so participant and coordinator always agree.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Any

from plcnet.control.plan import SYSTEM, GlobalSpec, Via
from plcnet.net.model import Net

SEQ_MODULO = 256


def next_seq(seq: int) -> int:
    """Sequence numbers run 1..255 and wrap to 1 (0 means "never fired")."""
    return seq % (SEQ_MODULO - 1) + 1


def conflicting_parts(net: Net, parts: Mapping[str, str]) -> dict[str, frozenset[str]]:
    """For each gid with a part in `net`, the other gids whose parts share an input place."""
    inputs = {gid: set(net.transition(t).input_places) for gid, t in parts.items()}
    return {
        gid: frozenset(other for other in parts if other != gid and inputs[gid] & inputs[other])
        for gid in parts
    }


@dataclass
class Pending:
    seq: int
    since: float


class ParticipantSide:
    """A machine controller's side of the coordinated and the direct protocols."""

    def __init__(self, name: str, net: Net, specs: Iterable[GlobalSpec], retry_s: float) -> None:
        self.name = name
        self.retry_s = retry_s
        self.specs = {s.gid: s for s in specs if name in s.participants}
        self.parts = {gid: s.part(name) for gid, s in self.specs.items()}
        self.conflicts = conflicting_parts(net, self.parts)
        self.fired_seq: dict[str, int] = dict.fromkeys(self.specs, 0)
        self.pending: dict[str, Pending] = {}  # reported (coordinated) or requested (direct)
        self.requests: dict[str, int] = {}  # direct, responder side: the peer's latest request

    def retained(self) -> dict[str, Any]:
        """Rounds fired, reports and requests out, the peer's requests (`plcnet.control.retain`)."""
        return {"fired_seq": dict(self.fired_seq),
                "pending": {gid: p.seq for gid, p in self.pending.items()},
                "requests": dict(self.requests)}

    def restore(self, state: Mapping[str, Any], now: float) -> None:
        """Continue from `retained()`; a pending direct request is repeated `retry_s` after `now`."""
        fired = {str(gid): int(seq) for gid, seq in state["fired_seq"].items()}
        unknown = (set(fired) | set(state["pending"]) | set(state["requests"])) - set(self.specs)
        if unknown:
            raise ValueError(f"global transitions {sorted(unknown)} are not {self.name}'s")
        self.fired_seq.update(fired)
        self.pending = {str(gid): Pending(int(seq), now) for gid, seq in state["pending"].items()}
        self.requests = {str(gid): int(seq) for gid, seq in state["requests"].items()}

    @property
    def fired_any(self) -> bool:
        """Whether any part of a global transition fired here since this memory began."""
        return any(self.fired_seq.values())

    def role(self, gid: str) -> str:
        """"participant", "initiator" or "responder"."""
        spec = self.specs[gid]
        if spec.via is Via.COORDINATOR:
            return "participant"
        return "initiator" if spec.machines[0] == self.name else "responder"

    def peer(self, gid: str) -> str:
        machines = self.specs[gid].machines
        return machines[1] if machines[0] == self.name else machines[0]

    @property
    def reserved(self) -> set[str]:
        """The parts whose tokens are promised: no conflicting local transition may take them."""
        return {self.parts[gid] for gid in self.pending}

    @property
    def all_parts(self) -> set[str]:
        return set(self.parts.values())

    def to_announce(self, fireable: Iterable[str], now: float) -> list[tuple[str, int]]:
        """(gid, seq) for every report or request to send now: new ones, and direct retries."""
        fireable = set(fireable)
        out: list[tuple[str, int]] = []
        for gid, part in self.parts.items():
            if self.role(gid) == "responder":
                continue
            pending = self.pending.get(gid)
            if pending is None:
                if part in fireable:
                    seq = next_seq(self.fired_seq[gid])
                    self.pending[gid] = Pending(seq, now)
                    out.append((gid, seq))
            elif self.role(gid) == "initiator" and now - pending.since >= self.retry_s:
                pending.since = now
                out.append((gid, pending.seq))
        return out

    def retries_due(self) -> list[float]:
        """When each direct request still without its reply is sent again (`to_announce`)."""
        return [p.since + self.retry_s for gid, p in self.pending.items() if self.role(gid) == "initiator"]

    def pending_reports(self) -> list[tuple[str, int]]:
        """(gid, seq) of every coordinated report still waiting for its Fire (for a Resync)."""
        return [(gid, p.seq) for gid, p in self.pending.items() if self.role(gid) == "participant"]

    def on_fire(self, gid: str, seq: int) -> str | None:
        """The part to fire for a Fire (or a direct Reply), or None when it is not ours to fire."""
        pending = self.pending.get(gid)
        if pending is None or pending.seq != seq:
            return None
        return self._fired(gid)

    def on_release(self, gid: str, seq: int) -> bool:
        pending = self.pending.get(gid)
        if pending is not None and pending.seq == seq:
            del self.pending[gid]
            return True
        return False

    def on_request(self, gid: str, seq: int) -> bool:
        """A direct request from the peer; True when it asks again for a firing already done."""
        if gid not in self.specs:
            return False
        if seq == self.fired_seq[gid]:
            return True  # our reply was lost: answer again
        if seq == next_seq(self.fired_seq[gid]):
            self.requests[gid] = seq
        return False

    def responder_ready(self, fireable: Iterable[str]) -> list[tuple[str, int]]:
        """Direct parts we answer now: requested for the next firing, and enabled here."""
        fireable = set(fireable)
        ready = []
        for gid, seq in sorted(self.requests.items()):
            if self.parts[gid] in fireable and seq == next_seq(self.fired_seq[gid]):
                ready.append((gid, seq))
        return ready

    def responded(self, gid: str) -> str:
        self.requests.pop(gid, None)
        return self._fired(gid)

    def _fired(self, gid: str) -> str:
        self.fired_seq[gid] = next_seq(self.fired_seq[gid])
        self.pending.pop(gid, None)
        for other in self.conflicts[gid]:
            self.pending.pop(other, None)
        return self.parts[gid]


class CoordinatorSide:
    """The coordinator's production rules: IF every participant reported G THEN fire G."""

    def __init__(self, specs: Iterable[GlobalSpec], nets: Mapping[str, Net]) -> None:
        self.specs = {s.gid: s for s in specs if s.via is Via.COORDINATOR}
        self.order = list(self.specs)
        self.fired_seq: dict[str, int] = dict.fromkeys(self.specs, 0)
        self.reports: dict[str, dict[str, int]] = {gid: {} for gid in self.specs}
        # Per participant: which gids' parts conflict there.
        self.conflicts: dict[str, dict[str, frozenset[str]]] = {}
        for name, net in nets.items():
            parts = {g: s.part(name) for g, s in self.specs.items() if name in s.participants}
            self.conflicts[name] = conflicting_parts(net, parts)

    def retained(self) -> dict[str, Any]:
        """Rounds fired and reports taken (`plcnet.control.retain`)."""
        return {"fired_seq": dict(self.fired_seq),
                "reports": {gid: dict(r) for gid, r in self.reports.items() if r}}

    def restore(self, state: Mapping[str, Any]) -> None:
        fired = {str(gid): int(seq) for gid, seq in state["fired_seq"].items()}
        unknown = (set(fired) | set(state["reports"])) - set(self.specs)
        if unknown:
            raise ValueError(f"global transitions {sorted(unknown)} are not coordinated here")
        self.fired_seq.update(fired)
        for gid, reports in state["reports"].items():
            self.reports[gid] = {str(p): int(seq) for p, seq in reports.items()}

    @property
    def fired_any(self) -> bool:
        return any(self.fired_seq.values())

    def on_report(self, gid: str, participant: str, seq: int, enabled: bool) -> str:
        """Take a report; returns "ok", "refire" (the participant missed our Fire) or "stale"."""
        spec = self.specs.get(gid)
        if spec is None or participant not in spec.machines:
            return "stale"
        expected = next_seq(self.fired_seq[gid])
        if seq == expected:
            if enabled:
                self.reports[gid][participant] = seq
            else:
                self.reports[gid].pop(participant, None)
            return "ok"
        if seq == self.fired_seq[gid] and enabled:
            return "refire"
        return "stale"

    def ready(self, system_fireable: set[str], down: set[str]) -> list[str]:
        """Gids whose every machine participant reported, whose system part (if any) is
        fireable, and none of whose participants is down or faulted."""
        ready = []
        for gid in self.order:
            spec = self.specs[gid]
            if not down.isdisjoint(spec.participants):
                continue
            if SYSTEM in spec.participants and spec.part(SYSTEM) not in system_fireable:
                continue
            if all(m in self.reports[gid] for m in spec.machines):
                ready.append(gid)
        return ready

    def conflict(self, a: str, b: str) -> bool:
        shared = set(self.specs[a].participants) & set(self.specs[b].participants)
        return any(b in self.conflicts.get(p, {}).get(a, ()) for p in shared)

    def fired(self, gid: str) -> int:
        """Record a firing; returns its sequence number. Drops reports it made stale."""
        seq = next_seq(self.fired_seq[gid])
        self.fired_seq[gid] = seq
        self.reports[gid].clear()
        for participant in self.specs[gid].participants:
            for other in self.conflicts.get(participant, {}).get(gid, ()):
                self.reports[other].pop(participant, None)
        return seq
