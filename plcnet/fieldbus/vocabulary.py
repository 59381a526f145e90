"""The words of the wire: the value tables of the signals both ends of a frame must agree on.

The numbers behind these names live in the DBC files (`dbc/coordination.dbc`, `dbc/kinds/*.dbc`:
their `VAL_` tables); cantools decodes a frame's choices to these names and encodes them back, so
no frame layout lives only in Python. A test checks each enum against the tables it names. Each is
a `StrEnum`, so a decoded signal value (a plain `str`) compares equal to its member.
"""

from __future__ import annotations

from enum import StrEnum


class DeviceState(StrEnum):
    """`<M>_Status.State`: what a machine's firmware is doing (every kind file)."""

    IDLE = "idle"
    BUSY = "busy"  # executing Status.Code
    DONE = "done"  # Status.Code completed
    ERROR = "error"  # Status.Code was refused or failed; Status.Error says why
    FAULT = "fault"  # latched until a reset command


class DeviceError(StrEnum):
    """`<M>_Status.Error`: why a command was refused (State=error) or the device is in fault."""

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


# The `<M>_Command.Code` every kind has: clear the device's fault (and the command it lost).
RESET_CODE = "reset"


class NodeState(StrEnum):
    """`<N>_Heartbeat.State`: a controller's state, as its heartbeat says it."""

    INIT = "init"
    RUN = "run"
    HOLD = "hold"
    FAULT = "fault"
    STOP = "stop"


class ReportState(StrEnum):
    """`<M>_Report.State`: a participant's part of a global transition reported or withdrawn."""

    WITHDRAWN = "withdrawn"
    ENABLED = "enabled"


class SyncKind(StrEnum):
    """`<M>_Sync.Kind`: a direct synchronisation's request or reply, or interlock bits (Fig. 8)."""

    REQUEST = "request"
    REPLY = "reply"
    INTERLOCK = "interlock"


class FaultCode(StrEnum):
    """`<N>_Fault.Code`: why a controller reports a fault of itself or its machine."""

    CLEARED = "cleared"
    REFUSED = "refused"  # the device refused a command (State=error)
    TIMEOUT = "timeout"
    INTERLOCK = "interlock"  # the device tripped an interlock (State=fault)
    STALL = "stall"  # a command not done in time
    SILENT = "silent"  # the device's Status stopped
    BAD_FRAMES = "bad_frames"
    SCAN_OVERRUN = "scan_overrun"  # the scan watchdog
    CRASH = "crash"
    PROTOCOL = "protocol"
    INTERNAL = "internal"  # the controller (or the firmware) failed inside
    NOT_AT_REST = "not_at_rest"  # a cold start (no retained state) found its machine mid-task
    MISMATCH = "mismatch"  # the machine contradicts the controller's retained state
    INTRUSION = "intrusion"  # a burst of secured frames of one id failed their MAC or freshness


# Which message's signal each vocabulary is the value table of (template name, signal).
VALUE_TABLES: dict[type[StrEnum], tuple[str, str]] = {
    DeviceState: ("Status", "State"),
    DeviceError: ("Status", "Error"),
    NodeState: ("Heartbeat", "State"),
    ReportState: ("Report", "State"),
    SyncKind: ("Sync", "Kind"),
    FaultCode: ("Fault", "Code"),
}
