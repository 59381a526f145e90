"""What a controller could not do mid-run, in words: a fault's text and the detail on record.

A controller that cannot encode a frame, or whose scan raises, must not take the cell down with a
traceback: it faults (the cell holds) and says what failed. The operator reads the text; whoever
looks for the bug finds the exception and its traceback in the recorded fault event.
"""

from __future__ import annotations

import traceback
from collections.abc import Mapping
from typing import Any

from cantools.database.can import Database, Message

MAX_TRACEBACK = 8000  # characters kept of a traceback in the recorded event (the innermost frames)


def exception_text(exc: BaseException) -> str:
    """`Type: message`, on one line."""
    message = " ".join(str(exc).split())
    return f"{type(exc).__name__}: {message}" if message else type(exc).__name__


def detail(exc: BaseException) -> dict[str, str]:
    """The fields a fault event carries about the exception behind it."""
    text = "".join(traceback.format_exception(exc))
    return {"error": exception_text(exc), "traceback": text[-MAX_TRACEBACK:]}


def _number(value: float) -> str:
    return str(int(value)) if float(value).is_integer() else f"{value:g}"


def _signal_problem(signal: Any, value: Any) -> str | None:
    if isinstance(value, str):
        names = [str(name) for name in (signal.choices or {}).values()]
        if value not in names:
            return f"{signal.name} {value!r} is not one of {', '.join(names) or 'its (no) names'}"
        return None
    if isinstance(value, bool) or not isinstance(value, int | float):
        return None
    if signal.maximum is not None and value > signal.maximum:
        return f"{signal.name} {_number(value)} > {_number(signal.maximum)}"
    if signal.minimum is not None and value < signal.minimum:
        return f"{signal.name} {_number(value)} < {_number(signal.minimum)}"
    return None


def encode_problem(database: Database, name: str, signals: Mapping[str, Any] | None) -> str | None:
    """Which given signal values message `name` cannot carry, from its DBC ranges and names."""
    try:
        message: Message = database.get_message_by_name(name)
    except KeyError:
        return f"no message {name}"
    given = dict(signals or {})
    known = {s.name: s for s in message.signals}
    problems = [f"no signal {key}" for key in sorted(given) if key not in known]
    for key, value in given.items():
        if key in known:
            problem = _signal_problem(known[key], value)
            if problem:
                problems.append(problem)
    return "; ".join(problems) or None
