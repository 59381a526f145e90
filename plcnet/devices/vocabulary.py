"""The names the firmware speaks, as in the value tables of `dbc/kinds/*.dbc`.

The device logic works with these names only; the numbers behind them live in the DBC files (a test
checks that every name here is in the kind file's value tables and back), so no frame layout lives
only in Python.
"""

from __future__ import annotations

from plcnet.cell.model import MachineKind
from plcnet.fieldbus.vocabulary import RESET_CODE, DeviceError, DeviceState

# The Status value tables are the wire's (plcnet.fieldbus.vocabulary): the firmware speaks them.
State = DeviceState
Error = DeviceError


FAULT_ERRORS = frozenset({Error.INTERLOCK, Error.MID_AIR_RELEASE, Error.COLLISION, Error.PART_CLAMPED})

NONE = "none"
RESET = RESET_CODE

CODES: dict[MachineKind, tuple[str, ...]] = {
    MachineKind.CONVEYOR: ("none", "carry_in", "carry_out", "reset"),
    MachineKind.ROBOT: ("none", "move", "approach", "retreat", "grip", "release", "home", "reset"),
    MachineKind.MACHINING_CENTER: ("none", "clamp", "unclamp", "process", "reset"),
}

# Status signals beyond State, Code, Seq and Error, per kind (the kind files' names).
STATUS_FLAGS: dict[MachineKind, tuple[str, ...]] = {
    MachineKind.CONVEYOR: ("PartPresent", "Running"),
    MachineKind.ROBOT: ("Position", "GripperClosed", "Holding", "Moving"),
    MachineKind.MACHINING_CENTER: ("ViceClamped", "Processing", "PartPresent", "ProcessedPart"),
}

# Documented defaults (seconds) for timings a cell file leaves out.
DEFAULT_TIMINGS: dict[MachineKind, dict[str, float]] = {
    MachineKind.CONVEYOR: {"carry_s": 1.0},
    MachineKind.ROBOT: {
        "move_s": 0.5, "approach_s": 0.2, "retreat_s": 0.2, "grip_s": 0.1, "release_s": 0.1,
    },
    MachineKind.MACHINING_CENTER: {"clamp_s": 0.2, "unclamp_s": 0.2, "process_s": 2.0},
}
