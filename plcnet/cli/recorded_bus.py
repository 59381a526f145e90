"""The bus a recording ran on, for `plcnet trace`'s bus load: its bit rates and its CAN FD bits.

The rates come from the attached cell file's `bus:` (`bitrate`, `data_bitrate`), the file the
metadata's `cell_attachment` names (else the attachment named as the metadata's `cell_file`):
what every node of the run opened its bus with and the simulated wire timed frames at. On
SocketCAN the kernel sets the rates (`ip link`); the cell file says what the cell expects of it.
A recording without a cell file (one from `can_logger`, say) says neither: its FD frames that
switch bit rate are then counted at the nominal rate throughout, an upper bound of their load.
An FD frame's bits are counted on the frame itself (`plcnet.fieldbus.bits.fd_bits`).
"""

from __future__ import annotations

import posixpath

from plcnet.cell.load import parse_bus
from plcnet.errors import InputError
from plcnet.fieldbus.bits import fd_bits
from plcnet.trace.busload import RecordedBus
from plcnet.trace.reader import TraceReader
from plcnet.trace.records import RawFrame

NO_CELL_FILE = "the recording names no attached cell file"


def recorded_bus(reader: TraceReader, info: dict[str, str]) -> RecordedBus:
    """The recording's bus as its attached cell file gives it (`info`: its plcnet metadata)."""
    attachments = {item.name: item.data for item in reader.attachments()}
    name = cell_attachment(info, list(attachments))
    if name is None:
        return RecordedBus(_phase_bits, None, None, NO_CELL_FILE)
    try:
        timing = parse_bus(attachments[name].decode("utf-8", errors="replace"), name)
    except InputError as exc:  # the place inside the attachment, the recording as the file
        where = ":".join(part for part in (exc.file, exc.where) if part)
        raise InputError(f"attachment {where}: {exc.message}", reader.path) from None
    source = f"bus: of the attached cell file {name}" + ("" if timing.bitrate else ", an ideal wire")
    return RecordedBus(_phase_bits, timing.bitrate or None, timing.data_bitrate, source)


def cell_attachment(info: dict[str, str], names: list[str]) -> str | None:
    """The attachment that is the run's cell file: as the metadata names it, else by the original
    file's name (recordings from before `cell_attachment`); None without one."""
    named = info.get("cell_attachment")
    if named:
        return named if named in names else None
    base = posixpath.basename((info.get("cell_file") or "").replace("\\", "/"))
    matches = [n for n in names if base and posixpath.basename(n) == base and not n.startswith("dbc/")]
    return matches[0] if len(matches) == 1 else None


def _phase_bits(frame: RawFrame) -> tuple[int, int]:
    """`fd_bits` of a recorded frame (counted on each: a secured frame's freshness value and MAC
    make nearly every one different)."""
    return fd_bits(frame.frame_id, frame.extended, frame.brs, frame.esi, frame.data)
