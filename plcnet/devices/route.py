"""A workpiece's route: the operations of the task done to it, in task order.

The plant writes one `RouteStep` when an operation of the task is done to a part: carry_in when
the part appears, a transfer or handover when it is released at the operation's target workplace,
a processing operation (`source == target`, subtask `process`) when its program finishes, carry_out
when it leaves. A step is written only for the part's next due operation, so a route is always the
task's operations from the first, in order, as far as the part has come; a machine can ask of a
part what is done and what is due, as it would read the part's tag.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any

from plcnet.cell.model import Cell, Operation

PROCESS = "process"
DEFAULT_PROGRAM = 0  # a process operation without params.program (cells/library/process.yaml)


@dataclass(frozen=True)
class RouteStep:
    """One operation done to a workpiece: which, where, by which machines, which program, when.

    `workplace` is where it was done: the target of a carry_in, transfer or handover, the workplace
    of a processing, the workplace a carry_out took the part from. `program` is set for a
    processing only; `time` is the scheduler's time when the operation was done.
    """

    operation: str
    subtask: str
    workplace: str
    machines: tuple[str, ...]
    program: int | None
    time: float

    @property
    def processing(self) -> bool:
        return self.program is not None

    def to_json(self) -> dict[str, Any]:
        return {
            "operation": self.operation, "subtask": self.subtask, "workplace": self.workplace,
            "machines": list(self.machines), "program": self.program, "time": self.time,
        }


def is_processing(operation: Operation) -> bool:
    """A processing operation changes the part where it is: `source == target`, subtask process."""
    return operation.source == operation.target and operation.subtask == PROCESS


def program_of(operation: Operation) -> int | None:
    """The program a processing operation runs (None: not a number any machine could run)."""
    value = dict(operation.params).get("program", DEFAULT_PROGRAM)
    if isinstance(value, bool):
        return None
    try:
        return int(value)
    except (TypeError, ValueError):
        return None


def due(cell: Cell, route: Sequence[RouteStep]) -> Operation | None:
    """The part's next operation: the first of the task its route does not have yet."""
    return cell.operations[len(route)] if len(route) < len(cell.operations) else None


def processings_at(cell: Cell, workplace: str, machine: str) -> tuple[Operation, ...]:
    """The processing operations of the task at `workplace` that `machine` does, in task order."""
    return tuple(
        op for op in cell.operations
        if is_processing(op) and op.source == workplace and machine in op.machines
    )


def in_operation_order(operation: Operation, machines: Iterable[str]) -> tuple[str, ...]:
    """The machines that did it, as the operation lists them; any it does not list after them."""
    actual = list(dict.fromkeys(machines))
    return (*[m for m in operation.machines if m in actual],
            *[m for m in actual if m not in operation.machines])
