"""`plcnet replay FILE --bus ...`: recorded frames go out in order with their original timing.

A receiver on the same in-process virtual channel sees each frame; python-can's virtual bus stamps
a frame with the sender's `time.time()` as it is sent, so the receiver's timestamps measure when
the player sent, free of the receiving thread's wake-up delay. The timing error of frame k is its
offset from the first frame minus the recorded offset divided by the speed. The figures are
printed (`pytest -s`); the bounds asserted are loose, for a shared machine.
"""

from __future__ import annotations

import random
import threading
import uuid
from pathlib import Path

import can
import pytest
from trace_samples import cut_inside_data

from plcnet.cli import main
from plcnet.trace.playback import play
from plcnet.trace.reader import TraceReader
from plcnet.trace.recorder import Recorder

START = 1_700_000_000.0


def record_frames(path: Path, count: int, gap_ms: tuple[float, float], seed: int = 7) -> list[can.Message]:
    """A recording of `count` frames with irregular gaps drawn from `gap_ms`."""
    rng = random.Random(seed)
    frames = []
    at = START
    with Recorder(path, metadata={"cell": "playback"}, fsync=False) as recorder:
        for index in range(count):
            msg = can.Message(
                timestamp=at, arbitration_id=0x100 + index % 0x600, is_extended_id=False,
                data=index.to_bytes(2, "big") + bytes(rng.randrange(256) for _ in range(6)),
            )
            recorder.record_frame(msg, node="R_DEV", direction="tx")
            frames.append(msg)
            at += rng.uniform(*gap_ms) / 1e3
    return frames


class Receiver:
    """Collects every frame on a virtual channel in a thread."""

    def __init__(self, channel: str, expected: int) -> None:
        self.bus = can.Bus(interface="virtual", channel=channel)
        self.expected = expected
        self.frames: list[can.Message] = []
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self) -> None:
        while len(self.frames) < self.expected:
            msg = self.bus.recv(timeout=5.0)
            if msg is None:
                return
            self.frames.append(msg)

    def join(self) -> list[can.Message]:
        self.thread.join(timeout=30)
        self.bus.shutdown()
        return self.frames


def timing_errors(sent: list[can.Message], received: list[can.Message], speed: float) -> list[float]:
    return [
        abs((got.timestamp - received[0].timestamp) - (want.timestamp - sent[0].timestamp) / speed)
        for want, got in zip(sent, received, strict=True)
    ]


