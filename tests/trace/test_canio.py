"""The `.mcap` log format inside python-can: can.Logger, can.LogReader, can_logger and can_player."""

from __future__ import annotations

import dataclasses
import gzip
import io
import json
import os
import signal
import subprocess
import sys
import time
import uuid
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import can
import pytest
from trace_samples import START, chunk_layout, sample_frames, write_sample

from plcnet.cli import main
from plcnet.errors import InputError
from plcnet.testing.remote_bus import RemoteBusServer
from plcnet.trace import CorruptRecording, Recorder, TraceReader
from plcnet.trace.canio import McapReader, McapWriter

BIN = Path(sys.executable).parent


def test_logger_and_log_reader_pick_the_plugin_by_suffix(tmp_path: Path) -> None:
    path = tmp_path / "x.mcap"
    frames = sample_frames()
    with can.Logger(path) as writer:
        assert isinstance(writer, McapWriter)
        for frame in frames:
            writer(frame)
        assert writer.file_size() > 0
    reader = can.LogReader(path)
    assert isinstance(reader, McapReader)
    back = list(reader)
    assert len(back) == len(frames)
    assert all(a.equals(b, timestamp_delta=1e-6) for a, b in zip(frames, back, strict=True))
    assert TraceReader(path).metadata()["plcnet"]["writer"] == "python-can"


def test_plugin_refuses_append_and_streams_it_cannot_use(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="appending"):
        McapWriter(tmp_path / "a.mcap", append=True)
    assert not (tmp_path / "a.mcap").exists()
    with pytest.raises(TypeError, match="<StringIO> is a text stream with no binary buffer"):
        McapWriter(io.StringIO())
    with pytest.raises(TypeError, match="<StringIO> is a text stream with no binary buffer"):
        McapReader(io.StringIO())
    with pytest.raises(InputError, match=r"missing\.mcap: cannot read the recording"):
        McapReader(tmp_path / "missing.mcap")


def _wait_for(predicate: Callable[[], bool], timeout: float = 15.0) -> None:
    deadline = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > deadline:
            raise AssertionError("timed out")
        time.sleep(0.05)


def _frame_count(path: Path) -> int:
    try:
        return sum(1 for _ in TraceReader(path).frames())
    except InputError:  # not created yet
        return 0


