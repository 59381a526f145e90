"""The conceptual net (paper Fig. 4/5, Table 1): one subtask place per operation, one resource
place per machine, transitions at the starts and ends of the operations.

Places "1".."n" are the operations in task order, then one per machine in the cell's order;
transition "k" ends operation k-1 and starts operation k ("1" only starts, "n+1" only ends). A
machine's resource place is taken at the start of each maximal run of consecutive operations that
use it and given back at the end of the run; with a "free" place taking means consuming its token,
with a "busy" place marking it.

A pause: where the workpiece rests at a workplace between two operations that share a machine other
than the workplace's owner (a robot that puts the part down and later picks it up again), the end
of the first and the start of the second are two transitions with a waiting place between them
(numbered after the resource places), and that machine's run ends at the pause: it is free while
the part waits, so it can serve other parts (one robot between two machines would otherwise hold
itself waiting for a machine only it can empty). Transitions are then numbered in task order.
"""

from __future__ import annotations

from dataclasses import dataclass

from plcnet.cell import SYSTEM
from plcnet.cell.model import Cell, Machine, ResourcePolarity
from plcnet.design.draft import (
    Draft,
    DraftPlace,
    DraftTransition,
    Refinement,
    merge_priorities,
    order_by_operations,
)
from plcnet.design.task import operation_label
from plcnet.net.model import Arbitration, ConflictRule


@dataclass(frozen=True)
class Run:
    """Operations first..last (indices into the task, inclusive) using one machine in a row."""

    machine: str
    first: int
    last: int


def pauses(cell: Cell) -> dict[int, str]:
    """Operation index k -> the workplace where the part waits between operations k-1 and k."""
    owner = {w.name: w.machine for w in cell.workplaces}
    ops = cell.operations
    found = {}
    for k in range(1, len(ops)):
        rest = ops[k - 1].target
        if rest in owner and (set(ops[k - 1].machines) & set(ops[k].machines)) - {owner[rest]}:
            found[k] = rest
    return found


@dataclass(frozen=True)
class Wait:
    """The waiting place of a pause: before operation `before` (index), the part at `workplace`,
    its owner's resource still taken when `held` (its run goes on across the pause)."""

    place: str
    before: int
    workplace: str
    owner: str
    held: bool


def waiting_places(cell: Cell) -> tuple[Wait, ...]:
    """The conceptual net's waiting places, numbered after the resource places, in task order."""
    owner = {w.name: w.machine for w in cell.workplaces}
    ops = cell.operations
    first = len(ops) + len(cell.machines) + 1
    return tuple(
        Wait(str(first + i), k, rest, owner[rest],
             owner[rest] in ops[k - 1].machines and owner[rest] in ops[k].machines)
        for i, (k, rest) in enumerate(sorted(pauses(cell).items()))
    )


def machine_runs(cell: Cell, machine: str) -> list[Run]:
    owner = {w.name: w.machine for w in cell.workplaces}
    breaks = {k for k, rest in pauses(cell).items() if owner[rest] != machine}
    runs: list[Run] = []
    start: int | None = None
    for i, operation in enumerate(cell.operations):
        uses = machine in operation.machines
        if start is not None and (not uses or i in breaks):
            runs.append(Run(machine, start, i - 1))
            start = None
        if uses and start is None:
            start = i
    if start is not None:
        runs.append(Run(machine, start, len(cell.operations) - 1))
    return runs


def resource_label(machine: Machine) -> str:
    return f"{machine.name} {machine.resource.value}"


def transition_label(cell: Cell, k: int) -> str:
    """Label of transition k (1-based, without pauses): "end of A / start of B"."""
    return _label(cell, k - 1, ends=True, starts=True)


def _label(cell: Cell, k: int, ends: bool, starts: bool) -> str:
    """Label of the boundary before operation k (0-based): "end of A / start of B"."""
    ops = cell.operations
    parts = []
    if ends and k >= 1:
        parts.append(f"end of {operation_label(ops[k - 1])}")
    if starts and k < len(ops):
        parts.append(f"start of {operation_label(ops[k])}")
    return " / ".join(parts)


