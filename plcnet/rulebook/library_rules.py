"""Rules on how the cell's operations use the library: which kind plays each role, who may carry
parts in and out, who owns what, where robots enter. (Parameters are checked by the design layer
as it instantiates each net: `plcnet.design.params`.)
"""

from __future__ import annotations

from plcnet.cell.model import Cell, MachineKind, Operation
from plcnet.design.library import Library, LibraryNet
from plcnet.design.needs import check_role_kinds, role_needs
from plcnet.design.roles import bind_roles, operation_where
from plcnet.errors import InputError

# The conveyor firmware makes a workpiece appear on carry_in and takes it out of the cell on
# carry_out (plcnet.devices.conveyor): only the task's two ends may do that.
CARRY_IN = "carry_in"
CARRY_OUT = "carry_out"


def check_library_rules(cell: Cell, library: Library) -> None:
    for operation in cell.operations:
        where = operation_where(operation, cell)
        net = library.get(operation.subtask, *where)
        bindings = bind_roles(operation, net, cell)
        check_role_kinds(operation, net, bindings, cell, library, where)
        _owners(operation, net, bindings, cell, where)
        _approaches(operation, bindings, cell, where)
        commands = set().union(*(need.commands for need in role_needs(net, library).values()))
        _ends(operation, commands, cell, where)


def _owners(operation: Operation, net: LibraryNet, bindings: dict[str, str], cell: Cell,
            where: tuple[str | None, str | None]) -> None:
    states = {"from": operation.source, "to": operation.target}
    owners = {w.name: w.machine for w in cell.workplaces}
    for role in net.roles:
        if not role.infer or role.infer[0][0] != "owner":
            continue
        workplace = states.get(role.infer[0][1], "")
        owner = owners.get(workplace)
        if owner is not None and bindings[role.name] != owner:
            raise InputError(
                f"operation {operation.name!r}: role {role.name!r} of {net.name!r} is the owner of "
                f"{workplace!r}, which is {owner}, not {bindings[role.name]}",
                *where,
                rule="owner-role",
            )


def _approaches(operation: Operation, bindings: dict[str, str], cell: Cell,
                where: tuple[str | None, str | None]) -> None:
    robots = [m for m in bindings.values() if cell.machine(m).kind is MachineKind.ROBOT]
    if not robots:
        return
    for state in dict.fromkeys((operation.source, operation.target)):
        workplace = next((w for w in cell.workplaces if w.name == state), None)
        if workplace is not None and workplace.approach is None:
            raise InputError(
                f"operation {operation.name!r}: {', '.join(robots)} must enter workplace {state!r}, "
                "which names no approach position",
                *where,
                rule="approach-needed",
            )


def _ends(operation: Operation, commands: set[str], cell: Cell, where: tuple[str | None, str | None]) -> None:
    for code, end, side, is_end in (
        (CARRY_IN, cell.entry, "from the entry", operation.source == cell.entry),
        (CARRY_OUT, cell.exit, "to the exit", operation.target == cell.exit),
    ):
        if is_end and code not in commands:
            raise InputError(
                f"operation {operation.name!r} goes {side} {end!r}, so its subtask must {code} "
                f"(e.g. subtask {code}); {operation.subtask!r} does not",
                *where,
                rule="entry-exit",
            )
        if not is_end and code in commands:
            raise InputError(
                f"operation {operation.name!r}: {operation.subtask!r} commands {code}, which only the "
                f"operation {side} {end!r} may (a conveyor makes or removes a workpiece there)",
                *where,
                rule="entry-exit",
            )
