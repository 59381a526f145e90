"""Rules on the cell file alone: names, the heartbeat, homes, workplaces, timings, fault plans."""

from __future__ import annotations

import re

from plcnet.cell import SYSTEM
from plcnet.cell.model import Cell, Machine, MachineKind
from plcnet.devices.faults import check_timings, machine_faults
from plcnet.devices.vocabulary import DEFAULT_TIMINGS
from plcnet.errors import InputError
from plcnet.fieldbus.names import DEVICE_SUFFIX, SYSTEM_NODE
from plcnet.yamldoc import locate

_IDENTIFIER = re.compile(r"[A-Za-z_][A-Za-z0-9_]*\Z")
_RESERVED = (SYSTEM_NODE, SYSTEM)
MAX_HEARTBEAT_MS = 65535  # GenMsgCycleTime is 16 bits


def check_cell_rules(cell: Cell) -> None:
    _names(cell)
    _heartbeat(cell)
    for machine in cell.machines:
        _home(cell, machine)
    _workplaces(cell)
    for machine in cell.machines:
        _kind_vocabulary(cell, machine)


def _error(cell: Cell, message: str, rule: str, *keys: str, where: str | None = None) -> InputError:
    place = where or (locate(cell.file, *keys) if cell.file else None)
    return InputError(message, cell.file or None, place, rule)


def _names(cell: Cell) -> None:
    names = set(cell.machine_names)
    for machine in cell.machines:
        name = machine.name
        problem = ""
        if not _IDENTIFIER.match(name):
            problem = "a DBC name has only letters, digits and '_' and does not start with a digit"
        elif name in _RESERVED:
            problem = f"{name!r} is the system controller's name"
        elif name.endswith(DEVICE_SUFFIX) and name[: -len(DEVICE_SUFFIX)] in names:
            problem = f"the device of machine {name[: -len(DEVICE_SUFFIX)]!r} is named {name!r} on the bus"
        if problem:
            raise _error(cell, f"machine {name!r}: {problem}", "machine-name", where=machine.where)


def _heartbeat(cell: Cell) -> None:
    beat = cell.system.heartbeat_ms
    if not 0 < beat <= MAX_HEARTBEAT_MS:
        raise _error(cell, f"system: heartbeat_ms {beat:g} outside (0, {MAX_HEARTBEAT_MS}]", "heartbeat",
                     "system", "heartbeat_ms")


def _home(cell: Cell, machine: Machine) -> None:
    if machine.home is None:
        return
    keys = ("machines", machine.name, "home")
    if machine.kind is not MachineKind.ROBOT:
        raise _error(cell, f"machine {machine.name!r}: only a robot has a home", "home-position", *keys)
    if machine.home not in cell.position_names:
        owner = cell.workplace(machine.home).machine
        raise _error(
            cell,
            f"robot {machine.name!r}: home {machine.home!r} is a workplace (of {owner}); a robot rests at "
            "a robot position, outside every workplace",
            "home-position",
            *keys,
        )


def _workplaces(cell: Cell) -> None:
    owned: dict[str, list[str]] = {}
    for workplace in cell.workplaces:
        machine = cell.machine(workplace.machine)
        if machine.kind is MachineKind.ROBOT:
            raise _error(
                cell,
                f"workplace {workplace.name!r} belongs to robot {machine.name!r}: a workplace belongs to "
                "a conveyor or a machining center (a robot reaches it from its approach position)",
                "workplace-owner", "workplaces", workplace.name, "machine",
            )
        owned.setdefault(machine.name, []).append(workplace.name)
    for machine in cell.machines:
        if machine.kind is MachineKind.ROBOT:
            continue
        mine = owned.get(machine.name, [])
        if len(mine) != 1:
            kind = machine.kind.value.replace("_", " ")
            has = f"owns {len(mine)} ({', '.join(mine)})" if mine else "owns none"
            raise _error(
                cell, f"{kind} {machine.name!r} {has}: a {kind} owns exactly one workplace",
                "workplace-owner", where=machine.where,
            )


def _kind_vocabulary(cell: Cell, machine: Machine) -> None:
    """Timings and fault plans: what the machine's firmware understands."""
    try:
        check_timings(cell, machine, DEFAULT_TIMINGS[machine.kind])
    except InputError as exc:
        raise InputError(exc.message, exc.file, exc.where, "timing-key") from None
    try:
        machine_faults(cell, machine)
    except InputError as exc:
        raise InputError(exc.message, exc.file, exc.where, "fault-plan") from None
