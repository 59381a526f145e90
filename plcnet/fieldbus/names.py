"""The names on the wire: the bus node of each controller and device, and what a message's name says.

The package docstring states the convention (`M_Command`, `M_Status`, `M_Report`, `SYS_Fire`, ...:
the owner's name, `_`, the function's template name); this module is its only implementation.
Whatever builds a message name or reads one (controllers, devices, the runtime, the replay, the
DBC generator) goes through `message_name` and `parse_message_name`, so no other module splits or
joins names with strings.

The owner of a message is the name in front: a machine for its controller's messages and its
device's Status alike (both carry the machine's node id), `SYS` for the system controller's. The
sender of a message is a DBC node: the owner for every message but Status, which the device
(`M_DEV`) sends.
"""

from __future__ import annotations

from typing import NamedTuple

from cantools.database.can import Database, Message

from plcnet.cell.participants import SYSTEM
from plcnet.fieldbus.ids import FUNCTION_OF_MESSAGE, Function

SYSTEM_NODE = "SYS"
DEVICE_SUFFIX = "_DEV"
SEPARATOR = "_"

TEMPLATE_OF_FUNCTION: dict[Function, str] = {function: name for name, function in FUNCTION_OF_MESSAGE.items()}


def controller_node(machine: str) -> str:
    """DBC node name of a machine's controller (sends its Command, Report, Sync, Fault, Heartbeat)."""
    return machine


def device_node(machine: str) -> str:
    """DBC node name of a machine's device (firmware; sends its Status)."""
    return machine + DEVICE_SUFFIX


def bus_node(controller: str) -> str:
    """DBC node name of one of a cell's controllers: `SYS` for the system controller (named
    `plcnet.cell.SYSTEM` in the plan), the machine's controller node otherwise."""
    return SYSTEM_NODE if controller == SYSTEM else controller_node(controller)


def controller_of(node: str) -> str | None:
    """The controller a DBC node is (SYSTEM or a machine's name); None for a device node."""
    if node == SYSTEM_NODE:
        return SYSTEM
    if node.endswith(DEVICE_SUFFIX):
        return None
    return node


class MessageName(NamedTuple):
    """A message's name taken apart: its owner (a machine or `SYS`) and its function."""

    owner: str
    function: Function

    def __str__(self) -> str:
        return message_name(self.owner, self.function)


def template_name(function: Function) -> str:
    """The template's name in coordination.dbc or a kind file: Fire, Report, Status, ..."""
    return TEMPLATE_OF_FUNCTION[function]


def message_name(owner: str, function: Function) -> str:
    """The cell DBC's name of `function` for `owner` (a machine's name or `SYS`): `R_Report`."""
    return f"{owner}{SEPARATOR}{TEMPLATE_OF_FUNCTION[function]}"


def system_message(function: Function) -> str:
    """The system controller's message of `function`: `SYS_Fire`, `SYS_Heartbeat`, ..."""
    return message_name(SYSTEM_NODE, function)


def parse_message_name(name: str) -> MessageName | None:
    """(owner, function) of a cell DBC's message name; None for a name not of that form."""
    owner, separator, template = name.rpartition(SEPARATOR)
    function = FUNCTION_OF_MESSAGE.get(template)
    if not separator or not owner or function is None:
        return None
    return MessageName(owner, function)


def function_of(name: str) -> Function | None:
    """The function of a message name (`R_Heartbeat` → HEARTBEAT); None when it has none."""
    parsed = parse_message_name(name)
    return None if parsed is None else parsed.function


def messages_by_id(database: Database) -> dict[int, Message]:
    """Every message of a database by its frame id (what a decoder of raw frames looks up)."""
    return {message.frame_id: message for message in database.messages}