def _interruptible() -> None:
    """In the child, before it starts: SIGINT as a terminal's Ctrl-C gives it. A suite run as a
    background job ignores SIGINT, and a child inherits that: `can_logger` would never stop."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def test_can_logger_records_and_can_player_plays_over_a_remote_bus(tmp_path: Path) -> None:
    path = tmp_path / "logged.mcap"
    sent = [
        can.Message(arbitration_id=0x100 + i, is_extended_id=i % 4 == 3, data=bytes([i] * (i % 9)))
        for i in range(40)
    ]
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    with RemoteBusServer(f"trace-{uuid.uuid4().hex[:8]}") as _spec:
        server_url = _spec.removeprefix("remote:")
        logger = subprocess.Popen(
            [str(BIN / "can_logger"), "-i", "remote", "-c", server_url, "-f", str(path)],
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
            text=True,
            env=env,
            preexec_fn=_interruptible,
        )
        try:
            assert logger.stdout is not None
            assert logger.stdout.readline().startswith("Connected to")
            with can.Bus(interface="remote", channel=server_url) as bus:
                for frame in sent:
                    bus.send(frame)
                _wait_for(lambda: _frame_count(path) == len(sent))  # flushed while still running
        finally:
            os.kill(logger.pid, signal.SIGINT)  # can_logger finalises its file only on SIGINT
            logger.wait(timeout=20)
        assert logger.returncode == 0
        reader = TraceReader(path)
        logged = list(reader.frames())
        assert reader.truncation is None
        assert [(m.arbitration_id, m.is_extended_id, bytes(m.data)) for m in logged] == [
            (m.arbitration_id, m.is_extended_id, bytes(m.data)) for m in sent
        ]
        played: list[can.Message] = []
        with can.Bus(interface="remote", channel=server_url, receive_own_messages=False) as listener:
            player = subprocess.run(
                [str(BIN / "can_player"), "-i", "remote", "-c", server_url, "--ignore-timestamps", str(path)],
                capture_output=True,
                text=True,
                timeout=60,
                env=env,
            )
            assert player.returncode == 0, player.stdout + player.stderr
            while len(played) < len(sent) and (msg := listener.recv(timeout=5.0)) is not None:
                played.append(msg)
            assert listener.recv(timeout=0.3) is None
        assert [(m.arbitration_id, bytes(m.data)) for m in played] == [
            (m.arbitration_id, bytes(m.data)) for m in sent
        ]


def test_plcnet_trace_summarises_a_can_logger_file(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = tmp_path / "plain.mcap"
    with can.Logger(path) as writer:
        for frame in sample_frames():
            writer(frame)
    assert main(["trace", str(path), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["frames"] == len(sample_frames())
    assert summary["frames_by_node"] == {"(unknown)": len(sample_frames())}
    assert summary["firings"] == {} and summary["truncated"] is None


# -- python-can's MessageWriter / MessageReader contract ----------------------------------------
#
# python-can tests each of its log formats by writing a set of messages and reading them back:
# through a path and through a file object, ending with `with` and with an explicit stop(),
# checking that stop() closed the file and that every message compares equal (Message.equals).
# These tests hold the `.mcap` format to that contract, as strictly as it can be put: timestamps
# exact, channels kept, direction kept.

UNIX_TIME = 1_712_345_678.25


def contract_messages() -> list[can.Message]:
    """Every kind of frame a log format must carry, in time order (equal times in written order)."""
    def msg(timestamp: float, **fields: object) -> can.Message:
        return can.Message(timestamp=timestamp, **fields)  # type: ignore[arg-type]

    messages = [
        msg(0.0),  # python-can's defaults: extended id 0, no data
        msg(1e-6, arbitration_id=0x7FF, is_extended_id=False, data=b"\x01\x02"),
        msg(2.5e-4, arbitration_id=0, is_extended_id=False, data=b""),
        msg(3e-4, arbitration_id=0x1FFFFFFF, is_extended_id=True, data=bytes(range(8))),
        msg(4e-4, arbitration_id=0x12345, data=b"\xff" * 3, channel=0),
        msg(5e-4, arbitration_id=0x12, is_extended_id=False, channel=7, is_rx=False),
        msg(6e-4, arbitration_id=0x13, is_extended_id=False, channel="vcan0", data=b"\x00"),
        msg(7e-4, arbitration_id=0x14, is_extended_id=False, channel="bus \u00e9\"1\"", is_rx=False),
        # remote frames: a dlc and no data
        msg(8e-4, arbitration_id=0x123, is_extended_id=False, is_remote_frame=True, dlc=4),
        msg(9e-4, arbitration_id=0xABCDE, is_extended_id=True, is_remote_frame=True),
        # error frames, one carrying the error class bytes SocketCAN gives
        msg(1e-3, is_error_frame=True),
        msg(1.1e-3, is_error_frame=True, arbitration_id=0x4, data=bytes([0, 4, 0, 0, 0, 0, 0, 0])),
        # CAN FD: 64 bytes, a length between the classic ones, BRS, ESI, both, none at all
        msg(1.2e-3, is_fd=True, data=bytes(range(64))),
        msg(1.3e-3, is_fd=True, arbitration_id=0x321, is_extended_id=False, data=bytes(range(12))),
        msg(1.4e-3, is_fd=True, bitrate_switch=True, data=bytes(range(8)), channel="can1"),
        msg(1.5e-3, is_fd=True, error_state_indicator=True, data=bytes(range(20)), is_rx=False),
        msg(1.6e-3, is_fd=True, bitrate_switch=True, error_state_indicator=True, data=bytes(48)),
        msg(1.7e-3, is_fd=True, data=b""),
        # Unix times, two of them equal (file order kept), and a far one
        msg(UNIX_TIME, arbitration_id=0x100, is_extended_id=False, data=b"\x10"),
        msg(UNIX_TIME + 0.123456, arbitration_id=0x101, is_extended_id=False, data=b"\x11"),
        msg(UNIX_TIME + 0.123456, arbitration_id=0x102, is_extended_id=False, data=b"\x12"),
        msg(UNIX_TIME + 0.123456, arbitration_id=0x101, is_extended_id=False, is_remote_frame=True),
        msg(UNIX_TIME + 3.000001, arbitration_id=0x18DAF110, data=bytes(range(1, 9)), channel=1),
        msg(4_102_444_800.000001, arbitration_id=0x7E8, is_extended_id=False, data=b"\x02\x01"),
    ]
    assert [m.timestamp for m in messages] == sorted(m.timestamp for m in messages)
    return messages


def _mismatches(sent: list[can.Message], back: list[can.Message]) -> list[tuple[str, str]]:
    """The pairs that python-can's strictest comparison tells apart (timestamps exact, channel and
    direction compared), with the channel's type checked too (0 is not "0")."""
    assert len(back) == len(sent)
    return [
        (repr(a), repr(b))
        for a, b in zip(sent, back, strict=True)
        if not a.equals(b, timestamp_delta=0.0, check_channel=True, check_direction=True)
        or type(a.channel) is not type(b.channel)
    ]


