"""What "at rest" means for each kind of machine, read from its decoded `<M>_Status`.

A controller that starts without a retained state infers its marking from its machine only when
that is unambiguous, and `plcnet home` brings a cell's machines to this state; both ask here, so
the two never disagree. At rest is the state a cell's local nets expect at their initial marking:

- every kind: State idle or done (not busy, not error, not fault);
- robot: at its home position, not moving, holding nothing, gripper open;
- machining center: vice open, no part in it, not processing;
- conveyor: no part on its workplace, belt not running. This holds for an entry conveyor too: a
  part waiting on it is not at rest, because its local net starts in `<CV>.idle`, whose carry-in
  transition has the internal inhibitive gate `<CV>.part_present` (the cell could never start),
  and a part there belongs to the marking after carry-in, not to the initial one.

`status` is a Status as cantools decodes it with choices decoded (`NamedSignalValue` or plain
names, as `Endpoint.decode` gives them). A signal the kind needs and the Status lacks is never
read as at rest.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from enum import StrEnum
from typing import Any

from plcnet.cell import Cell, Machine, MachineKind
from plcnet.fieldbus import DeviceError, DeviceState, position_codes

# The Status signals only the machine's own commands change: what a restarted controller compares
# with what it retained (sensors such as PartPresent change with the world, not with commands).
ACTUATED: Mapping[MachineKind, tuple[str, ...]] = {
    MachineKind.ROBOT: ("Position", "Holding", "GripperClosed"),
    MachineKind.MACHINING_CENTER: ("ViceClamped",),
    MachineKind.CONVEYOR: (),
}

# Every Status signal the rest of a kind depends on.
NEEDED: Mapping[MachineKind, tuple[str, ...]] = {
    MachineKind.ROBOT: ("State", "Position", "GripperClosed", "Holding", "Moving"),
    MachineKind.MACHINING_CENTER: ("State", "ViceClamped", "Processing", "PartPresent"),
    MachineKind.CONVEYOR: ("State", "PartPresent", "Running"),
}

AT_REST_STATES = frozenset({DeviceState.IDLE, DeviceState.DONE})


class Unrest(StrEnum):
    """Why a machine is not at rest: one word per finding, for a caller that acts on it."""

    MISSING = "missing"  # the Status lacks a signal the kind needs
    FAULT = "fault"
    ERROR = "error"
    BUSY = "busy"
    MOVING = "moving"
    HOLDING = "holding"  # a robot's gripper holds a part
    GRIPPER = "gripper"  # a robot's gripper is closed on nothing
    AWAY = "away"  # a robot away from its home position
    CLAMPED = "clamped"  # a machining center's vice is clamped
    PART = "part"  # a part lies on the machine's workplace (or in its open vice)
    PROCESSING = "processing"
    RUNNING = "running"  # a conveyor's belt runs


@dataclass(frozen=True)
class Finding:
    """One thing that keeps a machine from rest, and how an operator reads it."""

    kind: Unrest
    text: str  # a phrase that follows the machine's name: "at S31 holding a part"


def robot_home(cell: Cell, machine: Machine) -> str:
    """Where a robot rests: its `home`, else the cell's first robot position (as its firmware)."""
    if machine.home is not None:
        return machine.home
    return cell.position_names[0] if cell.positions else ""


def rest_problem(cell: Cell, machine: Machine, status: Mapping[str, Any]) -> str | None:
    """None when the machine is at rest, else one phrase naming it and what is wrong with it."""
    findings = rest_findings(cell, machine, status)
    if not findings:
        return None
    return f"{machine.name} " + ", ".join(f.text for f in findings)


def rest_findings(cell: Cell, machine: Machine, status: Mapping[str, Any]) -> tuple[Finding, ...]:
    """Everything that keeps the machine from rest, most urgent first (empty: at rest)."""
    missing = [name for name in NEEDED[machine.kind] if name not in status]
    if missing:
        return (Finding(Unrest.MISSING, f"reports no {', '.join(missing)} in its Status"),)
    found = list(_state(status))
    if machine.kind is MachineKind.ROBOT:
        found += _robot(cell, machine, status)
    elif machine.kind is MachineKind.MACHINING_CENTER:
        found += _machining_center(status)
    else:
        found += _conveyor(status)
    return tuple(found)


def _state(status: Mapping[str, Any]) -> list[Finding]:
    state = str(status["State"])
    if state in AT_REST_STATES:
        return []
    error = str(status.get("Error", DeviceError.NONE))
    because = f" ({error})" if error != DeviceError.NONE else ""
    if state == DeviceState.FAULT:
        return [Finding(Unrest.FAULT, f"in fault{because}")]
    if state == DeviceState.ERROR:
        return [Finding(Unrest.ERROR, f"in error{because}")]
    if state == DeviceState.BUSY:
        code = status.get("Code")
        return [Finding(Unrest.BUSY, f"busy with {code}" if code is not None else "busy")]
    return [Finding(Unrest.BUSY, f"in state {state}")]


def _flag(status: Mapping[str, Any], name: str) -> bool:
    return bool(int(status[name]))


def position_name(cell: Cell, value: Any) -> str:
    """A decoded Position as a name (a raw code is looked up in the cell's position codes)."""
    if isinstance(value, int):
        names = {code: name for name, code in position_codes(cell).items()}
        return names.get(value, str(value))
    return str(value)


def _robot(cell: Cell, machine: Machine, status: Mapping[str, Any]) -> list[Finding]:
    home = robot_home(cell, machine)
    where = position_name(cell, status["Position"])
    at = "at no known position" if where in ("none", "") else f"at {where}"
    found: list[Finding] = []
    if _flag(status, "Moving"):
        found.append(Finding(Unrest.MOVING, "moving"))
    said = False
    if _flag(status, "Holding"):
        found.append(Finding(Unrest.HOLDING, f"{at} holding a part"))
        said = True
    elif _flag(status, "GripperClosed"):
        found.append(Finding(Unrest.GRIPPER, f"{at} with its gripper closed"))
        said = True
    if where != home:
        found.append(Finding(Unrest.AWAY, f"away from its home {home}" if said
                             else f"{at}, away from its home {home}"))
    return found


def _machining_center(status: Mapping[str, Any]) -> list[Finding]:
    found: list[Finding] = []
    if _flag(status, "Processing"):
        found.append(Finding(Unrest.PROCESSING, "processing"))
    part = _flag(status, "PartPresent")
    if _flag(status, "ViceClamped"):
        found.append(Finding(Unrest.CLAMPED, "vice clamped on a part" if part else "vice clamped"))
    elif part:
        found.append(Finding(Unrest.PART, "has a part in its vice"))
    return found


def _conveyor(status: Mapping[str, Any]) -> list[Finding]:
    found: list[Finding] = []
    if _flag(status, "Running"):
        found.append(Finding(Unrest.RUNNING, "running"))
    if _flag(status, "PartPresent"):
        found.append(Finding(Unrest.PART, "has a part on its workplace"))
    return found
