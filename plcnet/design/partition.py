"""The maximal partition of §4: one local net per active component. Each place goes to the machine
that owns it; a transition goes to every machine with a place on it, with only that machine's
arcs and the gates its controller reads. The system controller gets the conceptual net.
"""

from __future__ import annotations

from dataclasses import dataclass

from plcnet.cell.model import Cell
from plcnet.cell.participants import SYSTEM
from plcnet.design.coordinator import GlobalTransition, via_rule
from plcnet.design.draft import Draft
from plcnet.net.model import Arc, ConflictRule, Net, Place, Transition


@dataclass(frozen=True)
class Partition:
    local: tuple[tuple[str, Net], ...]
    globals: tuple[GlobalTransition, ...]


def participants_of(closed: Draft, conceptual: Net, cell: Cell) -> dict[str, tuple[str, ...]]:
    """Detailed transition -> the controllers whose nets hold it, system first, cell order."""
    owner = closed.owners
    order = {name: i for i, name in enumerate((SYSTEM, *cell.machine_names))}
    conceptual_names = set(conceptual.transition_index)
    result = {}
    for t in closed.transitions:
        who = {owner[p] for p in (*t.inputs, *t.outputs)}
        if t.name in conceptual_names:
            who.add(SYSTEM)
        result[t.name] = tuple(sorted(who, key=order.__getitem__))
    return result


def partition(closed: Draft, detailed: Net, conceptual: Net, cell: Cell) -> Partition:
    participants = participants_of(closed, conceptual, cell)
    conceptual_names = list(conceptual.transition_index)
    shared = [t.name for t in closed.transitions if len(participants[t.name]) >= 2]
    ordered = [n for n in conceptual_names if n in shared] + [n for n in shared if n not in conceptual_names]
    gid = {name: f"G{i + 1}" for i, name in enumerate(ordered)}
    labels = {t.name: t.label for t in closed.transitions}

    def local_name(transition: str, who: str) -> str:
        if who == SYSTEM:
            return transition
        return gid.get(transition, transition)

    globals_ = tuple(
        GlobalTransition(
            gid[name],
            participants[name],
            tuple((who, local_name(name, who)) for who in participants[name]),
            via_rule(participants[name]),
            labels[name],
            name,
        )
        for name in ordered
    )
    system = Net(
        f"{cell.name}-system",
        conceptual.places,
        conceptual.transitions,
        conceptual.arbitration,
        conceptual.semantics,
        f"{cell.name}: system controller (conceptual net)",
    )
    local: list[tuple[str, Net]] = [(SYSTEM, system)]
    by_name = {t.name: t for t in detailed.transitions}
    for machine in cell.machine_names:
        places = [p for p in closed.places if p.owner == machine]
        if not places:
            continue
        mine = {p.name for p in places}
        transitions = []
        for t in closed.transitions:
            inputs = [p for p in t.inputs if p in mine]
            outputs = [p for p in t.outputs if p in mine]
            if not inputs and not outputs:
                continue
            gates = tuple(dict.fromkeys(g.gate for g in t.gates if g.owner == machine))
            transitions.append(
                Transition(
                    local_name(t.name, machine),
                    tuple(Arc(p) for p in inputs),
                    tuple(Arc(p) for p in outputs),
                    gates,
                    by_name[t.name].priority,
                    t.label,
                )
            )
        present = {t.name for t in transitions}
        rules = []
        for rule in detailed.arbitration:
            names = tuple(local_name(n, machine) for n in rule.transitions)
            if all(n in present for n in names):
                rules.append(ConflictRule(names, rule.rule))
        net = Net.build(
            f"{cell.name}-{machine}",
            [Place(p.name, p.tokens, p.label, p.commands) for p in places],
            transitions,
            rules,
            label=f"{cell.name}: local net of {machine}",
        )
        local.append((machine, net))
    return Partition(tuple(local), globals_)