class KeptBytesIO(io.BytesIO):
    """A BytesIO that keeps what it held when it is closed (the writer's stop() closes it)."""

    kept = b""

    def close(self) -> None:
        if not self.closed:
            self.kept = self.getvalue()
        super().close()


@dataclass(frozen=True)
class Target:
    """How a test hands a recording to the writer and to the reader: a path or a file object."""

    name: str
    sink: Callable[[Path], Any]  # what the writer gets
    source: Callable[[Path], Any]  # what the reader gets, once the recording is at the path

    @property
    def is_file_object(self) -> bool:
        return self.name not in ("str path", "pathlib path")


def _opener(mode: str, **options: Any) -> Callable[[Path], Any]:
    """Opens the file for the writer or the reader under test, whose stop() is to close it."""
    return lambda path: open(path, mode, **options)  # closed by the stop() under test


TARGETS = [
    Target("str path", str, str),
    Target("pathlib path", lambda path: path, lambda path: path),
    Target("open file", _opener("wb"), _opener("rb")),
    Target("unbuffered file", _opener("wb", buffering=0), _opener("rb", buffering=0)),
    Target("text-mode file", _opener("w"), _opener("r")),  # how python-can's tests open by default
    Target("BytesIO", lambda _path: KeptBytesIO(), lambda path: KeptBytesIO(path.read_bytes())),
]


def _write(writer: can.io.MessageWriter, messages: list[can.Message]) -> None:
    for i, message in enumerate(messages):
        writer(message)
        if i == len(messages) // 2 and hasattr(writer, "file"):
            try:
                descriptor = writer.file.fileno()
            except (OSError, ValueError):  # BytesIO
                continue
            writer.file.flush()  # as python-can's tests do, halfway through
            os.fsync(descriptor)


@pytest.mark.parametrize("ending", ["with", "stop"])
@pytest.mark.parametrize("target", TARGETS, ids=[target.name for target in TARGETS])
def test_python_can_round_trip(tmp_path: Path, target: Target, ending: str) -> None:
    path = tmp_path / "round.mcap"
    sent = contract_messages()
    handed = target.sink(path)
    writer = McapWriter(handed)
    assert writer.file is handed if target.is_file_object else os.path.samefile(writer.file.name, path)
    if ending == "with":
        with writer as entered:
            assert entered is writer
            _write(writer, sent)
    else:
        _write(writer, sent)
        writer.stop()
    assert writer.file.closed
    writer.stop()  # a second stop() does nothing
    if isinstance(handed, KeptBytesIO):
        path.write_bytes(handed.kept)

    given = target.source(path)
    reader = McapReader(given)
    assert reader.file is given if target.is_file_object else not reader.file.closed
    if ending == "with":
        with reader as entered:
            assert entered is reader
            back = list(reader)
    else:
        back = list(reader)
        reader.stop()
    assert reader.file.closed
    reader.stop()
    assert _mismatches(sent, back) == []
    assert TraceReader(path).metadata()["plcnet"]["writer"] == "python-can"


