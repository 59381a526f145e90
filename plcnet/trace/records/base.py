"""What every record of a recording shares: its topic, its JSON, and strict reading of its fields.

A record is a frozen dataclass for one message of one topic. `to_json()` gives the JSON object
the recorder writes (keys in the order recordings have always had them, so the bytes on disk do not
change), `from_json()` reads one back and raises `RecordError` for anything its schema does not
allow: a missing field, a string where a number belongs. That strictness is what lets the reader
tell a damaged recording from a good one instead of passing a half-read record on.

Maps inside records (decoded signals, a device's state, an event's details, a command's
parameters) are plain dicts: treat them as read-only.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Mapping
from typing import Any, ClassVar, Self

from plcnet.trace.schemas import Topic

NS_PER_S = 1_000_000_000

JsonScalar = float | int | str | bool | None
_SCALARS = (float, int, str, bool, type(None))


class RecordError(ValueError):
    """A message whose JSON is not what its topic's schema says (the reader names where it is)."""


def _jsonable(value: object) -> object:
    """`json.dumps` fallback for what callers hand the recorder: cantools' NamedSignalValue as its
    name, dataclasses as dicts, sets and tuples as lists, bytes as hex."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return dataclasses.asdict(value)
    name = getattr(value, "name", None)
    if isinstance(name, str):
        return name
    if isinstance(value, (set, frozenset, tuple)):
        return list(value)
    if isinstance(value, bytes):
        return value.hex()
    return str(value)


compact_json = json.JSONEncoder(separators=(",", ":"), default=_jsonable).encode


class TraceRecord:
    """The base of every record: the topic it belongs to and the two directions of its JSON."""

    __slots__ = ()
    TOPIC: ClassVar[Topic]
    time_ns: int  # its log time: a field of each record, or a property of its frame's

    def to_json(self) -> dict[str, Any]:  # pragma: no cover - every record defines it
        raise NotImplementedError

    @classmethod
    def from_json(cls, data: Any) -> Self:  # pragma: no cover - every record defines it
        raise NotImplementedError

    def json_bytes(self) -> bytes:
        """The message as the recorder writes it: compact JSON."""
        return compact_json(self.to_json()).encode()


# -- time --------------------------------------------------------------------------------------


def split_time(seconds: float) -> tuple[int, int]:
    """Float seconds to (sec, nsec), rounded to the nearest nanosecond."""
    sec = int(seconds)
    nsec = round((seconds - sec) * NS_PER_S)
    if nsec >= NS_PER_S:
        return sec + 1, nsec - NS_PER_S
    return sec, nsec


def time_ns_of(seconds: float) -> int:
    """`split_time` as one number of nanoseconds (its arithmetic, inline: every record's time)."""
    sec = int(seconds)
    return sec * NS_PER_S + round((seconds - sec) * NS_PER_S)


def seconds_of(time_ns: int) -> float:
    """Nanoseconds to float seconds as `sec + nsec / 1e9`, the way recordings have always been read."""
    sec, nsec = divmod(time_ns, NS_PER_S)
    return sec + nsec / NS_PER_S


def time_json(time_ns: int) -> dict[str, int]:
    sec, nsec = divmod(time_ns, NS_PER_S)
    return {"sec": sec, "nsec": nsec}


# -- reading fields strictly -------------------------------------------------------------------


def json_object(data: Any, what: str = "the message") -> dict[str, Any]:
    if type(data) is not dict:
        raise RecordError(f"{what} is not a JSON object")
    return data


def field(data: Mapping[str, Any], key: str) -> Any:
    try:
        return data[key]
    except KeyError:
        raise RecordError(f"no field {key!r}") from None


def _wrong(key: str, value: Any, expected: str) -> RecordError:
    shown = repr(value)
    if len(shown) > 40:
        shown = shown[:37] + "..."
    return RecordError(f"field {key!r} is {shown}, not {expected}")


def text(data: Mapping[str, Any], key: str) -> str:
    value = field(data, key)
    if type(value) is not str:
        raise _wrong(key, value, "a string")
    return value


def optional_text(data: Mapping[str, Any], key: str) -> str | None:
    value = field(data, key)
    if value is not None and type(value) is not str:
        raise _wrong(key, value, "a string or null")
    return value


def integer(data: Mapping[str, Any], key: str) -> int:
    value = field(data, key)
    if type(value) is not int:
        raise _wrong(key, value, "an integer")
    return value


def count(data: Mapping[str, Any], key: str) -> int:
    value = integer(data, key)
    if value < 0:
        raise _wrong(key, value, "a count (>= 0)")
    return value


def optional_integer(data: Mapping[str, Any], key: str) -> int | None:
    value = field(data, key)
    if value is not None and type(value) is not int:
        raise _wrong(key, value, "an integer or null")
    return value


def number(data: Mapping[str, Any], key: str) -> float:
    """A JSON number, kept as it was read (an int stays an int, so it is written back the same)."""
    value = field(data, key)
    if type(value) is not float and type(value) is not int:
        raise _wrong(key, value, "a number")
    return value


def boolean(data: Mapping[str, Any], key: str) -> bool:
    value = field(data, key)
    if type(value) is not bool:
        raise _wrong(key, value, "true or false")
    return value


def mapping(data: Mapping[str, Any], key: str) -> dict[str, Any]:
    value = field(data, key)
    if type(value) is not dict:
        raise _wrong(key, value, "an object")
    return value


def scalars(data: Mapping[str, Any], key: str) -> dict[str, JsonScalar]:
    """An object whose values are numbers, strings, booleans or null (decoded signals)."""
    value = mapping(data, key)
    for name, item in value.items():
        if not isinstance(item, _SCALARS):
            raise _wrong(f"{key}.{name}", item, "a number, string, boolean or null")
    return value


def scalar(data: Mapping[str, Any], key: str) -> JsonScalar:
    value = field(data, key)
    if not isinstance(value, _SCALARS):
        raise _wrong(key, value, "a number, string, boolean or null")
    return value


def strings(data: Mapping[str, Any], key: str) -> tuple[str, ...]:
    value = field(data, key)
    if type(value) is not list or any(type(item) is not str for item in value):
        raise _wrong(key, value, "a list of strings")
    return tuple(value)


def items(data: Mapping[str, Any], key: str) -> list[Any]:
    value = field(data, key)
    if type(value) is not list:
        raise _wrong(key, value, "a list")
    return value


def one_of(data: Mapping[str, Any], key: str, allowed: frozenset[str]) -> str:
    value = field(data, key)
    if type(value) is not str or value not in allowed:
        raise _wrong(key, value, " or ".join(sorted(allowed)))
    return value


def timestamp(data: Mapping[str, Any], key: str = "timestamp") -> int:
    """A `{sec, nsec}` time as nanoseconds."""
    stamp = mapping(data, key)
    sec, nsec = integer(stamp, "sec"), integer(stamp, "nsec")
    if sec < 0 or not 0 <= nsec < NS_PER_S:
        raise _wrong(key, stamp, "a time {sec >= 0, 0 <= nsec < 1e9}")
    return sec * NS_PER_S + nsec
