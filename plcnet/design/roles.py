"""Binding a library net's roles to an operation's machines (paper §3: "these three machines are
associated to the subtask"). The operation's `roles:` come first; the rest is inferred from each
role's `infer` rule: `{owner: from|to}` the owner of that workplace, `{kind: K}` the first
machine of that kind still unbound; a last role left alone takes the last machine left.
"""

from __future__ import annotations

from plcnet.cell.model import Cell, Operation
from plcnet.design.library import LibraryNet
from plcnet.errors import InputError


def bind_roles(operation: Operation, net: LibraryNet, cell: Cell) -> dict[str, str]:
    """Role -> machine; every role and every machine of the operation bound exactly once."""
    where = operation_where(operation, cell)
    bound: dict[str, str] = {}
    for role, machine in operation.roles:
        if role not in net.role_names:
            raise InputError(
                f"operation {operation.name!r}: {net.name!r} has no role {role!r} "
                f"(roles: {', '.join(net.role_names)})",
                *where,
            )
        bound[role] = machine
    owners = {w.name: w.machine for w in cell.workplaces}
    states = {"from": operation.source, "to": operation.target}
    for rule_key in ("owner", "kind"):
        for role in net.roles:
            if role.name in bound or not role.infer or role.infer[0][0] != rule_key:
                continue
            taken = set(bound.values())
            value = role.infer[0][1]
            if rule_key == "owner":
                candidate = owners.get(states.get(value, ""))
                if candidate in operation.machines and candidate not in taken:
                    bound[role.name] = candidate
            else:
                for machine in operation.machines:
                    if machine not in taken and cell.machine(machine).kind.value == value:
                        bound[role.name] = machine
                        break
    left_roles = [r for r in net.role_names if r not in bound]
    left_machines = [m for m in operation.machines if m not in bound.values()]
    if len(left_roles) == 1 and len(left_machines) == 1:
        bound[left_roles[0]] = left_machines[0]
        left_roles, left_machines = [], []
    if len(set(bound.values())) != len(bound):
        doubled = sorted({m for m in bound.values() if list(bound.values()).count(m) > 1})
        raise InputError(
            f"operation {operation.name!r}: role binding impossible: {', '.join(doubled)} would play "
            f"two roles of {net.name!r}",
            *where,
        )
    if left_roles or left_machines:
        parts = []
        if left_roles:
            parts.append(f"no machine for role {', '.join(left_roles)}")
        if left_machines:
            parts.append(f"no role for {', '.join(left_machines)}")
        raise InputError(
            f"operation {operation.name!r}: role binding impossible for {net.name!r}: "
            f"{'; '.join(parts)} (name them under 'roles:')",
            *where,
        )
    return {role: bound[role] for role in net.role_names}


def operation_where(operation: Operation, cell: Cell) -> tuple[str | None, str | None]:
    """(file, line:column) of an operation in its cell file, for one-line errors."""
    return cell.file or None, getattr(operation, "where", "") or f"operation {operation.name}"
