"""Recordings of the paper's cell for the rotation and fault replay tests: a fast copy of the cell
for the real clock, and runs with a stalled scheduler or a crashed controller, recorded as
`plcnet run --record X --record-rotate T` records them."""

from __future__ import annotations

import re
import shutil
import time
from collections.abc import Callable
from pathlib import Path

from mcap.records import Attachment, Channel, Header, Message, Metadata, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer

from plcnet.runtime.cellrun import CellRun
from plcnet.runtime.launch import Recording, build_run, open_recording
from plcnet.runtime.rotation import parse_rotation

REPO = Path(__file__).resolve().parents[2]
CELL = REPO / "cells" / "robot_cell.yaml"


def fast_cell(folder: Path) -> Path:
    """A copy of the paper's cell with every machine timing a tenth, so a real-clock run makes a
    workpiece in about a second (scan cycles and heartbeats as they are)."""
    cells = folder / "cells"
    shutil.copytree(CELL.parent / "library", cells / "library")
    text = CELL.read_text(encoding="utf-8")
    text = re.sub(r"(\w+_s): ([0-9.]+)", lambda m: f"{m.group(1)}: {float(m.group(2)) / 10:g}", text)
    path = cells / "fast_cell.yaml"
    path.write_text(text, encoding="utf-8")
    return path


def record_rotated(
    cell: Path, path: Path, clock: str, rotate: str, until: float,
    faults: Callable[[CellRun, Recording], None],
) -> list[Path]:
    """Run `cell` for `until` s of run time after its start (which takes a while on a loaded
    host) recorded to rotated parts of `path`, with `faults` scheduling what goes wrong (given the
    started run and its recording); the parts written."""
    bus = f"virtual:rot-{path.parent.name}" if clock == "real" else None
    run, _ = build_run(str(cell), bus=bus, clock=clock)
    with run, open_recording(run, path, bus, clock, parse_rotation(rotate)) as recording:
        assert recording is not None
        run.start()
        faults(run, recording)
        run.run(until=run.scheduler.now() + until)
        run.hold_and_stop()
        recording.finish(run)
        return list(recording.paths)


def stall(run: CellRun, at: float, seconds: float) -> None:
    """The scheduler thread blocked for `seconds` at run time `at` (a host that froze): every
    scan due meanwhile starts that late."""
    run.scheduler.at(at, lambda: time.sleep(seconds), "test.stall")


def relabel(source: Path, target: Path, part: str) -> None:
    """A copy of a recording whose metadata says it is part `part` (every other record as it was)."""
    with open(source, "rb") as src, open(target, "wb") as dst:
        writer = Writer(dst, compression=CompressionType.ZSTD)
        schemas: dict[int, int] = {}
        channels: dict[int, int] = {}
        for record in StreamReader(src, skip_magic=False).records:
            if isinstance(record, Header):
                writer.start(profile=record.profile, library=record.library)
            elif isinstance(record, Schema) and record.id not in schemas:
                schemas[record.id] = writer.register_schema(record.name, record.encoding, record.data)
            elif isinstance(record, Channel) and record.id not in channels:
                channels[record.id] = writer.register_channel(
                    record.topic, record.message_encoding, schemas.get(record.schema_id, 0),
                    dict(record.metadata))
            elif isinstance(record, Message):
                writer.add_message(channels[record.channel_id], record.log_time, record.data,
                                   record.publish_time, record.sequence)
            elif isinstance(record, Attachment):
                writer.add_attachment(record.log_time, record.create_time, record.name,
                                      record.media_type, record.data)
            elif isinstance(record, Metadata):
                metadata = dict(record.metadata)
                if "part" in metadata:
                    metadata["part"] = part
                writer.add_metadata(record.name, metadata)
        writer.finish()
