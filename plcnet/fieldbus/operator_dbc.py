"""The operator's frames (`dbc/operator.dbc`): what a person at the plant does by hand.

No machine's command takes a workpiece out of a gripper or off a workplace; an operator does. So
that `plcnet home` can bring an emulated plant to rest on its own, the emulated plant answers the
operator's `TakeOut` frame; a real plant does not know its id and ignores it (the operator then
does it by hand). These frames are not part of a cell's generated DBC: they are not any controller's,
and a cell runs without them. One message serves every cell: the machine is named in the frame by
its node id, and the frame's id (function code 0xD, free for extensions, node id 0) is one that no
cell's frame can have.
"""

from __future__ import annotations

from pathlib import Path

from cantools.database.can import Database

from plcnet.errors import InputError
from plcnet.fieldbus.cell_dbc import default_dbc_dir, load_dbc
from plcnet.fieldbus.e2e import check_e2e_layout
from plcnet.fieldbus.ids import Function, split_id

OPERATOR_FILE = "operator.dbc"
OPERATOR_NODE = "Operator"  # the DBC node that sends the operator's frames (plcnet home)
TAKE_OUT = "TakeOut"
NODE_SIGNAL = "Node"  # the machine a TakeOut is for, by its node id


def operator_database(dbc_dir: str | Path | None = None) -> Database:
    """The operator's messages, checked: E2E signals, and an id that no cell's frame can have."""
    path = (Path(dbc_dir) if dbc_dir is not None else default_dbc_dir()) / OPERATOR_FILE
    database = load_dbc(path)
    try:
        message = database.get_message_by_name(TAKE_OUT)
    except KeyError:
        raise InputError(f"missing message {TAKE_OUT}", file=str(path)) from None
    check_e2e_layout(message, str(path))
    function, node = split_id(message.frame_id)
    if node != 0 or function in {f.value for f in Function}:
        raise InputError(
            f"message {TAKE_OUT}: id 0x{message.frame_id:03X} may collide with a cell's frames "
            "(it needs node id 0 and a function code no cell uses)",
            file=str(path),
        )
    if NODE_SIGNAL not in {signal.name for signal in message.signals}:
        raise InputError(f"message {TAKE_OUT}: needs a signal {NODE_SIGNAL!r}", file=str(path))
    return database
