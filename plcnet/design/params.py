"""What a parameter's value must be, checked where the value meets the cell.

Library nets and the machine kinds' commands declare their parameters' types
(`plcnet.design.vocabulary.PARAM_TYPES`); the value a cell gives one must then name something the
emulated plant will accept: a `move` to a workplace, or a handover whose two poses do not meet,
would be refused by the robot only once the cell runs. Here it is an `InputError` when the cell
is designed (rule `operation-param` of the rule book).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from plcnet.cell.model import Cell
from plcnet.errors import InputError

RULE = "operation-param"


def check_value(name: str, type_: str | None, value: Any, cell: Cell, where: str | None = None) -> None:
    """Raise when `value` is not what a parameter of `type_` must be in this cell."""
    problem = value_problem(type_, value, cell)
    if problem:
        raise InputError(f"parameter {name!r}: {problem}", where=where, rule=RULE)


def check_meeting(name: str, other: str, values: Mapping[str, Any], cell: Cell,
                  where: str | None = None) -> None:
    """A pose that must meet another one's: the cell says so under `positions:` (`meets:`)."""
    mine, theirs = str(values[name]), str(values[other])
    if cell.meets(mine) != theirs:
        raise InputError(
            f"parameters {other!r} and {name!r}: {theirs!r} and {mine!r} do not meet (a handover needs "
            f"two robot positions whose grippers meet: `{mine}: {{meets: {theirs}}}` under positions)",
            where=where,
            rule=RULE,
        )


def value_problem(type_: str | None, value: Any, cell: Cell) -> str:
    """Why `value` is not a `type_` of the cell ("" when it is)."""
    if type_ is None:
        return ""
    if type_ == "integer":
        if isinstance(value, bool) or not isinstance(value, int):
            return f"{value!r} is not a whole number"
        return ""
    text = str(value)
    workplaces = {w.name: w for w in cell.workplaces}
    if type_ == "position":
        if text in cell.position_names:
            return ""
        if text in workplaces:
            return f"{text!r} is a workplace (of {workplaces[text].machine}), not a robot position"
        return f"{text!r} is no robot position of the cell ({', '.join(cell.position_names) or 'none'})"
    # workplace
    if text not in workplaces:
        if text in cell.position_names:
            return f"{text!r} is a robot position, not a workplace"
        return f"{text!r} is no workplace of the cell ({', '.join(workplaces) or 'none'})"
    if workplaces[text].approach is None:
        return f"workplace {text!r} has no approach position for a robot to enter it from"
    return ""
