"""The testing bus tools on python-can's own machinery: the monitor (a `can.Listener` driven by a
`can.Notifier`) and the fault-injecting bus (a `can.BusABC` over another bus)."""

from __future__ import annotations

import random
import uuid
from collections.abc import Iterator
from pathlib import Path

import can
import pytest
from cantools.database.can import Database

from plcnet.cell import load_cell
from plcnet.fieldbus import Endpoint, Frame, Rejected, cell_database
from plcnet.testing.faulty_bus import FaultyBus, PassThroughBus
from plcnet.testing.monitor import BusMonitor

ROBOT_CELL = Path(__file__).resolve().parents[2] / "cells" / "robot_cell.yaml"


@pytest.fixture(scope="module")
def database() -> Database:
    return cell_database(load_cell(ROBOT_CELL))


@pytest.fixture
def channel() -> str:
    return f"tools-{uuid.uuid4().hex[:8]}"


@pytest.fixture
def sender(channel: str) -> Iterator[can.BusABC]:
    with can.Bus(interface="virtual", channel=channel) as bus:
        yield bus


def heartbeats(database: Database, count: int) -> list[can.Message]:
    """`count` of the system's heartbeats, alive counter advancing as its node sends them."""
    endpoint = Endpoint(database, "SYS")
    return [endpoint.encode("SYS_Heartbeat", None) for _ in range(count)]


# -- the monitor -----------------------------------------------------------------------------


def test_the_monitor_has_heard_every_frame_in_order_once_caught_up(database, channel, sender) -> None:
    count = 3000
    with BusMonitor(f"virtual:{channel}", database) as monitor:
        for msg in heartbeats(database, count):
            sender.send(msg)
        sender.send(can.Message(arbitration_id=0x7F0, data=b"\x00", is_extended_id=False))
        monitor.catch_up()  # the notifier was reading meanwhile: what it holds and what is left
        seen = monitor.seen
    assert len(seen) == count + 1
    # In order: one counter gap or repetition would be rejected by the monitor's endpoint.
    assert [s.name for s in seen[:count]] == ["SYS_Heartbeat"] * count
    assert all(isinstance(s.item, Frame) for s in seen[:count])
    last = seen[-1].item
    assert isinstance(last, Rejected) and str(last.reason) == "unknown_id"
    assert monitor.rejected == {"unknown_id": 1}


def test_the_monitor_waits_for_what_a_test_waits_for(database, channel, sender) -> None:
    with BusMonitor(f"virtual:{channel}", database) as monitor:
        assert not monitor.wait_until(lambda: bool(monitor.frames()), timeout=0.05)
        for msg in heartbeats(database, 5):
            sender.send(msg)
        assert monitor.wait_until(lambda: len(monitor.frames("SYS_Heartbeat")) == 5, timeout=30.0)
        assert monitor.fires() == []


# -- the wrapping bus ------------------------------------------------------------------------


def test_a_wrapping_bus_passes_receiving_filters_and_shutdown_through(channel, sender) -> None:
    inner = can.Bus(interface="virtual", channel=channel,
                    can_filters=[{"can_id": 0x101, "can_mask": 0x7FF, "extended": False}])
    wrapper = PassThroughBus(inner)
    assert wrapper.filters == inner.filters  # wrapping keeps what the bus filtered
    for can_id in (0x100, 0x101):
        sender.send(can.Message(arbitration_id=can_id, is_extended_id=False))
    assert wrapper.recv(1.0).arbitration_id == 0x101
    assert wrapper.recv(0) is None
    wrapper.set_filters([{"can_id": 0x100, "can_mask": 0x7FF, "extended": False}])
    assert inner.filters == wrapper.filters
    sender.send(can.Message(arbitration_id=0x100, is_extended_id=False))
    assert wrapper.recv(1.0).arbitration_id == 0x100
    wrapper.send(can.Message(arbitration_id=0x102, data=b"ab", is_extended_id=False))
    assert sender.recv(1.0).data == b"ab"
    assert wrapper.state is can.BusState.ACTIVE
    wrapper.shutdown()
    with pytest.raises(can.CanOperationError):
        inner.send(can.Message(arbitration_id=0x102, is_extended_id=False))  # shut down inside too
    wrapper.shutdown()  # twice is fine, as for any python-can bus


def drain(bus: can.BusABC) -> list[can.Message]:
    got = []
    while (msg := bus.recv(0)) is not None:
        got.append(msg)
    return got


def test_a_faulty_bus_drops_repeats_and_damages_frames_it_sends(database, channel, sender) -> None:
    frames = heartbeats(database, 400)

    def through(seed: int, **faults: float) -> tuple[list[can.Message], FaultyBus]:
        with FaultyBus(can.Bus(interface="virtual", channel=channel), random.Random(seed), **faults) as bus:
            for msg in frames:
                bus.send(msg)  # never an error: a lost frame looks sent
            return drain(sender), bus

    assert through(1, drop=1.0)[0] == []
    doubled, bus = through(1, duplicate=1.0)
    assert [m.data for m in doubled] == [m.data for m in frames for _ in range(2)]
    assert bus.faults == {"duplicated": 400}
    damaged, bus = through(1, corrupt=1.0)
    flipped = [sum(bin(a ^ b).count("1") for a, b in zip(m.data, f.data, strict=True))
               for m, f in zip(damaged, frames, strict=True)]
    assert flipped == [1] * 400 and bus.faults == {"corrupted": 400}
    receiver = Endpoint(database)
    assert {str(receiver.decode(m).reason) for m in damaged} == {"bad_crc"}  # the E2E CRC sees it
    some, bus = through(7, drop=0.1, duplicate=0.1, corrupt=0.1)
    assert 0 < bus.faults["dropped"] < 400 and bus.faults["duplicated"] and bus.faults["corrupted"]
    assert len(some) == 400 - bus.faults["dropped"] + bus.faults["duplicated"]
    again, _ = through(7, drop=0.1, duplicate=0.1, corrupt=0.1)
    assert [m.data for m in again] == [m.data for m in some]  # seeded: the same faults again
