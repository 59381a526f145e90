"""One clock per recording: every time in a `--clock sim` recording is simulated time.

Why: a recording is the evidence of what the cell did; two clocks in one file (python-can's wall
clock inside the input images, simulated time everywhere else) make its times incomparable. The
wall-clock start is kept once, in the metadata (`wall_start`), and `replay --verify` holds every
frame inside an input image to its scan's time, so a stamp altered there is caught. Recordings
made before (no `wall_start`) still verify.
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from datetime import UTC, datetime, timedelta
from pathlib import Path
from typing import Any

import pytest
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer

from plcnet.cli import main
from plcnet.testing.tamper import tamper
from plcnet.trace.codec import channel_codec
from plcnet.trace.records import NS_PER_S, CellEvent, ControlInputs, EventKind
from plcnet.trace.replay import WALL_START, RecordedRun

REPO = Path(__file__).resolve().parents[2]
CELL = REPO / "cells" / "robot_cell.yaml"
INPUTS = ControlInputs.TOPIC.topic


@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("clock") / "sim.mcap"
    code = main(["run", str(CELL), "--clock", "sim", "--workpieces", "1", "--record", str(path), "--quiet"])
    assert code == 0
    return path


def _stamps(value: Any) -> Iterator[int]:
    """Every time inside a message's JSON (`{"sec": .., "nsec": ..}`), in ns."""
    if isinstance(value, dict):
        if set(value) == {"sec", "nsec"}:
            yield value["sec"] * NS_PER_S + value["nsec"]
            return
        for item in value.values():
            yield from _stamps(item)
    elif isinstance(value, list):
        for item in value:
            yield from _stamps(item)


def _json_of(schema: Any, channel: Any, data: bytes) -> list[Any]:
    """A message's JSON: the message itself, or each record of a binary batch."""
    codec = channel_codec(channel.message_encoding, schema.name)
    if codec is None:
        return [json.loads(data)]
    return [record.to_json() for _t, _seq, record in codec.records(data)]


def _every_time(path: Path) -> dict[str, list[int]]:
    """Per topic: each message's log and publish time and every time inside it."""
    times: dict[str, list[int]] = {}
    with open(path, "rb") as file:
        for schema, channel, message in make_reader(file).iter_messages():
            found = times.setdefault(channel.topic, [])
            found += [message.log_time, message.publish_time]
            found += _stamps(_json_of(schema, channel, message.data))
    return times


def _run_end_ns(path: Path) -> int:
    stops = [e.time_ns for e in RecordedRun(path).reader.records(CellEvent) if e.kind is EventKind.STOP]
    assert stops, "the run's controllers logged their stop"
    return max(stops)


def test_every_time_of_every_topic_is_simulated_time_within_the_run(recording: Path) -> None:
    times = _every_time(recording)
    end = _run_end_ns(recording)
    assert end < 3600 * NS_PER_S  # one workpiece: minutes of simulated time, not a wall-clock date
    assert {INPUTS, "/can/frames", "/can/decoded", "/net/firings", "/cell/events"} <= set(times)
    for topic, found in times.items():
        outside = [t for t in found if not 0 <= t <= end]
        assert not outside, f"{topic}: {len(outside)} time(s) outside [0, {end}] ns, e.g. {outside[0]}"
    # the frames inside each input image carry its scan's time
    for inputs in RecordedRun(recording).reader.records(ControlInputs):
        assert inputs.frames and {f.time_ns for f in inputs.frames} == {inputs.time_ns}


def test_the_wall_clock_start_is_kept_once_in_the_metadata(recording: Path) -> None:
    run = RecordedRun(recording)
    assert run.stamps_on_run_clock
    start = datetime.fromisoformat(run.metadata[WALL_START])
    assert start.tzinfo is not None
    assert abs(datetime.now(UTC) - start) < timedelta(hours=1)  # made by this test session


def test_the_recording_verifies(recording: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["replay", str(recording), "--verify"]) == 0
    assert "match the recording" in capsys.readouterr().out


def test_a_stamp_altered_inside_an_input_image_is_caught(
    recording: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    target = tmp_path / "stamp.mcap"

    def later(value: Any) -> Any:
        value["frames"][0]["timestamp"]["nsec"] += 1  # one nanosecond: still inside the run
        return value

    changed = tamper(recording, target, INPUTS, later, where=lambda v: v["node"] == "R", nth=5)
    assert main(["replay", str(target), "--verify"]) == 1
    err = capsys.readouterr().err
    at = f"t={changed.time_ns / NS_PER_S:.6f} s R {INPUTS}"
    drained, stamped = (f"{ns // NS_PER_S}.{ns % NS_PER_S:09d}"
                        for ns in (changed.time_ns, changed.time_ns + 1))
    assert f"divergence at {at}: expected " in err
    assert f"stamped t={drained} s (its drain's time), found it stamped t={stamped} s" in err


def test_a_recording_without_a_wall_clock_start_verifies_as_before(
    recording: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """An older recording: no `wall_start`, input frames stamped by python-can's wall clock."""
    target = tmp_path / "old.mcap"
    wall = 1_797_286_715

    def wall_clock(value: Any) -> Any:
        for frame in value["frames"]:
            frame["timestamp"]["sec"] += wall
        return value

    _rewrite_old(recording, target, wall_clock)
    run = RecordedRun(target)
    assert not run.stamps_on_run_clock
    assert any(f.time_ns > wall * NS_PER_S for i in run.reader.records(ControlInputs) for f in i.frames)
    assert main(["replay", str(target), "--verify"]) == 0
    assert "match the recording" in capsys.readouterr().out


def _rewrite_old(source: Path, target: Path, change: Any) -> None:
    """`source` as a recording from before `wall_start`: metadata without it, every input image's
    frames changed by `change`."""
    with open(source, "rb") as src, open(target, "wb") as out:
        reader = make_reader(src)
        writer = Writer(out, compression=CompressionType.ZSTD)
        header = reader.get_header()
        writer.start(profile=header.profile, library=header.library)
        for record in reader.iter_metadata():
            writer.add_metadata(record.name, {k: v for k, v in record.metadata.items() if k != WALL_START})
        for record in reader.iter_attachments():
            writer.add_attachment(record.log_time, record.create_time, record.name, record.media_type,
                                  record.data)
        summary = reader.get_summary()
        assert summary is not None
        schemas = {sid: writer.register_schema(s.name, s.encoding, s.data)
                   for sid, s in summary.schemas.items()}
        channels = {cid: writer.register_channel(c.topic, c.message_encoding, schemas[c.schema_id])
                    for cid, c in summary.channels.items()}
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            data = message.data
            codec = channel_codec(channel.message_encoding, schema.name)
            if channel.topic == INPUTS and codec is not None:  # a batch: each record changed
                entries = codec.records(data)
                changed = [ControlInputs.from_json(change(record.to_json())) for _t, _seq, record in entries]
                _log_time, data = codec.encode(changed, [entry[1] for entry in entries])
            elif channel.topic == INPUTS:
                data = json.dumps(change(json.loads(data)), separators=(",", ":")).encode()
            writer.add_message(channels[channel.id], message.log_time, data, message.publish_time,
                               message.sequence)
        writer.finish()
