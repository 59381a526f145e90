"""The per-cell DBC: the coordination templates and each machine's kind file, placed at its node ids.

Generated, never written by hand, so the frames on the bus always follow the cell file.
"""

from __future__ import annotations

import copy
import re
from collections import OrderedDict
from pathlib import Path

import cantools
from cantools.database.can import Database, Message
from cantools.database.can import Node as DbcNode
from cantools.database.can.formats.dbc import DbcSpecifics
from cantools.database.namedsignalvalue import NamedSignalValue

from plcnet.cell import Cell, Machine, MachineKind
from plcnet.cell.shipped import shipped_folder
from plcnet.errors import InputError
from plcnet.fieldbus.e2e import check_e2e_layout
from plcnet.fieldbus.ids import FUNCTION_OF_MESSAGE, Function, frame_id
from plcnet.fieldbus.names import (
    DEVICE_SUFFIX,
    SYSTEM_NODE,
    controller_node,
    device_node,
    message_name,
)

POSITION_SIGNALS = ("Target", "Position")
COORDINATION_FILE = "coordination.dbc"
KINDS_DIR = "kinds"
_IDENTIFIER = re.compile(r"[A-Za-z_][A-Za-z0-9_]*\Z")

# Which coordination messages each kind of node sends.
SYSTEM_MESSAGES = ("Fire", "Release", "Fault", "Resync", "Heartbeat")
CONTROLLER_MESSAGES = ("Fault", "Report", "Sync", "Heartbeat")


def default_dbc_dir() -> Path:
    """The shipped `dbc/` folder (the repository's, beside the `plcnet` package, else a wheel's)."""
    return shipped_folder("dbc")


def position_codes(cell: Cell) -> dict[str, int]:
    """Codes of Target/Position signals: 0 none, then workplaces, then robot positions, file order."""
    codes = {"none": 0}
    for index, name in enumerate(
        [w.name for w in cell.workplaces] + list(cell.position_names), start=1
    ):
        codes[name] = index
    return codes


def load_dbc(path: Path) -> Database:
    """A DBC file loaded strictly; a broken one is an InputError naming it."""
    try:
        database = cantools.database.load_file(str(path), database_format="dbc", strict=True)
    except FileNotFoundError as exc:
        raise InputError("no such DBC file", file=str(path)) from exc
    except Exception as exc:  # cantools raises many kinds of errors for bad files
        raise InputError(f"cannot load DBC: {_one_line(exc)}", file=str(path)) from exc
    assert isinstance(database, Database)
    return database


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split()) or type(exc).__name__


def _templates(database: Database, file: str, allowed: tuple[str, ...]) -> dict[str, Message]:
    """The template messages of a file, checked: known names, base ids, E2E signals."""
    found: dict[str, Message] = {}
    for message in database.messages:
        if message.name not in allowed:
            raise InputError(
                f"message {message.name!r}: expected only {', '.join(allowed)}", file=file
            )
        function = FUNCTION_OF_MESSAGE[message.name]
        if message.is_extended_frame or message.frame_id != function.base_id:
            raise InputError(
                f"message {message.name!r}: id 0x{message.frame_id:X} is not the base id "
                f"0x{function.base_id:03X} of its function (node id 0)",
                file=file,
            )
        check_e2e_layout(message, file)
        found[message.name] = message
    missing = [name for name in allowed if name not in found]
    if missing:
        raise InputError(f"missing message(s) {', '.join(missing)}", file=file)
    return found


class _Builder:
    """Collects the instantiated messages, nodes and attribute definitions of one cell."""

    def __init__(self, cell: Cell) -> None:
        self.cell = cell
        self.codes = position_codes(cell)
        self.messages: list[Message] = []
        self.nodes: list[DbcNode] = []
        self.definitions: OrderedDict = OrderedDict()
        self.names: dict[str, str] = {}

    def claim(self, name: str, what: str) -> None:
        if name in self.names:
            raise InputError(f"{what} {name!r} clashes with {self.names[name]}", file=self.cell.file)
        self.names[name] = what

    def node(self, name: str, comment: str) -> None:
        self.claim(name, "node")
        self.nodes.append(DbcNode(name, comment))

    def definitions_of(self, database: Database, file: str) -> None:
        if database.dbc is None:
            return
        for name, definition in database.dbc.attribute_definitions.items():
            known = self.definitions.get(name)
            if known is None:
                self.definitions[name] = definition
            elif _definition_key(known) != _definition_key(definition):
                raise InputError(f"attribute {name!r} defined differently elsewhere", file=file)

    def instance(
        self,
        template: Message,
        prefix: str,
        node: int,
        sender: str,
        receivers: list[str],
        cycle_ms: float | None = None,
        file: str | None = None,
    ) -> None:
        message = copy.deepcopy(template)
        function = FUNCTION_OF_MESSAGE[template.name]
        message.name = message_name(prefix, function)
        self.claim(message.name, "message")
        message.frame_id = frame_id(function, node)
        message.senders.clear()
        message.senders.append(sender)
        for signal in message.signals:
            signal.receivers[:] = receivers
            if signal.name in POSITION_SIGNALS:
                signal.choices = self.position_choices(message.name, signal.name, signal.length, file)
        if cycle_ms is not None:
            message.cycle_time = round(cycle_ms)
        message.refresh(strict=True)
        self.messages.append(message)

    def position_choices(self, message: str, signal: str, bits: int, file: str | None) -> OrderedDict:
        top = max(self.codes.values())
        if top >= 1 << bits:
            raise InputError(
                f"{message}.{signal} has {bits} bits, too few for {top} position codes "
                f"of cell {self.cell.name}",
                file=file or self.cell.file,
            )
        return OrderedDict((code, NamedSignalValue(code, name)) for name, code in self.codes.items())


