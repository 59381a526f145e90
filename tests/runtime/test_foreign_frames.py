"""Frames someone else sent with a local node's identifier, on a bus other processes reach.

Why: anyone on a shared bus (a rogue on the service port, a second controller configured as the
same node, an old log played back) can send the identifiers of this process's nodes, and the
nodes read those frames as they read their own kind's. A recording that left them out held scans
whose inputs were nowhere on `/can/frames`, and `replay --verify` of the run failed; one that took
every local-identifier frame the monitor heard would record the nodes' own frames twice. The
monitor tells the two apart by matching what it hears against what the local nodes sent.
"""

from __future__ import annotations

from pathlib import Path

import can
import pytest
from runtime_cells import ROBOT_CELL, cell_copy

from plcnet.cell import load_cell
from plcnet.cli import main
from plcnet.clock import RealClock, Scheduler
from plcnet.devices.emulator import Emulator
from plcnet.fieldbus import shared_with_other_processes
from plcnet.runtime.emulation import open_emulator_recording
from plcnet.runtime.foreign import GRACE_S, LocalEchoes
from plcnet.trace.reader import TraceReader
from plcnet.trace.records import CanFrame, CanRejected


class Clock:
    def __init__(self) -> None:
        self.now = 100.0

    def __call__(self) -> float:
        return self.now


def msg(data: bytes, frame: int = 0x182) -> can.Message:
    return can.Message(arbitration_id=frame, data=data, is_extended_id=False)


def test_a_local_frame_heard_back_is_not_foreign_in_either_order() -> None:
    clock = Clock()
    echoes = LocalEchoes(clock)
    echoes.sent(msg(b"\x01"))
    assert echoes.heard(msg(b"\x01"), 1.0) == []  # its echo, after the sender's note
    assert echoes.heard(msg(b"\x02"), 2.0) == []  # heard first ...
    echoes.sent(msg(b"\x02"))  # ... then the sender's note: the same frame
    clock.now += 10 * GRACE_S
    assert echoes.foreign() == [] and echoes.foreign(everything=True) == []


def test_a_frame_no_local_node_sent_is_foreign_after_the_grace_or_at_the_end() -> None:
    clock = Clock()
    echoes = LocalEchoes(clock)
    echoes.sent(msg(b"\x01"))
    assert echoes.heard(msg(b"\x09"), 1.5) == []  # not yet: its sender's note may still come
    clock.now += GRACE_S / 2
    assert echoes.foreign() == []
    clock.now += GRACE_S
    found = echoes.heard(msg(b"\x01"), 3.0)  # the local frame's echo; the stranger is due
    assert [(stamp, bytes(m.data)) for stamp, m in found] == [(1.5, b"\x09")]
    assert echoes.heard(msg(b"\x07"), 4.0) == []
    assert [(s, bytes(m.data)) for s, m in echoes.foreign(everything=True)] == [(4.0, b"\x07")]


def test_local_sends_never_heard_back_are_forgotten() -> None:
    clock = Clock()
    echoes = LocalEchoes(clock)
    for n in range(1000):  # an interface that does not echo other handles' frames
        echoes.sent(msg(n.to_bytes(2, "big")))
        clock.now += 0.01
    echoes.foreign()
    assert len(echoes._sent) <= GRACE_S / 0.01 + 1 and len(echoes._sent_order) <= GRACE_S / 0.01 + 1
    assert [bytes(m.data) for _, m in [*echoes.heard(msg(b"\x00\x05"), 9.0),
                                       *echoes.foreign(everything=True)]] == [b"\x00\x05"]


def test_only_in_process_buses_are_private() -> None:
    assert not shared_with_other_processes("virtual:x")
    assert not shared_with_other_processes("plcnet-sim:x")
    assert shared_with_other_processes("socketcan:vcan0")
    assert shared_with_other_processes("remote:ws://127.0.0.1:1/")


def test_frames_another_client_sent_with_a_local_id_are_on_record_and_the_run_verifies(
    hil_cell, remote_bus: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Every node in this process on a python-can-remote bus; another client sends CV1's Status
    identifier with a bad CRC twice. CV1's controller rejects both; both are on `/can/frames` as
    received from an unknown sender, nothing else is (no local frame twice), and the run verifies."""
    path = tmp_path / "run.mcap"
    cell = hil_cell(cell_copy(ROBOT_CELL, tmp_path, scale=0.15), clock="real", bus=remote_bus, record=path)
    status = cell.run.database.get_message_by_name("CV1_Status").frame_id
    stranger = can.Bus(interface="remote", channel=remote_bus.removeprefix("remote:"))
    forged = [bytes([0xA5, n, 0, 0, 0, 0, 0, 0x5A]) for n in (1, 2)]
    try:
        cell.run_for(1.0)
        for data in forged:
            stranger.send(can.Message(arbitration_id=status, data=data, is_extended_id=False))
            cell.run_for(0.6)
        cell.run_for(0.5)
    finally:
        stranger.shutdown()
        cell.close()
    frames = list(TraceReader(path).records(CanFrame))
    foreign = [f for f in frames if f.direction == "rx" and f.node is None]
    assert [bytes(f.frame.data) for f in foreign] == forged
    sent = {(f.frame.frame_id, bytes(f.frame.data)) for f in frames if f.direction == "tx"}
    heard = [(f.frame.frame_id, bytes(f.frame.data)) for f in frames if f.direction == "rx"]
    assert not sent & set(heard)  # no local frame on record twice
    rejected = [r for r in TraceReader(path).records(CanRejected) if r.node == "CV1"]
    assert len(rejected) >= 2 and {r.reason for r in rejected} >= {"bad_crc"}
    capsys.readouterr()
    assert main(["replay", str(path), "--verify"]) == 0, capsys.readouterr().err
    assert "match the recording" in capsys.readouterr().out


def test_the_emulators_recording_has_what_another_client_sent_with_a_device_id(
    remote_bus: str, tmp_path: Path
) -> None:
    """`plcnet emulate` on a python-can-remote bus, no controller anywhere; another client sends
    CV1's Status identifier twice. The emulator's recording has both once, as received from an
    unknown sender, and none of the devices' own frames twice."""
    cell = load_cell(cell_copy(ROBOT_CELL, tmp_path, scale=0.15))
    scheduler = Scheduler(RealClock())
    path = tmp_path / "emulate.mcap"
    emulator = Emulator(cell, scheduler, bus=remote_bus)
    status = emulator.database.get_message_by_name("CV1_Status").frame_id
    forged = [bytes([0xA5, n, 0, 0, 0, 0, 0, 0x5A]) for n in (1, 2)]
    stranger = can.Bus(interface="remote", channel=remote_bus.removeprefix("remote:"))
    try:
        with emulator, open_emulator_recording(emulator, path, remote_bus, "real"):
            scheduler.run(until=scheduler.now() + 0.5)
            for data in forged:
                stranger.send(can.Message(arbitration_id=status, data=data, is_extended_id=False))
                scheduler.run(until=scheduler.now() + 0.5)
            scheduler.run(until=scheduler.now() + 1.5)  # past the monitor's grace for a late echo
    finally:
        stranger.shutdown()
    frames = list(TraceReader(path).records(CanFrame))
    assert [bytes(f.frame.data) for f in frames if f.direction == "rx" and f.node is None] == forged
    sent = {(f.frame.frame_id, bytes(f.frame.data)) for f in frames if f.direction == "tx"}
    assert len(sent) > 10
    assert not sent & {(f.frame.frame_id, bytes(f.frame.data)) for f in frames if f.direction == "rx"}
