"""Recording every topic and reading it back: JSON against the schemas, order, metadata, bad files."""

from __future__ import annotations

import json
import random
import threading
from collections import Counter
from pathlib import Path
from typing import TypeVar

import can
import jsonschema
import pytest
from cantools.database.namedsignalvalue import NamedSignalValue
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from mcap.reader import make_reader
from trace_samples import START, chunk_layout, sample_frames

from plcnet.errors import InputError
from plcnet.trace import Recorder, TraceReader
from plcnet.trace.records import (
    RECORD_BY_TOPIC,
    TOPICS,
    CanDecoded,
    CanFrame,
    CanRejected,
    CellEvent,
    ControlInputs,
    DeviceState,
    EventKind,
    NetFiring,
    NetGate,
    ScanStats,
    TraceRecord,
    Workpiece,
    split_time,
    time_ns_of,
)

R = TypeVar("R", bound=TraceRecord)


def test_every_message_validates_against_its_channel_schema(sample: Path) -> None:
    with open(sample, "rb") as file:
        reader = make_reader(file)
        summary = reader.get_summary()
        assert summary is not None
        channels = {channel.topic: channel for channel in summary.channels.values()}
        assert set(channels) == {topic.topic for topic in TOPICS}
        validators = {}
        for topic, channel in channels.items():
            schema = summary.schemas[channel.schema_id]
            if channel.message_encoding == "protobuf":  # a batch: its schema, as Foxglove reads it
                assert schema.encoding == "protobuf"
                files = descriptor_pb2.FileDescriptorSet.FromString(schema.data)
                pool = descriptor_pool.DescriptorPool()
                for file_proto in files.file:
                    pool.Add(file_proto)
                parse = message_factory.GetMessageClass(pool.FindMessageTypeByName(schema.name)).FromString
                validators[topic] = lambda data, parse=parse: parse(data).time or 1 / 0  # no empty batch
                continue
            assert (schema.encoding, channel.message_encoding) == ("jsonschema", "json")
            assert json.loads(schema.data) == RECORD_BY_TOPIC[topic].TOPIC.schema
            validators[topic] = jsonschema.Draft202012Validator(json.loads(schema.data)).validate
        seen = set()
        for _, channel, message in reader.iter_messages():
            data = message.data if channel.message_encoding == "protobuf" else json.loads(message.data)
            validators[channel.topic](data)
            seen.add(channel.topic)
    # a snapshot only where a rotated recording's part begins, wire timing only on a timed simulated
    # wire, fates only where a fault injector acted between a sender and the wire
    assert seen == set(channels) - {"/snapshot", "/can/wire", "/can/fate"}


def test_frames_round_trip_exactly(tmp_path: Path) -> None:
    odd = [
        can.Message(
            timestamp=START + 1.5, arbitration_id=0x1ABCDEF0, is_extended_id=True, data=b"\xff" * 8, channel=3
        ),
        can.Message(
            timestamp=START + 2.0, arbitration_id=0x123, is_extended_id=False, data=b"", channel=None
        ),
        can.Message(
            timestamp=START + 2.5, arbitration_id=0x10, is_fd=True, bitrate_switch=True, data=bytes(range(64))
        ),
        can.Message(timestamp=START + 3.0, is_error_frame=True, channel="can1"),
    ]
    frames = sample_frames() + odd
    names = ['we"ird\\node', "Ünïcode", None, "R"]
    path = tmp_path / "frames.mcap"
    with Recorder(path) as recorder:
        for i, frame in enumerate(frames):
            recorder.record_frame(frame, node=names[i % 4])
    reader = TraceReader(path)
    back = list(reader.frames())
    assert len(back) == len(frames)
    for original, copy in zip(frames, back, strict=True):
        assert copy.equals(original, timestamp_delta=1e-6), (original, copy)
        assert copy.is_rx == original.is_rx and copy.channel == original.channel
    nodes = [frame.node for frame in reader.records(CanFrame)]
    assert nodes == [names[i % 4] for i in range(len(frames))]
    validator = jsonschema.Draft202012Validator(CanFrame.TOPIC.schema)
    for message in reader.messages([CanFrame.TOPIC.topic]):  # the JSON on disk
        validator.validate(message.data)


