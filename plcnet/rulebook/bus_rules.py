"""Rules on what the bus can carry: the cell's DBC, and every command the nets will send."""

from __future__ import annotations

from cantools.database.can import Database
from cantools.database.errors import Error as CantoolsError

from plcnet.cell.model import Cell
from plcnet.design import Design
from plcnet.errors import InputError
from plcnet.fieldbus import Function, cell_database, message_name
from plcnet.fieldbus.signals import command_signals
from plcnet.net.model import Command
from plcnet.yamldoc import locate


def check_bus_rules(design: Design) -> Database:
    """The cell's database (generated once here), every command of every net checked against it."""
    cell = design.cell
    try:
        database = cell_database(cell)
    except InputError as exc:
        # What the cell file alone can make too big for its signals is the list of positions (the
        # names and node ids are the cell rules'): point there.
        where = exc.where or (locate(cell.file, "positions") if cell.file else None)
        raise InputError(exc.message, cell.file or exc.file, where, "bus-layout") from None
    seen: set[Command] = set()
    for place in design.detailed.places:
        for command in place.commands:
            if command not in seen:
                seen.add(command)
                _check_command(cell, database, command, design.operations.get(place.name, ""))
    return database


def _check_command(cell: Cell, database: Database, command: Command, operation: str) -> None:
    name = message_name(command.machine, Function.COMMAND)
    message = database.get_message_by_name(name)
    signals = {signal.name: signal.minimum or 0 for signal in message.signals}
    wanted = command_signals(command.code, dict(command.params), seq=1)
    unknown = sorted(set(wanted) - set(signals))
    problem = f"{name} has no signal {', '.join(unknown)}" if unknown else ""
    if not problem:
        try:
            message.encode({**signals, **wanted}, strict=True)
        except (CantoolsError, KeyError, ValueError, TypeError) as exc:
            problem = " ".join(str(exc).split())
    if problem:
        op = next((o for o in cell.operations if o.name == operation), None)
        where = op.where if op is not None else None
        if op is not None:  # the value the operation gave, at its own line
            given = dict(op.params)
            where = next((op.where_of(k) for k, v in command.params if given.get(k) == v), where)
        who = f"operation {operation!r}: " if op is not None else ""
        params = ", ".join(f"{k}={v}" for k, v in command.params) or "no parameters"
        raise InputError(
            f"{who}command {command.code} of {command.machine} ({params}) cannot go on the bus: {problem}",
            cell.file or None,
            where,
            "command-range",
        )