def test_the_reader_closes_its_file_after_the_last_message(tmp_path: Path) -> None:
    """As python-can's readers do: reading to the end releases the file, without stop()."""
    path = tmp_path / "once.mcap"
    with McapWriter(path) as writer:
        for message in contract_messages():
            writer(message)
    with open(path, "rb") as handle:
        reader = McapReader(handle)
        first = next(iter(reader))
        assert not handle.closed  # still reading
        assert first.equals(contract_messages()[0], timestamp_delta=0.0)
        assert len(list(reader)) == len(contract_messages())
        assert handle.closed


@pytest.mark.parametrize("name", ["logged.mcap", "LOGGED.MCAP", "logged.Mcap", "logged.mcap.gz"])
def test_logger_and_log_reader_round_trip_by_suffix(tmp_path: Path, name: str) -> None:
    path = tmp_path / name
    sent = contract_messages()
    with can.Logger(path) as writer:
        assert isinstance(writer, McapWriter)
        for message in sent:
            writer(message)
    with can.LogReader(path) as reader:
        assert isinstance(reader, McapReader)
        back = list(reader)
    assert _mismatches(sent, back) == []
    data = path.read_bytes()
    if name.endswith(".gz"):
        data = gzip.decompress(data)
    assert data[:8] == data[-8:] == b"\x89MCAP0\r\n"


# -- the recorder and the reader on file objects -----------------------------------------------


def test_recorder_and_reader_on_file_objects_match_the_file_on_disk(tmp_path: Path) -> None:
    on_disk = tmp_path / "sample.mcap"
    steady = {"clock": lambda: START, "flush_interval_s": 3600.0}  # the same bytes each time
    write_sample(on_disk, **steady)
    buffer = io.BytesIO()
    write_sample(buffer, **steady)  # type: ignore[arg-type]
    assert not buffer.closed  # the caller's, left open
    assert buffer.getvalue() == on_disk.read_bytes()  # the same recording, byte for byte
    from_disk, from_buffer = TraceReader(on_disk), TraceReader(buffer)
    assert from_buffer.path == "<BytesIO>"
    buffer.seek(17)  # wherever the caller left it, the recording is read from its first byte
    assert list(from_buffer.records()) == list(from_disk.records())
    for reader in (from_disk, from_buffer):
        assert reader.truncation is None
    assert (from_buffer.message_count, from_buffer.topic_counts, from_buffer.log_times) == (
        from_disk.message_count, from_disk.topic_counts, from_disk.log_times
    )
    assert from_buffer.metadata() == from_disk.metadata()
    assert from_buffer.attachments() == from_disk.attachments()
    assert list(from_buffer.messages()) == list(from_disk.messages())
    assert not buffer.closed


def test_two_iterations_over_one_file_object_do_not_disturb_each_other(tmp_path: Path) -> None:
    buffer = io.BytesIO()
    with Recorder(buffer, chunk_size=2048) as recorder:  # many small chunks
        for i in range(600):
            frame = can.Message(timestamp=UNIX_TIME + i * 1e-3, arbitration_id=i, data=b"\x01")
            recorder.record_frame(frame)
    reader = TraceReader(buffer)
    ids = []
    for a, b in zip(reader.frames(), TraceReader(buffer).frames(), strict=True):
        assert a.arbitration_id == b.arbitration_id
        ids.append(a.arbitration_id)
        if a.arbitration_id == 300:
            assert reader.metadata()["plcnet"]["trace_format"] == "plcnet-trace/2"
    assert ids == list(range(600))


