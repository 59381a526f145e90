"""`plcnet replay --verify`: a recorded run of the paper's cell re-executes to the same outputs.

The recording is made once (simulated clock, two workpieces); each test works on a copy. A
tampered copy changes one device Status frame where the controllers read it and where the bus
carried it, with a valid CRC so every Endpoint accepts it: the replay must stop at that frame's
time. A cut copy verifies what it holds and says so.
"""

from __future__ import annotations

import base64
import re
import shutil
import subprocess
import sys
import threading
import time
from dataclasses import replace
from functools import partial
from itertools import pairwise
from pathlib import Path

import pytest
from mcap.reader import make_reader
from mcap.records import Attachment
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer
from rotated_runs import fast_cell
from trace_samples import cut_inside_data, write_sample

from plcnet.cell.load import load_cell
from plcnet.cli import main
from plcnet.fieldbus import cell_database, crc8_sae_j1850
from plcnet.fieldbus.crc import data_id_state
from plcnet.fieldbus.e2e import check_e2e_layout
from plcnet.runtime import launch
from plcnet.runtime.replay import verify_recording
from plcnet.trace.codec import BatchCodec, channel_codec
from plcnet.trace.reader import TraceReader
from plcnet.trace.recorder import Recorder
from plcnet.trace.records import (
    RECORD_TYPES,
    CanFrame,
    CanRejected,
    ControlInputs,
    DeviceState,
    FrameFate,
    NetFiring,
    RawFrame,
    Snapshot,
    Workpiece,
)
from plcnet.trace.replay import RecordedRun

REPO = Path(__file__).resolve().parents[2]
CELL = REPO / "cells" / "robot_cell.yaml"


@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("replay") / "paper.mcap"
    code = main(["run", str(CELL), "--clock", "sim", "--workpieces", "2", "--record", str(path), "--quiet"])
    assert code == 0
    return path


@pytest.fixture
def copy(recording: Path, tmp_path: Path) -> Path:
    target = tmp_path / "copy.mcap"
    shutil.copyfile(recording, target)
    return target


def test_the_recording_holds_every_controllers_inputs(recording: Path) -> None:
    run = RecordedRun(recording)
    assert run.nodes == ("system", "CV1", "R", "MC", "CV2")
    scanned = {inputs.node for inputs in run.reader.records(ControlInputs)}
    assert scanned == set(run.nodes)


def test_replay_verify_passes_on_an_untouched_recording(
    copy: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["replay", str(copy), "--verify"]) == 0
    out = capsys.readouterr().out
    assert "match the recording" in out
    report = verify_recording(copy)
    assert report.ok
    counts = report.counts
    # every controller was re-executed and had something to compare
    assert all(c.scans > 0 and c.heartbeats > 0 for c in counts.values())
    assert counts["system"].frames > 0 and counts["R"].firings > 0
    recorded_firings = sum(1 for _ in TraceReader(copy).records(NetFiring))
    assert sum(c.firings for c in counts.values()) == recorded_firings


def test_verify_is_the_default_mode(copy: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["replay", str(copy)]) == 0
    assert "match the recording" in capsys.readouterr().out


# -- a tampered recording ----------------------------------------------------------------------


def _status_frame_to_alter(path: Path) -> tuple[int, int, bytes]:
    """(time, id, data) of the R_Status frame saying "done" that let R's scan fire."""
    database = cell_database(load_cell(CELL))
    status_id = database.get_message_by_name("R_Status").frame_id
    firings = TraceReader(path).records(NetFiring)
    fired_at = {f.time_ns for f in firings if f.controller == "R"}
    status = database.get_message_by_frame_id(status_id)
    for inputs in TraceReader(path).records(ControlInputs):
        if inputs.node != "R" or inputs.time_ns not in fired_at:
            continue
        read = [f.data for f in inputs.frames if f.frame_id == status_id]
        if read and status.decode(read[-1])["State"] == "done":  # the last one read is the image
            return inputs.time_ns, status_id, read[-1]
    raise AssertionError("no scan of R read a done Status and fired")


