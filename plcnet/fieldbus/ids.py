"""Identifiers: a 4-bit function code (the priority class) and a 7-bit node id, CANopen style."""

from __future__ import annotations

from enum import IntEnum

from plcnet.errors import InputError

NODE_BITS = 7
MAX_NODE = (1 << NODE_BITS) - 1  # 127
MAX_STANDARD_ID = 0x7FF


class Function(IntEnum):
    """Function codes in priority order: a lower code wins arbitration (see the package docstring)."""

    FIRE = 0x1
    RELEASE = 0x2
    FAULT = 0x3
    REPORT = 0x4
    SYNC = 0x5
    COMMAND = 0x6
    STATUS = 0x7
    RESYNC = 0x8
    HEARTBEAT = 0xE

    @property
    def base_id(self) -> int:
        return self.value << NODE_BITS


# Template message names (coordination.dbc and the kind files) and their function.
FUNCTION_OF_MESSAGE: dict[str, Function] = {
    "Fire": Function.FIRE,
    "Release": Function.RELEASE,
    "Fault": Function.FAULT,
    "Report": Function.REPORT,
    "Sync": Function.SYNC,
    "Command": Function.COMMAND,
    "Status": Function.STATUS,
    "Resync": Function.RESYNC,
    "Heartbeat": Function.HEARTBEAT,
}


def frame_id(function: Function, node: int) -> int:
    """The 11-bit identifier of `function` sent for node `node` (1..127)."""
    if not 1 <= node <= MAX_NODE:
        raise InputError(f"node id {node} is outside 1..{MAX_NODE}")
    return (int(function) << NODE_BITS) | node


def split_id(can_id: int) -> tuple[int, int]:
    """(function code, node id) of an 11-bit identifier."""
    return can_id >> NODE_BITS, can_id & MAX_NODE
