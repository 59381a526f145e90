"""The checks of every level (paper §3: boundedness, liveness, freedom from deadlock,
conservativeness of resources, reversibility), on top of `plcnet.net.analysis`.

A machine's busy resource place is a guard: marked, it blocks the start of the machine's next
run of operations (axiom 1), which is what it is for. So every level that has such a place is
analysed with it as a guard place: its contacts are reported apart and do not fail the check.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

from plcnet.cell import SYSTEM
from plcnet.cell.model import Cell, ResourcePolarity
from plcnet.design.conceptual import waiting_places
from plcnet.net.analysis import Contact, Report, analyse, is_conservative
from plcnet.net.model import Net

if TYPE_CHECKING:
    from plcnet.design.refine import Design

Weights = Mapping[str, int]


@dataclass(frozen=True)
class Conservation:
    """Whether the weighted token sum over `weights` stays constant (a resource is never lost)."""

    label: str
    weights: tuple[tuple[str, int], ...]
    holds: bool


@dataclass(frozen=True)
class LevelCheck:
    """The analysis of one net of the design, in the terms `plcnet check` prints."""

    level: str
    report: Report
    conservation: tuple[Conservation, ...] = ()
    guards: tuple[tuple[str, str], ...] = ()  # (place, label) analysed as guard places

    def guard_label(self, place: str) -> str:
        return dict(self.guards).get(place, place)

    @property
    def contacts(self) -> tuple[Contact, ...]:
        """Transitions blocked by a marked guard place: by design, not a failure."""
        return self.report.contacts

    @property
    def safe_and_live(self) -> bool:
        return bool(self.report.complete and self.report.safe and self.report.live)

    @property
    def passed(self) -> bool:
        return bool(
            self.report.passed and self.report.reversible and all(c.holds for c in self.conservation)
        )

    def problem(self) -> str:
        """The first thing wrong, as one line (empty when nothing is)."""
        r = self.report
        if not r.complete:
            return f"the state space exceeds {r.state_limit} states"
        if not r.safe:
            where = f" after {' '.join(r.unsafe.path) or 'the start'}" if r.unsafe else ""
            what = f"firing {r.unsafe.transition!r} puts a second token into {r.unsafe.place!r}" if (
                r.unsafe and r.unsafe.transition) else "a place gets a second token"
            return f"not safe: {what}{where}"
        if r.deadlocks:
            path = " ".join(r.deadlock_path or ())
            return f"{r.deadlocks} deadlock(s), the first after {path or 'the start'}"
        if not r.live:
            dead = ", ".join(r.dead_transitions or ())
            return f"not live{': dead transitions ' + dead if dead else ''}"
        if not r.reversible:
            return "not reversible: the initial marking cannot always be reached again"
        for c in self.conservation:
            if not c.holds:
                return f"resource not conserved: {c.label}"
        return ""

    def to_json(self) -> dict:
        r = self.report
        return {
            "level": self.level,
            "net": r.net,
            "places": r.places,
            "transitions": r.transitions,
            "states": r.states,
            "edges": r.edges,
            "safe": r.safe,
            "deadlocks": r.deadlocks,
            "live": r.live,
            "reversible": r.reversible,
            "conservative": {c.label: c.holds for c in self.conservation},
            "passed": self.passed,
            "problem": self.problem() or None,
            "guards": dict(self.guards),
            "contacts": [{**c.to_json(), "label": self.guard_label(c.place)} for c in self.contacts],
        }


def check_net(
    level: str,
    net: Net,
    groups: Sequence[tuple[str, Weights]] = (),
    guards: Mapping[str, str] | None = None,
) -> LevelCheck:
    """Analyse one net; `guards` (place -> label) may name places other levels have, only the
    net's own are used."""
    present = tuple((place, label) for place, label in (guards or {}).items() if place in net.place_index)
    report = analyse(net, invariants=False, guards=[place for place, _ in present])
    if not report.complete:
        return LevelCheck(level, report, guards=present)
    conservation = tuple(
        Conservation(label, tuple(weights.items()), is_conservative(net, weights, report))
        for label, weights in groups
    )
    return LevelCheck(level, report, conservation, present)


def guard_places(cell: Cell) -> dict[str, str]:
    """The busy resource places (place -> "R busy"): named as the conceptual net names them, and
    kept under that name in the detailed and the system's local net."""
    n = len(cell.operations)
    return {
        str(n + j + 1): f"{machine.name} {machine.resource.value}"
        for j, machine in enumerate(cell.machines)
        if machine.resource is ResourcePolarity.BUSY
    }


def resource_groups(design: Design, level: str, participant: str | None = None) -> list[tuple[str, Weights]]:
    """The place sets whose weighted token sum must stay constant at each level.

    Conceptual (and the system's net): a free resource place plus the subtask places of the
    operations that use the machine holds one token; a busy one equals their sum. A waiting place
    of a pause where the workplace's owner stays taken counts for the owner like a subtask place.
    Detailed and local nets: each machine's places (its idle place included) hold exactly one token.
    """
    cell = design.cell
    if level in ("conceptual", "task") or participant == SYSTEM:
        if level == "task":
            return [("workpiece", dict.fromkeys((p.name for p in design.task.places), 1))]
        n = len(cell.operations)
        waits = waiting_places(cell)
        groups: list[tuple[str, Weights]] = []
        for j, machine in enumerate(cell.machines):
            sign = 1 if machine.resource is ResourcePolarity.FREE else -1
            weights = {str(n + j + 1): 1}
            for i, op in enumerate(cell.operations):
                if machine.name in op.machines:
                    weights[str(i + 1)] = sign
            for wait in waits:
                if wait.held and wait.owner == machine.name:
                    weights[wait.place] = sign
            groups.append((f"{machine.name} {machine.resource.value}", weights))
        return groups
    machines = [participant] if participant else list(cell.machine_names)
    return [
        (f"{m} places", {p: 1 for p, owner in design.owners.items() if owner == m})
        for m in machines
        if m in design.local
    ]


def check_design(design: Design) -> tuple[LevelCheck, ...]:
    """Every level of the design analysed: task, conceptual, detailed and each local net, busy
    resource places as guards wherever they are."""
    guards = guard_places(design.cell)
    kept = {place: label for place, label in guards.items() if design.owners.get(place) == SYSTEM}
    checks = [
        check_net("task", design.task, resource_groups(design, "task")),
        check_net("conceptual", design.conceptual, resource_groups(design, "conceptual"), guards),
        check_net("detailed", design.detailed, resource_groups(design, "detailed"), kept),
    ]
    for who, net in design.local.items():
        groups = resource_groups(design, "local", who)
        checks.append(check_net(f"local {who}", net, groups, kept if who == SYSTEM else None))
    return tuple(checks)