@pytest.mark.parametrize("encoding", ["protobuf", "json"])
def test_input_images_round_trip_in_batches_of_their_size(tmp_path: Path, encoding: str) -> None:
    """Scans' input images over several batches: each back as written (every frame at its scan's
    time), and each batch a message of its own size on disk, never one growing batch again."""
    frames = sample_frames()
    scans = [(f"n{k % 3}", frames[k % len(frames):k % len(frames) + k % 4], START + k * 0.01, k % 5 == 0)
             for k in range(23)]

    def timing(late: bool, images: list[can.Message]) -> tuple[float, int, bool, bool]:
        return (0.004 if late else 0.0), (1 if late else 0), late, not late and len(images) == 3

    path = tmp_path / "inputs.mcap"
    with Recorder(path, encoding=encoding, batch_records=5) as recorder:
        for node, images, when, late in scans:
            lateness, skipped, overrun, stale = timing(late, images)
            recorder.record_inputs(node, iter(images), log_time=when, lateness=lateness, skipped=skipped,
                                   overrun=overrun, stale=stale)
    back = list(TraceReader(path).records(ControlInputs))
    assert [(r.node, r.time_ns, r.lateness, r.skipped, r.overrun, r.stale) for r in back] == [
        (node, time_ns_of(when), *timing(late, images)) for node, images, when, late in scans]
    for record, (_, images, _, _) in zip(back, scans, strict=True):
        assert [bytes(f.data) for f in record.frames] == [bytes(m.data) for m in images]
        assert all(f.time_ns == record.time_ns for f in record.frames)
    with path.open("rb") as file:
        summary = make_reader(file).get_summary()
    assert summary is not None
    counts = {summary.channels[c].topic: n for c, n in summary.statistics.channel_message_counts.items()}
    assert counts[ControlInputs.TOPIC.topic] == (5 if encoding == "protobuf" else len(scans))


def test_record_methods_store_their_fields(sample: Path) -> None:
    records = list(TraceReader(sample).records())

    def of(kind: type[R]) -> list[R]:
        return [record for record in records if isinstance(record, kind)]

    decoded = of(CanDecoded)[0]
    assert decoded.signals == {"state": 2, "alive": 5} and decoded.name == "RobotStatus"
    assert decoded.time_ns == time_ns_of(START + 0.011)
    rejected = of(CanRejected)
    assert [r.reason for r in rejected] == ["unknown_id", "bad_checksum", "bad_checksum"]
    assert rejected[0].node == "MC" and rejected[0].frame.frame_id == 0x555
    assert rejected[0].time_ns == time_ns_of(START + 0.05)  # the frame's own timestamp
    firings = [f for f in of(NetFiring) if f.controller == "system"]
    assert [f.transition for f in firings] == ["t1", "t2", "t3", "t1", "t4", "t5", "t2", "t6"]
    assert firings[1].global_id == "G1" and firings[1].marking == ("p2", "p6", "p7", "p8")
    stats = of(ScanStats)[-1]
    assert (stats.scans, stats.overruns, stats.lateness_max_s) == (30, 2, 3e-3)
    assert of(DeviceState)[0].state == {"vice": "clamped", "spindle": False}
    assert [(w.workpiece, w.position, w.step) for w in of(Workpiece)] == [
        ("wp1", "S21", None),
        ("wp1", "S41", None),
        (2, "S11", None),
    ]
    fault = of(CellEvent)[0]
    assert (fault.kind, fault.node, fault.text, fault.fields) == (
        EventKind.FAULT,
        "MC",
        "vice did not clamp",
        {"code": 7},
    )
    assert of(NetGate)[0].value == 1
    inputs = of(ControlInputs)[0]
    assert inputs.node == "R" and [m.arbitration_id for m in inputs.messages()] == [0x100, 0x101]


def test_non_json_values_are_converted(tmp_path: Path) -> None:
    class Command:  # shaped like plcnet.net.model.Command, without importing the net layer
        machine, code, params = "R", "S31", (("speed", 2),)

    path = tmp_path / "values.mcap"
    with Recorder(path, clock=lambda: START) as recorder:
        recorder.record_decoded("MCStatus", {"state": NamedSignalValue(3, "MACHINING")}, frame_id=0x383)
        recorder.record_firing("MC", "m3", {"p1"}, commands=[Command(), {"machine": "MC", "code": "clamp"}])
    messages = list(TraceReader(path).messages())
    assert messages[0].data["signals"] == {"state": "MACHINING"}
    assert messages[1].data["commands"] == [
        {"machine": "R", "code": "S31", "params": {"speed": 2}},
        {"machine": "MC", "code": "clamp", "params": {}},  # every command is written whole
    ]
    assert all(m.log_time == START for m in messages)  # the recorder's clock


