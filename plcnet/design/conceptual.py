"""The conceptual net (paper Fig. 4/5, Table 1): one subtask place per operation, one resource
place per machine, transitions at the starts and ends of the operations.

Places "1".."n" are the operations in task order, then one per machine in the cell's order;
transition "k" ends operation k-1 and starts operation k ("1" only starts, "n+1" only ends). A
machine's resource place is taken at the start of each maximal run of consecutive operations that
use it and given back at the end of the run; with a "free" place taking means consuming its token,
with a "busy" place marking it.
"""

from __future__ import annotations

from dataclasses import dataclass

from plcnet.cell.model import Cell, Machine, ResourcePolarity
from plcnet.design.draft import SYSTEM, Draft, DraftPlace, DraftTransition, Refinement, order_by_operations
from plcnet.design.task import operation_label
from plcnet.net.model import Arbitration, ConflictRule


@dataclass(frozen=True)
class Run:
    """Operations first..last (indices into the task, inclusive) using one machine in a row."""

    machine: str
    first: int
    last: int


def machine_runs(cell: Cell, machine: str) -> list[Run]:
    runs: list[Run] = []
    start: int | None = None
    for i, operation in enumerate(cell.operations):
        uses = machine in operation.machines
        if uses and start is None:
            start = i
        if not uses and start is not None:
            runs.append(Run(machine, start, i - 1))
            start = None
    if start is not None:
        runs.append(Run(machine, start, len(cell.operations) - 1))
    return runs


def resource_label(machine: Machine) -> str:
    return f"{machine.name} {machine.resource.value}"


def transition_label(cell: Cell, k: int) -> str:
    """Label of transition k (1-based): "end of A / start of B"."""
    ops = cell.operations
    parts = []
    if k >= 2:
        parts.append(f"end of {operation_label(ops[k - 2])}")
    if k <= len(ops):
        parts.append(f"start of {operation_label(ops[k - 1])}")
    return " / ".join(parts)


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
    inputs: list[list[str]] = [[] for _ in range(n + 1)]
    outputs: list[list[str]] = [[] for _ in range(n + 1)]
    for i in range(n):
        outputs[i].append(str(i + 1))
        inputs[i + 1].append(str(i + 1))
    rules: list[ConflictRule] = []
    priorities: list[tuple[str, int]] = []
    for machine in cell.machines:
        runs = machine_runs(cell, machine.name)
        free = machine.resource is ResourcePolarity.FREE
        for run in runs:
            take, give = run.first, run.last + 1
            (inputs if free else outputs)[take].append(resource[machine.name])
            (outputs if free else inputs)[give].append(resource[machine.name])
        if len(runs) >= 2:
            rule, order = arbitration_of(cell, machine.name)
            ranked = order_by_operations(runs, lambda r: ops[r.first].name, order)
            names = tuple(str(r.first + 1) for r in ranked)
            rules.append(ConflictRule(names, rule))
            if rule is Arbitration.PRIORITY:
                priorities += [(name, len(names) - i) for i, name in enumerate(names)]
    transitions = [
        DraftTransition(
            str(k + 1),
            tuple(inputs[k]),
            tuple(outputs[k]),
            label=transition_label(cell, k + 1),
            operation=ops[k].name if k < n else ops[-1].name,
        )
        for k in range(n + 1)
    ]
    from plcnet.design.draft import merge_priorities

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
