"""Column helpers of the binary batches: time and order deltas, a batch's name table, scalar
values and raw CAN frames in columns, both ways.

Decoding trusts nothing: a column shorter or longer than the records need, an index outside its
table, an unknown kind or flag is a `RecordError`, as a JSON message missing a field is.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from itertools import accumulate
from typing import Any

import can

from plcnet.trace.records.base import JsonScalar, RecordError, compact_json
from plcnet.trace.records.bus import RawFrame

INT64 = 1 << 63
EXTENDED, REMOTE, ERROR, FD, BRS, ESI, TX = 1, 2, 4, 8, 16, 32, 64
# flags -> (extended, remote, error, fd, brs, esi, direction): one lookup per frame when reading
FLAG_TABLE: tuple[tuple[bool, bool, bool, bool, bool, bool, str], ...] = tuple(
    (bool(f & EXTENDED), bool(f & REMOTE), bool(f & ERROR), bool(f & FD), bool(f & BRS), bool(f & ESI),
     "tx" if f & TX else "rx")
    for f in range(128)
)
# flags -> python-can's (is_extended_id, is_remote_frame, is_error_frame, is_fd, is_rx, bitrate_switch,
# error_state_indicator)
MESSAGE_FLAGS: tuple[tuple[bool, bool, bool, bool, bool, bool, bool], ...] = tuple(
    (bool(f & EXTENDED), bool(f & REMOTE), bool(f & ERROR), bool(f & FD), not f & TX, bool(f & BRS),
     bool(f & ESI))
    for f in range(128)
)


def deltas(values: Sequence[int]) -> list[int]:
    """The first value, then each value minus the one before it."""
    return [b - a for a, b in zip((0, *values), values, strict=False)]


def sums(column: Iterable[int]) -> list[int]:
    """The values `deltas` was made from."""
    return list(accumulate(column))


def message_flags(msg: can.Message, tx: bool = False) -> int:
    """`frame_flags` of a python-can message (the recorder's hot paths take messages as they are)."""
    return (
        (EXTENDED if msg.is_extended_id else 0) | (REMOTE if msg.is_remote_frame else 0)
        | (ERROR if msg.is_error_frame else 0) | (FD if msg.is_fd else 0) | (BRS if msg.bitrate_switch else 0)
        | (ESI if msg.error_state_indicator else 0) | (TX if tx else 0)
    )


def frame_flags(frame: RawFrame, tx: bool = False) -> int:
    return (
        (EXTENDED if frame.extended else 0) | (REMOTE if frame.remote else 0) | (ERROR if frame.error else 0)
        | (FD if frame.fd else 0) | (BRS if frame.brs else 0) | (ESI if frame.esi else 0) | (TX if tx else 0)
    )


def check_length(name: str, column: Sequence[Any], expected: int) -> None:
    if len(column) != expected:
        raise RecordError(f"a damaged batch: column {name!r} has {len(column)} values, not {expected}")


class Names:
    """A batch's table of names: each name once, columns hold its index."""

    __slots__ = ("index", "names")

    def __init__(self) -> None:
        self.names: list[str] = []
        self.index: dict[str, int] = {}

    def of(self, name: str) -> int:
        found = self.index.get(name)
        if found is None:
            if type(name) is not str:
                raise TypeError(f"a name is a string, not {name!r}")
            found = self.index[name] = len(self.names)
            self.names.append(name)
        return found

    def optional(self, name: str | None) -> int:
        """Index + 1, 0 for None."""
        return 0 if name is None else self.of(name) + 1


def names_of(strings: Sequence[str], column: Sequence[int]) -> list[str]:
    try:
        return [strings[i] for i in column]
    except IndexError:
        raise RecordError("a damaged batch: a name index outside its table") from None


def optional_names_of(strings: Sequence[str], column: Sequence[int]) -> list[str | None]:
    table: list[str | None] = [None, *strings]
    try:
        return [table[i] for i in column]
    except IndexError:
        raise RecordError("a damaged batch: a name index outside its table") from None


class Scalars:
    """Scalar values (numbers, strings, booleans, null) in typed columns: an int stays an int and a
    float a float, as they do in JSON."""

    __slots__ = ("floats", "ints", "kinds", "names", "texts")

    def __init__(self, names: Names) -> None:
        self.names = names
        self.kinds: list[int] = []
        self.ints: list[int] = []
        self.floats: list[float] = []
        self.texts: list[int] = []

    def add(self, value: object) -> None:
        kind = type(value)
        if kind is bool:
            self.kinds.append(2 if value else 1)
        elif kind is int:
            if -INT64 <= value < INT64:  # type: ignore[operator]
                self.kinds.append(3)
                self.ints.append(value)  # type: ignore[arg-type]
            else:
                self.kinds.append(6)
                self.texts.append(self.names.of(str(value)))
        elif kind is float:
            self.kinds.append(4)
            self.floats.append(value)  # type: ignore[arg-type]
        elif kind is str:
            self.kinds.append(5)
            self.texts.append(self.names.of(value))  # type: ignore[arg-type]
        elif value is None:
            self.kinds.append(0)
        else:  # what JSON would make of it (cantools' NamedSignalValue: its name)
            as_json = compact_json(value)
            self.add(as_json[1:-1] if as_json.startswith('"') else as_json)

    def columns(self) -> dict[str, list[Any]]:
        return {"kind": self.kinds, "ints": self.ints, "floats": self.floats, "texts": self.texts}


def scalars_of(batch: Any, strings: Sequence[str]) -> list[JsonScalar]:
    """The values of a batch's scalar columns, in order."""
    ints, floats, texts = iter(batch.ints), iter(batch.floats), iter(batch.texts)
    values: list[JsonScalar] = []
    add = values.append
    try:
        for kind in batch.kind:
            if kind == 3:
                add(next(ints))
            elif kind == 4:
                add(next(floats))
            elif kind == 5:
                add(strings[next(texts)])
            elif kind == 0:
                add(None)
            elif kind == 1 or kind == 2:
                add(kind == 2)
            elif kind == 6:
                add(int(strings[next(texts)]))
            else:
                raise RecordError(f"a damaged batch: value kind {kind}")
    except (StopIteration, IndexError):
        raise RecordError("a damaged batch: value columns shorter than their kinds") from None
    if next(ints, None) is not None or next(floats, None) is not None or next(texts, None) is not None:
        raise RecordError("a damaged batch: value columns longer than their kinds")
    return values


class Frames:
    """Raw CAN frames in columns: id, flags, dlc, size, data one after the other, channel."""

    __slots__ = ("channel", "channels", "data", "dlc", "flags", "id", "size")

    def __init__(self) -> None:
        self.id: list[int] = []
        self.flags: list[int] = []
        self.dlc: list[int] = []
        self.size: list[int] = []
        self.data: list[bytes] = []
        self.channels: dict[object, int] = {}
        self.channel: list[int] = []

    def add(self, frame_id: int, flags: int, dlc: int, data: bytes, channel: object) -> None:
        self.id.append(frame_id)
        self.flags.append(flags)
        self.dlc.append(dlc)
        self.size.append(len(data))
        self.data.append(data)
        key = (type(channel), channel)  # 1 and "1" are different channels
        index = self.channels.get(key)
        if index is None:
            if channel is not None and type(channel) is not str and type(channel) is not int:
                raise TypeError(f"a bus channel is a name or a number, not {channel!r}")
            index = self.channels[key] = len(self.channels)
        self.channel.append(index)

    def columns(self, channel_class: Any) -> dict[str, Any]:
        table = []
        for kind, name in self.channels:
            if name is None:
                table.append(channel_class())
            elif kind is str:
                table.append(channel_class(text=name))
            else:
                table.append(channel_class(number=name))
        return {
            "id": self.id, "flags": self.flags, "dlc": self.dlc, "size": self.size,
            "data": b"".join(self.data), "channels": table, "channel": self.channel,
        }


def channels_of(batch: Any) -> list[str | int | None]:
    table: list[str | int | None] = []
    for item in batch.channels:
        which = item.WhichOneof("value")
        table.append(None if which is None else item.text if which == "text" else item.number)
    return table


def frame_columns(
    batch: Any, count: int, mutable: bool = False
) -> tuple[list[int], list[int], list[int], list[Any], list[Any]]:
    """ids, flags, dlcs, data and channels of `count` frames, each column checked; the data as
    `bytearray`s with `mutable` (what a python-can message holds: it takes them as they are)."""
    ids, flags, dlcs, sizes = list(batch.id), list(batch.flags), list(batch.dlc), list(batch.size)
    columns = (("id", ids), ("flags", flags), ("dlc", dlcs), ("size", sizes), ("channel", batch.channel))
    for name, column in columns:
        check_length(name, column, count)
    blob = bytearray(batch.data) if mutable else batch.data
    ends = sums(sizes)
    total = ends[-1] if ends else 0
    if total != len(blob):
        raise RecordError(f"a damaged batch: {len(blob)} bytes of data, the sizes say {total}")
    data = [blob[a:b] for a, b in zip((0, *ends), ends, strict=False)]
    table = channels_of(batch)
    try:
        channels = [table[i] for i in batch.channel]
    except IndexError:
        raise RecordError("a damaged batch: a channel index outside its table") from None
    too_big = max(flags, default=0) >= len(FLAG_TABLE) or max(dlcs, default=0) > 64
    if too_big or max(ids, default=0) > 0x1FFFFFFF:
        raise RecordError("a damaged batch: a frame's flags, id or dlc out of range")
    return ids, flags, dlcs, data, channels
