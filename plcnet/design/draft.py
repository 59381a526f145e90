"""A net under refinement: like `Net`, but every place knows the component that owns it and every
gate the component whose controller reads it, so the finished net can be partitioned (§4).

`close` adds each machine's idle place (paper Fig. 10: "wait for the next request through
conflicting transitions") and, for machines with a rest command, the place where it goes home:
a transition where a machine's places start takes its idle token, one where they stop gives it
back. Each machine is then a one-token state machine, which keeps the net safe.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, replace
from typing import Any

from plcnet.cell.participants import SYSTEM as SYSTEM  # re-exported: the design layer's modules use it
from plcnet.net.model import (
    Arbitration,
    Arc,
    Command,
    ConflictRule,
    Gate,
    GateKind,
    Net,
    Place,
    Transition,
)


@dataclass(frozen=True)
class Refinement:
    """A place still to be replaced by the library net `library` (filled in from `context`)."""

    library: str
    context: tuple[tuple[str, Any], ...]
    chain: tuple[str, ...]  # the library nets above it, to find cycles
    file: str
    where: str
    operation: str

    @property
    def context_dict(self) -> dict[str, Any]:
        return dict(self.context)


@dataclass(frozen=True)
class DraftPlace:
    name: str
    owner: str  # a machine name or SYSTEM
    label: str = ""
    tokens: int = 0
    commands: tuple[Command, ...] = ()
    refinement: Refinement | None = None
    operation: str = ""


@dataclass(frozen=True)
class OwnedGate:
    gate: Gate
    owner: str


@dataclass(frozen=True)
class DraftTransition:
    name: str
    inputs: tuple[str, ...]
    outputs: tuple[str, ...]
    gates: tuple[OwnedGate, ...] = ()
    label: str = ""
    operation: str = ""


@dataclass(frozen=True)
class MachineRole:
    """What the closure needs of a machine: its rest command and its arbitration rule."""

    name: str
    rest: str | None = None
    rule: Arbitration = Arbitration.ORDER
    operations: tuple[str, ...] = ()  # the rule's order; empty: task order


@dataclass(frozen=True)
class Draft:
    name: str
    places: tuple[DraftPlace, ...]
    transitions: tuple[DraftTransition, ...]
    machines: tuple[MachineRole, ...] = ()
    arbitration: tuple[ConflictRule, ...] = ()
    priorities: tuple[tuple[str, int], ...] = ()
    label: str = ""

    def place(self, name: str) -> DraftPlace:
        for place in self.places:
            if place.name == name:
                return place
        raise KeyError(name)

    @property
    def owners(self) -> dict[str, str]:
        return {place.name: place.owner for place in self.places}

    def to_net(self) -> Net:
        priority = dict(self.priorities)
        places = [Place(p.name, p.tokens, p.label, p.commands) for p in self.places]
        transitions = [
            Transition(
                t.name,
                tuple(Arc(name) for name in t.inputs),
                tuple(Arc(name) for name in t.outputs),
                tuple(dict.fromkeys(g.gate for g in t.gates)),
                priority.get(t.name, 0),
                t.label,
            )
            for t in self.transitions
        ]
        return Net.build(self.name, places, transitions, self.arbitration, label=self.label)


def idle_place(machine: str) -> str:
    return f"{machine}.idle"


def rest_place(machine: str) -> str:
    return f"{machine}.resting"


def rest_transition(machine: str) -> str:
    return f"{machine}.rested"


def close(draft: Draft) -> Draft:
    """The draft with every machine's idle (and rest) places and their arcs, and the arbitration
    of each idle place's conflicting transitions."""
    owner = draft.owners
    present = {place.owner for place in draft.places}
    machines = [m for m in draft.machines if m.name in present]
    transitions: list[DraftTransition] = []
    for t in draft.transitions:
        inputs, outputs = list(t.inputs), list(t.outputs)
        for machine in machines:
            takes = any(owner[p] == machine.name for p in t.inputs)
            gives = any(owner[p] == machine.name for p in t.outputs)
            if gives and not takes:
                inputs.append(idle_place(machine.name))
            if takes and not gives:
                outputs.append(rest_place(machine.name) if machine.rest else idle_place(machine.name))
        transitions.append(replace(t, inputs=tuple(inputs), outputs=tuple(outputs)))
    places = list(draft.places)
    for machine in machines:
        places.append(
            DraftPlace(idle_place(machine.name), machine.name, f"{machine.name}: waiting for a request", 1)
        )
        if machine.rest:
            places.append(
                DraftPlace(
                    rest_place(machine.name),
                    machine.name,
                    f"{machine.name}: {machine.rest}",
                    commands=(Command.of(machine.name, machine.rest),),
                )
            )
            done = OwnedGate(Gate(f"{machine.name}.done", GateKind.EXTERNAL_PERMISSIVE), machine.name)
            transitions.append(
                DraftTransition(
                    rest_transition(machine.name),
                    (rest_place(machine.name),),
                    (idle_place(machine.name),),
                    (done,),
                    f"{machine.name} ready for the next request",
                )
            )
    closed = replace(draft, places=tuple(places), transitions=tuple(transitions))
    rules, priorities = idle_arbitration(closed, machines)
    return replace(
        closed,
        arbitration=unique_rules(draft.arbitration + rules),
        priorities=merge_priorities(draft.priorities, priorities),
    )


def idle_arbitration(
    draft: Draft, machines: Iterable[MachineRole]
) -> tuple[tuple[ConflictRule, ...], tuple[tuple[str, int], ...]]:
    """One rule per idle place with two or more requests waiting on it, in the machine's order."""
    owner = draft.owners
    rules: list[ConflictRule] = []
    priorities: list[tuple[str, int]] = []
    for machine in machines:
        idle = idle_place(machine.name)
        competing = [t for t in draft.transitions if idle in t.inputs]
        if len(competing) < 2:
            continue

        def operation(t: DraftTransition, who: str = machine.name) -> str:
            """The operation the machine joins at `t`: that of its place after `t`."""
            for name in t.outputs:
                if owner[name] == who:
                    return draft.place(name).operation
            return t.operation

        ordered = order_by_operations(competing, operation, machine.operations)
        rules.append(ConflictRule(tuple(t.name for t in ordered), machine.rule))
        if machine.rule is Arbitration.PRIORITY:
            priorities += [(t.name, len(ordered) - i) for i, t in enumerate(ordered)]
    return tuple(rules), tuple(priorities)


def order_by_operations(items: list[Any], operation_of: Any, order: tuple[str, ...]) -> list[Any]:
    """Items sorted by their operation's position in `order` (unlisted ones after, stable)."""
    rank = {name: i for i, name in enumerate(order)}
    return sorted(items, key=lambda item: rank.get(operation_of(item), len(rank)))


def merge_priorities(*groups: Iterable[tuple[str, int]]) -> tuple[tuple[str, int], ...]:
    """A transition in two priority rules keeps the higher priority."""
    merged: dict[str, int] = {}
    for group in groups:
        for name, value in group:
            merged[name] = max(value, merged.get(name, value))
    return tuple(merged.items())


def unique_rules(rules: Iterable[ConflictRule]) -> tuple[ConflictRule, ...]:
    """Rules over the same set of transitions said twice (resource and idle place) kept once."""
    seen: set[frozenset[str]] = set()
    kept = []
    for rule in rules:
        key = frozenset(rule.transitions)
        if key not in seen:
            seen.add(key)
            kept.append(rule)
    return tuple(kept)