def figures(errors: list[float]) -> tuple[float, float, float]:
    ordered = sorted(errors)
    return (
        ordered[len(ordered) // 2],
        ordered[min(len(ordered) - 1, round(0.99 * (len(ordered) - 1)))],
        ordered[-1],
    )


def assert_no_drift(errors: list[float]) -> None:
    """Late frames do not make later frames later: the last quarter is as punctual as the first.

    Bounds are a few milliseconds, not one, since a loaded machine's timer may wake a millisecond
    or two late on every sleep; drift from sleeping the gaps would be that times the frame count.
    """
    quarter = len(errors) // 4
    first, last = sorted(errors[:quarter]), sorted(errors[-quarter:])
    assert first[len(first) // 2] < 5e-3
    assert last[len(last) // 2] < first[len(first) // 2] + 3e-3


def assert_same_frames(sent: list[can.Message], received: list[can.Message]) -> None:
    assert [(m.arbitration_id, bytes(m.data)) for m in received] == [
        (m.arbitration_id, bytes(m.data)) for m in sent
    ]
    assert all(not m.is_extended_id for m in received)


def test_frames_arrive_in_order_with_their_recorded_timing(tmp_path: Path) -> None:
    path = tmp_path / "frames.mcap"
    sent = record_frames(path, 150, (1.0, 8.0))  # about 0.7 s of traffic
    channel = f"playback-{uuid.uuid4().hex}"
    receiver = Receiver(channel, len(sent))
    with can.Bus(interface="virtual", channel=channel) as bus:
        report = play(TraceReader(path).frames(), bus, speed=1.0)
    received = receiver.join()
    assert_same_frames(sent, received)
    assert report.sent == len(sent) and report.failed == 0
    p50, p99, worst = figures(timing_errors(sent, received, 1.0))
    print(f"\nspeed 1: timing error p50 {p50 * 1e3:.3f} ms, p99 {p99 * 1e3:.3f} ms, "
          f"max {worst * 1e3:.3f} ms; player lateness p50 {report.lateness_p50_s * 1e3:.3f} ms, "
          f"max {report.lateness_max_s * 1e3:.3f} ms")
    # Absolute deadlines: a frame's error does not grow with the frames before it (sleeping the gaps
    # would add every oversleep, a millisecond or more each on a coarse timer, to all later frames).
    # A shared machine may stall single frames, so the worst one is printed, not bounded.
    assert_no_drift(timing_errors(sent, received, 1.0))


def test_speed_ten_plays_ten_times_faster(tmp_path: Path) -> None:
    path = tmp_path / "frames.mcap"
    sent = record_frames(path, 100, (10.0, 30.0))  # about 2 s of traffic
    span = sent[-1].timestamp - sent[0].timestamp
    channel = f"playback-{uuid.uuid4().hex}"
    receiver = Receiver(channel, len(sent))
    with can.Bus(interface="virtual", channel=channel) as bus:
        play(TraceReader(path).frames(), bus, speed=10.0)
    received = receiver.join()
    assert_same_frames(sent, received)
    played = received[-1].timestamp - received[0].timestamp
    p50, p99, worst = figures(timing_errors(sent, received, 10.0))
    print(f"\nspeed 10: {span:.3f} s recorded played in {played:.3f} s (ratio {span / played:.2f}); "
          f"timing error p50 {p50 * 1e3:.3f} ms, p99 {p99 * 1e3:.3f} ms, max {worst * 1e3:.3f} ms")
    # The pace, from a frame most of the way through (one stalled last frame says nothing of it).
    k = len(sent) * 9 // 10
    pace = (sent[k].timestamp - sent[0].timestamp) / (received[k].timestamp - received[0].timestamp)
    assert pace == pytest.approx(10.0, rel=0.1)
    assert_no_drift(timing_errors(sent, received, 10.0))


def test_the_cli_plays_a_recording_onto_a_bus(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "frames.mcap"
    sent = record_frames(path, 40, (5.0, 10.0))
    channel = f"playback-{uuid.uuid4().hex}"
    receiver = Receiver(channel, len(sent))
    assert main(["replay", str(path), "--bus", f"virtual:{channel}", "--speed", "4"]) == 0
    assert_same_frames(sent, receiver.join())
    out = capsys.readouterr().out
    assert f"{len(sent)} frames" in out and "lateness p50" in out


def test_a_cut_recording_plays_what_it_has_and_says_so(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = tmp_path / "frames.mcap"
    with Recorder(path, chunk_size=2048, fsync=False) as recorder:
        for index in range(400):
            recorder.record_frame(
                can.Message(timestamp=START + index * 1e-4, arbitration_id=0x200, is_extended_id=False,
                            data=index.to_bytes(2, "big")),
            )
    cut = tmp_path / "cut.mcap"
    cut_inside_data(path, cut)
    channel = f"playback-{uuid.uuid4().hex}"
    monitor = can.Bus(interface="virtual", channel=channel)
    try:
        assert main(["replay", str(cut), "--bus", f"virtual:{channel}", "--speed", "100"]) == 1
        got = []
        while (msg := monitor.recv(0)) is not None:
            got.append(int.from_bytes(msg.data, "big"))
    finally:
        monitor.shutdown()
    assert 0 < len(got) < 400 and got == list(range(len(got)))
    assert "truncated" in capsys.readouterr().err


@pytest.mark.parametrize("speed", ["0", "-1", "nan"])
def test_a_bad_speed_is_bad_input(tmp_path: Path, speed: str, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "frames.mcap"
    record_frames(path, 3, (1.0, 2.0))
    assert main(["replay", str(path), "--bus", "virtual:unused", "--speed", speed]) == 2
    assert "--speed" in capsys.readouterr().err


def test_an_unknown_interface_is_bad_input(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "frames.mcap"
    record_frames(path, 3, (1.0, 2.0))
    assert main(["replay", str(path), "--bus", "nosuchbus:0"]) == 2
    assert "unknown interface" in capsys.readouterr().err