def test_an_unbuffered_file_handed_to_the_recorder_stays_open_and_complete(tmp_path: Path) -> None:
    path = tmp_path / "raw.mcap"
    with open(path, "wb", buffering=0) as raw:
        with Recorder(raw) as recorder:
            for frame in sample_frames():
                recorder.record_frame(frame)
            assert recorder.file is raw
        assert not raw.closed
        raw.write(b"")  # still usable by its owner
    with open(path, "rb", buffering=0) as raw:
        reader = TraceReader(raw)
        assert reader.path == str(path)
        assert len(list(reader.frames())) == len(sample_frames())
        assert reader.truncation is None and not raw.closed


def test_a_cut_file_object_is_a_truncation_naming_it(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    whole = tmp_path / "whole.mcap"
    with Recorder(whole, chunk_size=1024, encoding="json") as recorder:  # a message per frame
        for i in range(400):
            frame = can.Message(timestamp=UNIX_TIME + i * 1e-3, arbitration_id=i, data=bytes(8))
            recorder.record_frame(frame)
    data = whole.read_bytes()
    layout = chunk_layout(whole)
    cut_at = (layout[3].start + layout[3].end) // 2
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[:cut_at])
    on_disk = TraceReader(cut)
    expected = [m.arbitration_id for m in on_disk.frames()]
    assert expected == list(range(sum(chunk.messages for chunk in layout[:3])))
    assert on_disk.truncation is not None
    in_memory = TraceReader(io.BytesIO(data[:cut_at]))
    assert [m.arbitration_id for m in in_memory.frames()] == expected
    assert in_memory.truncation == dataclasses.replace(on_disk.truncation, path="<BytesIO>")
    line = in_memory.truncation.line()
    assert line.startswith(f"<BytesIO>: cut at byte {cut_at} after {len(expected)} messages")
    with open(cut, "rb") as handle:
        opened = TraceReader(handle)
        list(opened.frames())
        assert opened.truncation == on_disk.truncation  # named by the file's own name
    with caplog.at_level("WARNING", logger="plcnet.trace.canio"):
        assert len(list(McapReader(io.BytesIO(data[:cut_at])))) == len(expected)
    assert f"<BytesIO>: cut at byte {cut_at}" in caplog.text


def test_a_damaged_file_object_is_an_error_naming_it(tmp_path: Path) -> None:
    path = tmp_path / "gates.mcap"
    with Recorder(path, chunk_size=1024) as recorder:
        for i in range(2000):
            recorder.record_gate("system", "s", i, log_time=UNIX_TIME + i * 1e-3)
    layout = chunk_layout(path)
    data = bytearray(path.read_bytes())
    data[(layout[3].start + layout[3].end) // 2] ^= 0xFF  # inside the zstd data of the fourth chunk
    with pytest.raises(CorruptRecording, match=f"^<BytesIO>: corrupt record at byte {layout[3].start} "):
        list(TraceReader(io.BytesIO(bytes(data))).records())
    with pytest.raises(InputError, match=r"^<BytesIO>: empty file, not an MCAP recording$"):
        TraceReader(io.BytesIO())
    with pytest.raises(InputError, match=r"^<BytesIO>: not an MCAP recording \(bad magic bytes\)$"):
        TraceReader(io.BytesIO(b"PK\x03\x04 not mcap"))


def test_file_objects_the_recorder_and_reader_cannot_use(tmp_path: Path) -> None:
    with pytest.raises(TypeError, match="<StringIO> is a text file"):
        Recorder(io.StringIO())
    with pytest.raises(TypeError, match="<StringIO> is a text file"):
        TraceReader(io.StringIO())
    started = io.BytesIO(b"header")
    started.seek(6)
    with pytest.raises(ValueError, match="<BytesIO> is at byte 6"):
        Recorder(started)
    read_end, write_end = os.pipe()
    with open(read_end, "rb") as pipe_in, open(write_end, "wb") as pipe_out:
        with pytest.raises(TypeError, match=f"<file descriptor {read_end}> is not seekable"):
            TraceReader(pipe_in)
        with pytest.raises(TypeError, match=f"<file descriptor {write_end}> is not seekable"):
            Recorder(pipe_out)
    with (
        open(tmp_path / "w.mcap", "wb") as write_only,
        pytest.raises(InputError, match=r"w\.mcap: cannot read the recording"),
    ):
        TraceReader(write_only)
