"""Exporting a recording's CAN frames to the log formats CAN tools read (ASC, BLF, candump, ...).

python-can's writers do the formatting; `can.Logger` picks one by the file suffix.
"""

from __future__ import annotations

import os
import pathlib

import can

from plcnet.errors import InputError
from plcnet.trace.reader import TraceReader


def export_frames(reader: TraceReader, out: str | os.PathLike[str]) -> int:
    """Write every recorded frame to `out` in the format its suffix names; return how many."""
    target = os.fspath(out)
    suffixes = [suffix.lower() for suffix in pathlib.PurePath(target).suffixes]
    if suffixes[-1:] == [".mcap"] or suffixes[-2:] == [".mcap", ".gz"]:
        raise InputError("export to .asc, .blf, .log or another python-can format, not .mcap", target)
    try:
        writer = can.Logger(target)
    except ValueError as exc:
        raise InputError(str(exc), target) from None
    except OSError as exc:
        raise InputError(f"cannot write: {exc.strerror}", target) from None
    count = 0
    with writer:
        for msg in reader.frames():
            writer.on_message_received(msg)
            count += 1
    return count