def test_metadata_and_attachments(sample: Path, tmp_path: Path) -> None:
    reader = TraceReader(sample)
    meta = reader.metadata()["plcnet"]
    assert meta["cell"] == "paper-cell" and meta["trace_format"] == "plcnet-trace/2"
    assert reader.attachment("cell.yaml").data == b"machines: [R, MC]\n"
    assert reader.attachment("cell.yaml").media_type == "application/yaml"
    with pytest.raises(InputError, match="no attachment named 'x'"):
        reader.attachment("x")
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(sample.read_bytes()[: sample.stat().st_size // 2])  # no summary any more
    assert TraceReader(cut).metadata() == reader.metadata()
    assert TraceReader(cut).attachments() == reader.attachments()


def test_messages_come_in_log_time_order_across_overlapping_chunks(tmp_path: Path) -> None:
    rng = random.Random(7)
    path = tmp_path / "jitter.mcap"
    with Recorder(path, chunk_size=2048, encoding="json") as recorder:  # a message per record
        for i in range(3000):
            recorder.record_gate("system", "g", i, log_time=START + 0.001 + i * 1e-3 + rng.uniform(0, 0.02))
        recorder.record_gate("system", "late", -1, log_time=START)  # behind everything, in the last chunk
    assert len(chunk_layout(path)) > 20
    with open(path, "rb") as file:
        in_file = [
            (m.log_time, json.loads(m.data)["value"])
            for _, _, m in make_reader(file).iter_messages(log_time_order=False)
        ]
    got = [(m.log_time_ns, m.data["value"]) for m in TraceReader(path).messages()]
    assert got == sorted(in_file, key=lambda pair: pair[0])
    assert got[0] == (START * 1_000_000_000, -1)


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    offsets=st.lists(st.integers(min_value=0, max_value=5_000), min_size=1, max_size=300),
    chunk_size=st.sampled_from([256, 1024, 8192]),
    cut=st.none() | st.floats(min_value=0.05, max_value=0.95),
)
def test_order_is_a_stable_sort_of_file_order(
    tmp_path: Path, offsets: list[int], chunk_size: int, cut: float | None
) -> None:
    """Whatever the times, complete or cut short: the complete chunks' messages, file order stably
    sorted by log time."""
    path = tmp_path / "order.mcap"
    with Recorder(path, chunk_size=chunk_size, encoding="json") as recorder:  # a message per record
        for index, offset in enumerate(offsets):
            recorder.record_gate("c", "s", index, log_time=START + offset * 1e-4)
    layout = chunk_layout(path)
    kept = len(offsets)
    if cut is not None:
        data = path.read_bytes()
        position = max(int(len(data) * cut), layout[0].start)
        path.write_bytes(data[:position])
        kept = sum(chunk.messages for chunk in layout if chunk.end <= position)
    reader = TraceReader(path)
    got = [(m.log_time_ns, m.data["value"]) for m in reader.messages()]
    stamps = [split_time(START + offset * 1e-4) for offset in offsets[:kept]]
    expected = sorted(
        ((sec * 1_000_000_000 + nsec, i) for i, (sec, nsec) in enumerate(stamps)), key=lambda p: p[0]
    )
    assert got == expected
    assert reader.message_count == kept
    assert (reader.truncation is not None) == (cut is not None)


def test_not_mcap_is_input_error(tmp_path: Path) -> None:
    garbage = tmp_path / "garbage.mcap"
    garbage.write_bytes(b"this is not a recording\n" * 10)
    with pytest.raises(InputError, match=r"garbage\.mcap: not an MCAP recording"):
        TraceReader(garbage)
    empty = tmp_path / "empty.mcap"
    empty.write_bytes(b"")
    with pytest.raises(InputError, match=r"empty\.mcap: empty file"):
        TraceReader(empty)
    with pytest.raises(InputError, match="cannot read the recording"):
        TraceReader(tmp_path / "missing.mcap")
    with pytest.raises(InputError, match="cannot write the recording"):
        Recorder(tmp_path / "no" / "such" / "dir.mcap")


def test_recorder_refuses_use_after_close_and_bad_arguments(tmp_path: Path) -> None:
    recorder = Recorder(tmp_path / "closed.mcap")
    with pytest.raises(ValueError, match="direction"):
        recorder.record_frame(can.Message(), direction="sideways")
    with pytest.raises(ValueError, match="event kind"):
        recorder.record_event("explosion", None, "boom")
    recorder.close()
    recorder.close()
    with pytest.raises(ValueError, match="closed"):
        recorder.record_frame(can.Message())
    assert list(TraceReader(tmp_path / "closed.mcap").messages()) == []


def test_recording_from_several_threads_loses_nothing(tmp_path: Path) -> None:
    path = tmp_path / "threads.mcap"
    with Recorder(path, flush_interval_s=0.01, chunk_size=4096) as recorder:

        def work(thread: int) -> None:
            for i in range(2000):
                if i % 2:
                    recorder.record_gate(f"c{thread}", "s", i, log_time=START + i * 1e-4)
                else:
                    frame = can.Message(
                        timestamp=START + i * 1e-4, arbitration_id=thread, data=i.to_bytes(2, "big")
                    )
                    recorder.record_frame(frame, node=f"n{thread}")

        threads = [threading.Thread(target=work, args=(t,)) for t in range(4)]
        for thread in threads:
            thread.start()
        for thread in threads:
            thread.join()
    assert not recorder.flushing
    reader = TraceReader(path)
    gates = Counter(gate.controller for gate in reader.records(NetGate))
    frames = Counter((f.arbitration_id, int.from_bytes(f.data, "big")) for f in reader.frames())
    assert gates == {f"c{t}": 1000 for t in range(4)}
    assert frames == Counter((t, i) for t in range(4) for i in range(0, 2000, 2))
    assert reader.truncation is None and reader.message_count == 8000
