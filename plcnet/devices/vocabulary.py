"""The names the firmware speaks, as in the value tables of `dbc/kinds/*.dbc`.

The device logic works with these names only; the numbers behind them live in the DBC files (a test
checks that every name here is in the kind file's value tables and back), so no frame layout lives
only in Python.
"""

from __future__ import annotations

from enum import StrEnum

from plcnet.cell.model import MachineKind


class State(StrEnum):
    IDLE = "idle"
    BUSY = "busy"  # executing Status.Code
    DONE = "done"  # Status.Code completed
    ERROR = "error"  # Status.Code was refused or failed; Status.Error says why
    FAULT = "fault"  # latched until a reset command


class Error(StrEnum):
    """Why a command was refused (State=error) or why the device is in fault (State=fault)."""

    NONE = "none"
    BUSY = "busy"  # a new command while another is running
    UNKNOWN_CODE = "unknown_code"  # a code this kind does not have
    BAD_TARGET = "bad_target"  # Target is not a position the command can go to
    PART_PRESENT = "part_present"  # carry_in with a part already on the workplace
    NO_PART = "no_part"  # carry_out, grip, clamp or process with nothing there
    GRIPPER_FULL = "gripper_full"  # grip while holding a part
    GRIPPER_EMPTY = "gripper_empty"  # release while holding nothing
    WRONG_POSITION = "wrong_position"  # the robot is not where the command starts from
    VICE_OPEN = "vice_open"  # process or unclamp with the vice open
    VICE_CLAMPED = "vice_clamped"  # clamp with the vice already clamped
    PART_PROCESSED = "part_processed"  # process a part whose route has this operation done already
    ROBOT_IN_WORKSPACE = "robot_in_workspace"  # a conveyor or a program starts with a robot inside
    # Faults (latched): interlock violations the firmware detects before it moves.
    INTERLOCK = "interlock"  # entering a workplace whose machine is working
    MID_AIR_RELEASE = "mid_air_release"  # release outside a workplace
    COLLISION = "collision"  # entering with a part where a part already is, or where a robot is
    PART_CLAMPED = "part_clamped"  # pulling a gripped part out of a clamped vice
    NOT_DUE = "not_due"  # process a part whose route does not have this operation next
    INJECTED = "injected"  # the default error of an injected `fail`
    INTERNAL = "internal"  # the firmware itself failed (an emulator bug): latched like a fault


FAULT_ERRORS = frozenset({Error.INTERLOCK, Error.MID_AIR_RELEASE, Error.COLLISION, Error.PART_CLAMPED})

NONE = "none"
RESET = "reset"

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
