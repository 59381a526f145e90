"""The kernel CAN stack on vcan0, through python-can and through can-utils.

Why: the cell runs on SocketCAN in production; these tests pin down what the kernel does with
our frames (delivery between sockets, no echo by default, kernel-side id filters) and that
frames cross between python-can and the standard tools (candump, cansend, canplayer) that
controls engineers use to watch and drive a bus.
"""

from __future__ import annotations

import subprocess
import time
from pathlib import Path

import can
import pytest


def frame(can_id: int, data_hex: str = "", **kwargs) -> can.Message:
    """A classic CAN frame; 11-bit unless the id needs 29 bits (can.Message defaults to 29)."""
    kwargs.setdefault("is_extended_id", can_id > 0x7FF)
    return can.Message(arbitration_id=can_id, data=bytes.fromhex(data_hex), **kwargs)


FRAMES = [
    pytest.param(frame(0x123, "DEADBEEF"), id="std"),
    pytest.param(frame(0x000), id="empty"),
    pytest.param(frame(0x1ABCDE0F, "0001020304050607"), id="extended"),
    pytest.param(frame(0x7FF, dlc=4, is_remote_frame=True), id="remote"),
    pytest.param(frame(0x0F0, "AA", is_extended_id=True), id="extended-small-id"),
]


def same_frame(got: can.Message | None, sent: can.Message) -> bool:
    return (
        got is not None
        and got.arbitration_id == sent.arbitration_id
        and got.is_extended_id == sent.is_extended_id
        and got.is_remote_frame == sent.is_remote_frame
        and got.dlc == sent.dlc
        and bytes(got.data) == bytes(sent.data)
    )


@pytest.mark.parametrize("sent", FRAMES)
def test_frame_sent_on_one_bus_arrives_on_another(socketcan_bus, sent):
    sender = socketcan_bus()
    receiver = socketcan_bus()
    sender.send(sent)
    got = receiver.recv(timeout=2.0)
    assert same_frame(got, sent), got
    assert got.channel == "vcan0"
    # The kernel does not loop a frame back to the socket that sent it unless asked to.
    assert sender.recv(timeout=0.1) is None


def test_own_frames_come_back_when_asked_for(socketcan_bus):
    sender = socketcan_bus(receive_own_messages=True)
    sent = frame(0x321, "0102")
    sender.send(sent)
    assert same_frame(sender.recv(timeout=2.0), sent)


def test_kernel_filter_delivers_only_matching_ids(socketcan_bus):
    receiver = socketcan_bus(can_filters=[{"can_id": 0x123, "can_mask": 0x7FF, "extended": False}])
    sender = socketcan_bus()
    for can_id in (0x100, 0x123, 0x124, 0x523):
        sender.send(frame(can_id, f"{can_id & 0xFF:02X}"))
    got = receiver.recv(timeout=2.0)
    assert got is not None and got.arbitration_id == 0x123 and bytes(got.data) == b"\x23"
    assert receiver.recv(timeout=0.2) is None


@pytest.mark.parametrize("sent", FRAMES)
def test_candump_logs_a_frame_python_can_sent(socketcan_bus, can_utils, tmp_path: Path, sent):
    log = tmp_path / "dump.log"
    sender = socketcan_bus()
    with open(log, "w") as out:
        candump = subprocess.Popen([can_utils("candump"), "-L", "-n", "1", "vcan0"], stdout=out)
        try:
            # candump binds its socket some time after it starts: send until it has one frame.
            deadline = time.monotonic() + 10.0
            while candump.poll() is None and time.monotonic() < deadline:
                sender.send(sent)
                time.sleep(0.02)
        finally:
            if candump.poll() is None:
                candump.kill()
            candump.wait()
    assert candump.returncode == 0, log.read_text()
    logged = list(can.LogReader(log))
    assert len(logged) == 1, log.read_text()
    assert same_frame(logged[0], sent), log.read_text()
    assert logged[0].channel == "vcan0"


@pytest.mark.parametrize(
    ("spec", "expected"),
    [
        ("123#DEADBEEF", frame(0x123, "DEADBEEF")),
        ("1ABCDE0F#0011223344556677", frame(0x1ABCDE0F, "0011223344556677")),
        ("000000F0#AA", frame(0x0F0, "AA", is_extended_id=True)),
        ("7FF#R", frame(0x7FF, is_remote_frame=True)),
        ("5A1#", frame(0x5A1)),
    ],
    ids=["std", "extended", "extended-small-id", "remote", "empty"],
)
def test_cansend_frame_arrives_in_python_can(socketcan_bus, can_utils, spec, expected):
    receiver = socketcan_bus()
    subprocess.run([can_utils("cansend"), "vcan0", spec], check=True, timeout=10)
    got = receiver.recv(timeout=2.0)
    assert same_frame(got, expected), got
    assert receiver.recv(timeout=0.1) is None


def test_canplayer_replays_a_log_python_can_wrote(socketcan_bus, can_utils, tmp_path: Path):
    frames = [frame(0x100 + i, f"{i:02X}{0xFF - i:02X}", timestamp=1000.0 + i * 0.001) for i in range(20)]
    log = tmp_path / "replay.log"
    with can.CanutilsLogWriter(log, channel="vcan0") as writer:
        for message in frames:
            writer.on_message_received(message)
    receiver = socketcan_bus()
    subprocess.run([can_utils("canplayer"), "-I", str(log)], check=True, timeout=30)
    received = [receiver.recv(timeout=2.0) for _ in frames]
    assert all(same_frame(got, sent) for got, sent in zip(received, frames, strict=True)), received
    assert receiver.recv(timeout=0.1) is None


def test_a_monitor_socket_has_room_for_a_busy_bus(vcan_channel: str) -> None:
    """The kernel drops what a full receive queue cannot take: a recorder's monitor, whose thread
    may wait on a busy host, gets a queue far past the default (Linux reports twice what was set)."""
    import socket

    from plcnet.fieldbus.bus import MONITOR_QUEUE_BYTES, open_monitor

    monitor = open_monitor(f"socketcan:{vcan_channel}")
    try:
        assert monitor.socket.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF) >= MONITOR_QUEUE_BYTES
    finally:
        monitor.shutdown()