def _definition_key(definition: object) -> tuple:
    return tuple(
        getattr(definition, field, None)
        for field in ("kind", "type_name", "minimum", "maximum", "choices", "default_value")
    )


def _check_machine_name(cell: Cell, machine: Machine) -> None:
    if not _IDENTIFIER.match(machine.name):
        raise InputError(
            f"machine {machine.name!r}: a DBC name needs letters, digits and '_'", file=cell.file
        )


def cell_database(cell: Cell, dbc_dir: str | Path | None = None) -> Database:
    """The cell's whole bus as one cantools database, every message at its own node's id."""
    folder = Path(dbc_dir) if dbc_dir is not None else default_dbc_dir()
    coordination_file = folder / COORDINATION_FILE
    coordination = load_dbc(coordination_file)
    coord = _templates(
        coordination, str(coordination_file), tuple(sorted(set(SYSTEM_MESSAGES + CONTROLLER_MESSAGES)))
    )
    builder = _Builder(cell)
    builder.definitions_of(coordination, str(coordination_file))
    controllers = [controller_node(m.name) for m in cell.machines]
    heartbeat_ms = cell.system.heartbeat_ms

    builder.node(SYSTEM_NODE, "system controller: conceptual net and coordinator")
    for machine in cell.machines:
        _check_machine_name(cell, machine)
        builder.node(controller_node(machine.name), f"controller of {machine.name} ({machine.kind.value})")
        builder.node(device_node(machine.name), f"device (firmware) of {machine.name}")

    system = cell.system.node
    builder.instance(coord["Fire"], SYSTEM_NODE, system, SYSTEM_NODE, controllers)
    builder.instance(coord["Release"], SYSTEM_NODE, system, SYSTEM_NODE, controllers)
    builder.instance(coord["Fault"], SYSTEM_NODE, system, SYSTEM_NODE, controllers)
    builder.instance(coord["Resync"], SYSTEM_NODE, system, SYSTEM_NODE, controllers)
    builder.instance(coord["Heartbeat"], SYSTEM_NODE, system, SYSTEM_NODE, controllers, heartbeat_ms)

    kinds: dict[MachineKind, dict[str, Message]] = {}
    for machine in cell.machines:
        if machine.kind not in kinds:
            kind_file = folder / KINDS_DIR / f"{machine.kind.value}.dbc"
            kind_db = load_dbc(kind_file)
            kinds[machine.kind] = _templates(kind_db, str(kind_file), ("Command", "Status"))
            builder.definitions_of(kind_db, str(kind_file))
        name = machine.name
        me = controller_node(name)
        others = [c for c in controllers if c != me]
        firmware = kinds[machine.kind]
        source = str(folder / KINDS_DIR / f"{machine.kind.value}.dbc")
        builder.instance(firmware["Command"], name, machine.node, me, [device_node(name)], file=source)
        builder.instance(firmware["Status"], name, machine.node, device_node(name), [me], file=source)
        builder.instance(coord["Report"], name, machine.node, me, [SYSTEM_NODE])
        builder.instance(coord["Sync"], name, machine.node, me, others)
        builder.instance(coord["Fault"], name, machine.node, me, [SYSTEM_NODE, *others])
        builder.instance(coord["Heartbeat"], name, machine.node, me, [SYSTEM_NODE], heartbeat_ms)

    builder.messages.sort(key=lambda m: m.frame_id)
    database = Database(
        messages=builder.messages,
        nodes=builder.nodes,
        version=f"plcnet {cell.name}",
        dbc_specifics=DbcSpecifics(attribute_definitions=builder.definitions),
        strict=True,
    )
    database.refresh()
    return database


def cell_dbc_text(cell: Cell, dbc_dir: str | Path | None = None) -> str:
    """The cell's DBC file as text, deterministic for the same inputs, with '\\n' line ends."""
    return dbc_text(cell_database(cell, dbc_dir))


def dbc_text(database: Database) -> str:
    """A database's DBC file as text with '\\n' line ends (of a cell's: what `cell_dbc_text` gives)."""
    return database.as_dbc_string().replace("\r\n", "\n")


def write_cell_dbc(cell: Cell, path: str | Path, dbc_dir: str | Path | None = None) -> Path:
    """Write the cell's DBC to `path` (overwriting it)."""
    target = Path(path)
    try:
        target.write_text(cell_dbc_text(cell, dbc_dir), encoding="utf-8", newline="\n")
    except OSError as exc:
        raise InputError(f"cannot write: {exc.strerror}", file=str(target)) from exc
    return target


__all__ = [
    "DEVICE_SUFFIX",
    "SYSTEM_NODE",
    "Function",
    "cell_database",
    "cell_dbc_text",
    "controller_node",
    "dbc_text",
    "device_node",
    "position_codes",
    "write_cell_dbc",
]