def _altered(data: bytes, frame_id: int) -> bytes:
    """The same Status with another State, re-encoded with a valid E2E CRC."""
    message = cell_database(load_cell(CELL)).get_message_by_frame_id(frame_id)
    signals = message.decode(data, decode_choices=False)
    signals["State"] = 1 if signals["State"] != 1 else 0  # busy (or idle)
    signals["CRC"] = 0
    raw = message.encode(signals)
    skip = check_e2e_layout(message).crc_byte
    signals["CRC"] = crc8_sae_j1850([b for i, b in enumerate(raw) if i != skip], data_id_state(frame_id))
    return message.encode(signals)


def _rewrite(source: Path, target: Path, frame_id: int, old: bytes, new: bytes, at_ns: int) -> int:
    """Copy a recording with mcap's writer, replacing one frame's data in inputs and frames (in a
    JSON message, or record by record in a binary batch)."""
    old_b64, new_b64 = base64.b64encode(old).decode(), base64.b64encode(new).decode()
    changed = 0
    topics = (ControlInputs.TOPIC.topic, CanFrame.TOPIC.topic)

    def near(time_ns: int) -> bool:
        return abs(time_ns - at_ns) <= 20_000_000  # the frame was sent before the scan

    def swap(frame: RawFrame) -> RawFrame:
        nonlocal changed
        if frame.frame_id != frame_id or frame.data != old:
            return frame
        changed += 1
        return replace(frame, data=new)

    def in_batch(codec: BatchCodec, data: bytes) -> tuple[int, bytes]:
        records, seqs = [], []
        for time_ns, seq, record in codec.records(data):
            if near(time_ns) and isinstance(record, CanFrame):
                record = replace(record, frame=swap(record.frame))
            elif near(time_ns) and isinstance(record, ControlInputs):
                record = replace(record, frames=tuple(swap(frame) for frame in record.frames))
            records.append(record)
            seqs.append(seq)
        return codec.encode(records, seqs)

    with open(source, "rb") as src, open(target, "wb") as out:
        reader = make_reader(src)
        writer = Writer(out, compression=CompressionType.ZSTD)
        header = reader.get_header()
        writer.start(profile=header.profile, library=header.library)
        for record in reader.iter_metadata():
            writer.add_metadata(record.name, dict(record.metadata))
        for record in reader.iter_attachments():
            writer.add_attachment(record.log_time, record.create_time, record.name, record.media_type,
                                  record.data)
        summary = reader.get_summary()
        assert summary is not None
        schema_ids = {
            sid: writer.register_schema(s.name, s.encoding, s.data) for sid, s in summary.schemas.items()
        }
        channel_ids = {
            cid: writer.register_channel(c.topic, c.message_encoding, schema_ids[c.schema_id])
            for cid, c in summary.channels.items()
        }
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            data, log_time = message.data, message.log_time
            codec = channel_codec(channel.message_encoding, None if schema is None else schema.name)
            if channel.topic in topics and codec is not None:
                log_time, data = in_batch(codec, data)
            elif channel.topic in topics and near(log_time):
                text = data.decode()
                pattern = f'"id": ?{frame_id},(.*?)"data": ?"{re.escape(old_b64)}"'
                text, n = re.subn(pattern, lambda m: m.group(0).replace(old_b64, new_b64), text)
                changed += n
                data = text.encode()
            writer.add_message(channel_ids[channel.id], log_time, data, log_time, message.sequence)
        writer.finish()
    return changed


