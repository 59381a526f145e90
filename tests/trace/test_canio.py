"""The `.mcap` log format inside python-can: can.Logger, can.LogReader, can_logger and can_player."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
import uuid
from collections.abc import Callable
from pathlib import Path

import can
import pytest
from trace_samples import sample_frames

from plcnet.cli import main
from plcnet.errors import InputError
from plcnet.testing.remote_bus import RemoteBusServer
from plcnet.trace import TraceReader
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


def test_plugin_refuses_append_and_file_objects(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="appending"):
        McapWriter(tmp_path / "a.mcap", append=True)
    with open(tmp_path / "b.mcap", "wb") as handle, pytest.raises(TypeError, match="file name"):
        McapWriter(handle)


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
