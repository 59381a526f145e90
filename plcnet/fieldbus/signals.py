"""The gate signals a machine's decoded Status means, for controllers and their nets.

A net's gates read named boolean signals such as `R.done`, `R.at_S32` or `MC.vice_clamped`; this
turns one decoded `<M>_Status` (as `Endpoint.decode` gives it: enumerations as names) into them.
It lives in the fieldbus layer, not beside the emulated devices, because the runtime must read
real firmware's Status the same way. Pure: no bus, no state.

Names: `<M>.<state>` for each State (idle, busy, done, error, fault), `<M>.<flag>` for each 1-bit
Status signal in snake case (PartPresent → part_present, ViceClamped → vice_clamped, ...), the
named complements of some flags (`vice_open` = not ViceClamped), and for
a Status with `Position`, `<M>.at_<P>` for every position and workplace of the cell (true when the
robot is there and not moving) and `<M>.moving`.
"""

from __future__ import annotations

import re
from collections.abc import Iterable, Mapping
from typing import Any

from plcnet.cell import Cell, Machine
from plcnet.fieldbus.e2e import E2E_SIGNALS
from plcnet.fieldbus.vocabulary import DeviceState

STATES = tuple(state.value for state in DeviceState)
# Flags whose negation has a name of its own in the nets (an open vice is an unclamped vice).
COMPLEMENTS = {"ViceClamped": "vice_open"}
_NOT_FLAGS = frozenset({"State", "Code", "Seq", "Error", "Position"}) | E2E_SIGNALS
_CAMEL = re.compile(r"(?<=[a-z0-9])(?=[A-Z])")


def snake(name: str) -> str:
    """PartPresent → part_present."""
    return _CAMEL.sub("_", name).lower()


def position_names(cell: Cell) -> tuple[str, ...]:
    """Every place a robot can be: the workplaces, then the robot positions (file order)."""
    return tuple(w.name for w in cell.workplaces) + cell.position_names


def status_signals(
    machine: Machine | str, status: Mapping[str, Any], positions: Iterable[str] | Cell = ()
) -> dict[str, bool]:
    """Gate signals of one decoded Status; `positions` (or the cell) names every `at_` signal."""
    name = machine if isinstance(machine, str) else machine.name
    state = str(status.get("State", ""))
    signals = {f"{name}.{s}": state == s for s in STATES}
    for key, value in status.items():
        if key not in _NOT_FLAGS and isinstance(value, int | bool) and value in (0, 1):
            signals[f"{name}.{snake(key)}"] = bool(value)
            if key in COMPLEMENTS:
                signals[f"{name}.{COMPLEMENTS[key]}"] = not value
    if "Position" in status:
        where = str(status["Position"])
        still = not bool(status.get("Moving", 0))
        names = position_names(positions) if isinstance(positions, Cell) else tuple(positions)
        for place in names:
            signals[f"{name}.at_{place}"] = still and where == place
        if where not in names and where != "none":
            signals[f"{name}.at_{where}"] = still
    return signals


def command_signal(param: str) -> str:
    """A command parameter's signal in `<M>_Command`: program → Program, target → Target."""
    return "".join(part.capitalize() for part in param.split("_"))


def command_signals(code: str, params: Mapping[str, Any], seq: int) -> dict[str, Any]:
    """The signals of a Command frame (without E2E) for a net's command and its sequence number."""
    signals: dict[str, Any] = {"Code": code, "Seq": seq}
    for key, value in params.items():
        signals[command_signal(key)] = value
    return signals