def test_one_altered_status_frame_fails_where_the_bus_carried_it(
    copy: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """The frame altered alike on the bus and in R's input image: the scans agree with the bus,
    but the device, re-executed, sent another frame there (nor does the bus decode as recorded)."""
    at_ns, frame_id, data = _status_frame_to_alter(copy)
    sent_ns = max(f.time_ns for f in TraceReader(copy).records(CanFrame)
                  if f.frame.frame_id == frame_id and f.frame.data == data and f.time_ns <= at_ns)
    tampered = tmp_path / "tampered.mcap"
    changed = _rewrite(copy, tampered, frame_id, data, _altered(data, frame_id), at_ns)
    assert changed >= 2  # the bus view and at least R's input image
    assert main(["replay", str(tampered), "--verify"]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1
    assert f"t={sent_ns / 1e9:.6f} s R_DEV /can/frames: expected R_Status " in err[0]
    report = verify_recording(tampered)
    assert report.divergence is not None and abs(report.divergence.time - sent_ns / 1e9) < 1e-9


def test_the_altered_copy_is_still_accepted_by_every_endpoint(copy: Path, tmp_path: Path) -> None:
    """The tampering test is only worth something if the altered frame passes the E2E checks."""
    _, frame_id, data = _status_frame_to_alter(copy)
    new = _altered(data, frame_id)
    assert new != data
    import can

    from plcnet.fieldbus import Endpoint, Frame

    endpoint = Endpoint(cell_database(load_cell(CELL)))
    decoded = endpoint.decode(can.Message(arbitration_id=frame_id, data=new, is_extended_id=False))
    assert isinstance(decoded, Frame) and decoded.name == "R_Status"


# -- bad and cut files -------------------------------------------------------------------------


def test_a_cut_recording_verifies_its_complete_chunks_and_says_so(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    """A run recorded in small chunks (a run's own chunks are as many as its flushes: few) and
    cut inside one: the complete chunks hold every topic up to one moment, and verify."""
    monkeypatch.setattr(launch, "Recorder", partial(Recorder, chunk_size=32 * 1024))
    whole, cut = tmp_path / "whole.mcap", tmp_path / "cut.mcap"
    run = ["run", str(CELL), "--clock", "sim", "--workpieces", "1", "--record", str(whole), "--quiet"]
    assert main(run) == 0
    cut_inside_data(whole, cut)
    capsys.readouterr()
    assert main(["replay", str(cut), "--verify"]) == 1
    captured = capsys.readouterr()
    assert "match the recording" in captured.out
    assert "truncated" in captured.err and str(cut) in captured.err
    report = verify_recording(cut)
    assert report.divergence is None and report.truncation is not None
    assert sum(c.scans for c in report.counts.values()) > 100


@pytest.mark.parametrize("where", ["in the cell file", "in the DBC files"])
def test_a_recording_cut_inside_its_attachments_says_it_was_cut(
    recording: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], where: str
) -> None:
    """A file that ends before its attached files do (a run killed as it opened its recording)
    is one line saying so, exit 2, not "no such DBC file" as if the cell were wrong."""
    name = "cells/robot_cell.yaml" if where == "in the cell file" else "dbc/robot_cell.dbc"
    start, end = _attachment_places(recording)[name]
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(recording.read_bytes()[:(start + end) // 2])
    capsys.readouterr()
    assert main(["replay", str(cut), "--verify"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and str(cut) in err, err
    assert f"cut at byte {(start + end) // 2} before its attached files end" in err, err


MAGIC = b"\x89MCAP0\r\n"  # the MCAP file's opening bytes


def _attachment_places(path: Path) -> dict[str, tuple[int, int]]:
    """Where each attachment record lies in the file, by name: (start, end)."""
    places = {}
    with path.open("rb") as file:
        file.seek(len(MAGIC))
        begin = len(MAGIC)
        for record in StreamReader(file, skip_magic=True, emit_chunks=True).records:
            start, begin = begin, file.tell()
            if isinstance(record, Attachment):
                places[record.name] = (start, begin)
    return places


def test_garbage_is_bad_input(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    garbage = tmp_path / "garbage.mcap"
    garbage.write_bytes(b"this is not a recording\n" * 10)
    assert main(["replay", str(garbage)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and str(garbage) in err and "Traceback" not in err


def test_a_recording_without_controllers_is_bad_input(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    sample = tmp_path / "sample.mcap"
    write_sample(sample)
    assert main(["replay", str(sample), "--verify"]) == 2
    err = capsys.readouterr().err
    assert "no controllers" in err and err.count("\n") == 1


def test_speed_without_bus_is_bad_input(copy: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["replay", str(copy), "--speed", "2"]) == 2
    assert "--speed needs --bus" in capsys.readouterr().err


# -- the real clock ----------------------------------------------------------------------------


def test_a_real_clock_recording_verifies(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    cell = fast_cell(tmp_path)
    path = tmp_path / "real.mcap"
    code = main(["run", str(cell), "--clock", "real", "--workpieces", "1", "--record", str(path), "--quiet"])
    assert code == 0
    capsys.readouterr()
    assert RecordedRun(path).clock == "real"
    assert main(["replay", str(path), "--verify"]) == 0
    assert "match the recording" in capsys.readouterr().out
    report = verify_recording(path)
    assert report.counts["R"].firings > 5 and report.counts["system"].frames > 0


# -- what every recording holds ----------------------------------------------------------------


def test_a_run_recording_is_self_contained(recording: Path) -> None:
    reader = TraceReader(recording)
    kinds = {type(record) for record in reader.records()}
    # rejections only where a frame was bad, snapshots where a rotated recording's part begins,
    # fates where a fault injector acted between a sender and the wire
    assert set(RECORD_TYPES) - {CanRejected, Snapshot, FrameFate} <= kinds
    info = reader.metadata()["plcnet"]
    assert info["clock"] == "sim" and info["bus"] == "plcnet-sim:plcnet" and info["plcnet_version"]
    names = {a.name for a in reader.attachments()}
    assert info["cell_attachment"] in names
    assert {"dbc/coordination.dbc", "dbc/kinds/robot.dbc", "dbc/robot_cell.generated.dbc"} <= names
    moves = list(reader.records(Workpiece))
    assert [m.position for m in moves if m.workpiece == 1][-1] == "out"
    states = [s for s in reader.records(DeviceState) if s.machine == "R"]
    assert len(states) > 5 and all(a.state != b.state for a, b in pairwise(states))


def test_plcnet_emulate_records_its_machines(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "emulate.mcap"
    assert main(["emulate", str(CELL), "--clock", "sim", "--duration", "0.5", "--quiet",
                 "--record", str(path)]) == 0
    reader = TraceReader(path)
    nodes = {frame.node for frame in reader.records(CanFrame)}
    assert nodes == {"CV1_DEV", "R_DEV", "MC_DEV", "CV2_DEV"}
    assert {state.machine for state in reader.records(DeviceState)} == {"CV1", "R", "MC", "CV2"}
    assert reader.metadata()["plcnet"]["emulated"] == "CV1,R,MC,CV2"
    capsys.readouterr()
    assert main(["replay", str(path)]) == 2  # no controller ran there: nothing to re-execute
    assert "no controllers" in capsys.readouterr().err


def record_with_firmware_elsewhere(tmp_path: Path, name: str, head_start_s: float = 0.0) -> tuple[Path, Path]:
    """1.2 s of the fast cell on the real clock with its controllers here and its firmware
    "elsewhere" (its own scheduler and thread, started `head_start_s` before the controllers), on
    a virtual bus a monitor records; the recording's path and the cell's."""
    from plcnet.clock import RealClock, Scheduler
    from plcnet.devices import Emulator
    from plcnet.runtime.launch import build_run, open_recording

    cell = fast_cell(tmp_path)
    channel = f"virtual:{name}-{tmp_path.name}"
    path = tmp_path / f"{name}.mcap"
    run, _ = build_run(str(cell), bus=channel, clock="real", emulate=())
    scheduler = Scheduler(RealClock())
    emulator = Emulator(run.cell, scheduler, bus=channel)
    firmware = threading.Thread(target=scheduler.run, kwargs={"until": 1.5 + head_start_s}, daemon=True)
    with run, emulator, open_recording(run, path, channel, "real") as recording:
        assert recording is not None and recording.monitor is not None
        firmware.start()
        time.sleep(head_start_s)
        run.run(until=1.2)
        run.hold_and_stop()
        recording.finish(run)
    firmware.join()
    return path, cell


def test_frames_of_machines_in_another_process_are_recorded_and_the_run_verifies(tmp_path: Path) -> None:
    """Controllers here, firmware "elsewhere": a bus monitor records the firmware's frames, and
    the controllers still re-execute to the same outputs."""
    path, _cell = record_with_firmware_elsewhere(tmp_path, "split")
    reader = TraceReader(path)
    device_frames = [frame for frame in reader.records(CanFrame) if frame.node == "R_DEV"]
    assert device_frames and all(f.direction == "rx" for f in device_frames)
    frames = reader.records(CanFrame)
    assert not any(f.node == "R" and f.direction == "rx" for f in frames)  # no doubles
    report = verify_recording(path)
    assert report.ok, report.lines()
    assert report.counts["R"].frames > 0


def test_frames_queued_before_the_controllers_started_are_a_stale_drain_the_replay_drops(
    tmp_path: Path,
) -> None:
    """Firmware "elsewhere" talks for a while before the controllers start (a controller process
    builds for seconds after opening its bus): each controller drops what queued unread at its
    start, on record, and the replay drops the same frames there and re-executes to the same
    outputs."""
    path, cell = record_with_firmware_elsewhere(tmp_path, "late", head_start_s=0.3)  # Status queues
    stale = [r for r in TraceReader(path).records(ControlInputs) if r.stale]
    assert {r.node for r in stale} == {"CV1", "R", "MC", "CV2"}  # the system reads no machine
    assert all(r.frames for r in stale)
    report = verify_recording(path)
    assert report.ok, report.lines()
    assert report.views.stale == sum(len(r.frames) for r in stale)
    # A controller behind the lockstep protocol drops them too (its `drop T` event): plcnet's
    # reference program and the generated C controller.
    program = f"{sys.executable} -m plcnet.runtime.lockstep {cell} R"
    assert main(["replay", "--verify", str(path), f"--external=R={program}"]) == 0
    generated = tmp_path / "c"
    assert main(["codegen", str(cell), "-o", str(generated), "--node", "R"]) == 0
    subprocess.run(["make", "-s", "-C", str(generated)], check=True, capture_output=True)
    assert main(["replay", "--verify", str(path), f"--external=R={generated / 'R'}"]) == 0


def test_a_run_with_lost_frames_replays_with_the_counter_gap_it_ran_with(tmp_path: Path) -> None:
    """Nodes step over lost frames of a sender (fieldbus.e2e.NODE_COUNTER_GAP); the recording says
    the step it ran with, and the replay takes it, so frames after a loss are taken as they were."""
    from plcnet.fieldbus.e2e import NODE_COUNTER_GAP

    cell = tmp_path / "lossy.yaml"
    text = CELL.read_text(encoding="utf-8")
    text = text.replace("    timings: {clamp_s", "    faults: {drop: 0.05, seed: 3}\n    timings: {clamp_s")
    cell.write_text(text.replace("\nmachines:", f"\nlibrary: {CELL.parent / 'library'}\nmachines:", 1))
    record = tmp_path / "lossy.mcap"
    assert main(["run", str(cell), "--clock", "sim", "--workpieces", "3", "--record", str(record),
                 "--quiet"]) == 0
    assert RecordedRun(record).metadata["counter_gap"] == str(NODE_COUNTER_GAP)
    status_id = cell_database(load_cell(cell)).get_message_by_name("MC_Status").frame_id
    counters = [m.data[1] & 0x0F for m in TraceReader(record).frames() if m.arbitration_id == status_id]
    gaps = sum(1 for a, b in pairwise(counters) if (b - a) % 16 > 1)
    assert gaps > 0  # the device's frames were lost on the way...
    lost = [f for f in TraceReader(record).records(CanRejected) if f.reason == "skipped_counter"]
    assert lost == []  # ...and every frame after a loss was taken
    assert verify_recording(record).ok