@dataclass(frozen=True)
class Boundary:
    """A conceptual transition: it ends operation `ends` and/or starts operation `starts` (indices)."""

    name: str
    ends: int | None
    starts: int | None
    label: str
    operation: str


def boundaries(cell: Cell) -> list[Boundary]:
    """The conceptual transitions in task order, two at each pause."""
    ops = cell.operations
    n = len(ops)
    waits = pauses(cell)
    sides: list[tuple[int | None, int | None, str]] = []
    for k in range(n + 1):
        ends = k - 1 if k >= 1 else None
        starts = k if k < n else None
        if k in waits:
            sides.append((ends, None, _label(cell, k, True, False)))
            sides.append((None, starts, _label(cell, k, False, True)))
        else:
            sides.append((ends, starts, _label(cell, k, True, True)))
    return [
        Boundary(str(i + 1), ends, starts, label, ops[starts if starts is not None else ends].name)
        for i, (ends, starts, label) in enumerate(sides)
    ]


def conceptual_draft(cell: Cell) -> Draft:
    ops = cell.operations
    n = len(ops)
    places = [
        DraftPlace(
            str(i + 1),
            SYSTEM,
            operation_label(op),
            refinement=Refinement(op.subtask, (), (), cell.file, op.where, op.name),
            operation=op.name,
        )
        for i, op in enumerate(ops)
    ]
    resource = {}
    for j, machine in enumerate(cell.machines):
        name = str(n + j + 1)
        resource[machine.name] = name
        free = machine.resource is ResourcePolarity.FREE
        places.append(DraftPlace(name, SYSTEM, resource_label(machine), 1 if free else 0))
    edges = boundaries(cell)
    inputs: list[list[str]] = [[] for _ in edges]
    outputs: list[list[str]] = [[] for _ in edges]
    start_of: dict[int, int] = {}
    end_of: dict[int, int] = {}
    for b, edge in enumerate(edges):
        if edge.ends is not None:
            end_of[edge.ends] = b
            inputs[b].append(str(edge.ends + 1))
        if edge.starts is not None:
            start_of[edge.starts] = b
            outputs[b].append(str(edge.starts + 1))
    for wait in waiting_places(cell):
        k = wait.before
        label = (f"workpiece at {wait.workplace} between {operation_label(ops[k - 1])} and "
                 f"{operation_label(ops[k])}")
        places.append(DraftPlace(wait.place, SYSTEM, label, operation=ops[k - 1].name))
        outputs[end_of[k - 1]].append(wait.place)
        inputs[start_of[k]].append(wait.place)
    rules: list[ConflictRule] = []
    priorities: list[tuple[str, int]] = []
    for machine in cell.machines:
        runs = machine_runs(cell, machine.name)
        free = machine.resource is ResourcePolarity.FREE
        for run in runs:
            take, give = start_of[run.first], end_of[run.last]
            (inputs if free else outputs)[take].append(resource[machine.name])
            (outputs if free else inputs)[give].append(resource[machine.name])
        if len(runs) >= 2:
            rule, order = arbitration_of(cell, machine.name)
            ranked = order_by_operations(runs, lambda r: ops[r.first].name, order)
            names = tuple(edges[start_of[r.first]].name for r in ranked)
            rules.append(ConflictRule(names, rule))
            if rule is Arbitration.PRIORITY:
                priorities += [(name, len(names) - i) for i, name in enumerate(names)]
    transitions = [
        DraftTransition(edge.name, tuple(inputs[b]), tuple(outputs[b]), label=edge.label,
                        operation=edge.operation)
        for b, edge in enumerate(edges)
    ]
    return Draft(
        f"{cell.name}-conceptual",
        tuple(places),
        tuple(transitions),
        arbitration=tuple(rules),
        priorities=merge_priorities(priorities),
        label=f"{cell.name}: conceptual net (system controller)",
    )


def arbitration_of(cell: Cell, machine: str) -> tuple[Arbitration, tuple[str, ...]]:
    """The cell's rule for a shared machine; without one, fixed order in task order."""
    for rule in cell.arbitration:
        if rule.machine == machine:
            return rule.rule, rule.operations
    return Arbitration.ORDER, tuple(op.name for op in cell.operations if machine in op.machines)
