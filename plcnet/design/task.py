"""The task net (paper Fig. 2): the workpiece's positional states joined by the operations.

A processing operation leaves the position as it is and changes the physical state, so the state
after it is a place of its own ("S32.process"). The exit leads back to the entry (the next
workpiece), which makes the task a cycle that the analysis can call live and reversible.
"""

from __future__ import annotations

from plcnet.cell.model import Cell, Operation
from plcnet.net.model import Arc, Net, Place, Transition

NEXT_WORKPIECE = "next_workpiece"


def operation_label(operation: Operation) -> str:
    return operation.label or operation.name.replace("_", " ")


def task_states(cell: Cell) -> list[tuple[str, str]]:
    """(place name, label) of the workpiece's states, entry first, in task order."""
    states = [(cell.entry, f"workpiece at the entry {cell.entry}")]
    for operation in cell.operations:
        if operation.target == operation.source:
            states.append((f"{operation.target}.{operation.name}",
                           f"at {operation.target} after {operation_label(operation)}"))
        elif operation.target == cell.exit:
            states.append((operation.target, f"workpiece at the exit {cell.exit}"))
        else:
            states.append((operation.target, f"workpiece at {operation.target}"))
    return states


def task_net(cell: Cell) -> Net:
    states = task_states(cell)
    places = [Place(name, 1 if i == 0 else 0, label) for i, (name, label) in enumerate(states)]
    transitions = [
        Transition(
            operation.name,
            (Arc(states[i][0]),),
            (Arc(states[i + 1][0]),),
            label=f"{operation_label(operation)} ({', '.join(operation.machines)})",
        )
        for i, operation in enumerate(cell.operations)
    ]
    names = {op.name for op in cell.operations}
    closing = NEXT_WORKPIECE if NEXT_WORKPIECE not in names else f"{NEXT_WORKPIECE}_"
    transitions.append(
        Transition(closing, (Arc(states[-1][0]),), (Arc(states[0][0]),), label="next workpiece")
    )
    return Net.build(f"{cell.name}-task", places, transitions, label=f"{cell.name}: task specification")
