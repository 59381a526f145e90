"""Secured frames: signed by the key's holders, refused before decoding when forged or replayed."""

from __future__ import annotations

import can
import pytest

from plcnet.cell import load_cell
from plcnet.fieldbus import Endpoint, Frame, Rejected, cell_database
from plcnet.fieldbus.endpoint import Reason
from plcnet.fieldbus.secoc import MAC_BYTES, TRAILER_BYTES, Authenticator, secured_length

KEY = bytes(range(16))
OTHER = bytes(16)


@pytest.fixture(scope="module")
def database():
    return cell_database(load_cell("cells/robot_cell.yaml"))


def _pair(database, key: bytes = KEY, sender: str = "SYS"):
    tx = Endpoint(database, sender)
    tx.secure(Authenticator(key, clock=lambda: 1000))
    rx = Endpoint(database)
    rx.secure(Authenticator(KEY, clock=lambda: 1000))
    return tx, rx


def test_a_secured_frame_is_fd_and_decodes_as_its_classic_payload(database) -> None:
    tx, rx = _pair(database)
    msg = tx.encode("SYS_Fire", {"GlobalId": 2, "Sequence": 7})
    assert msg.is_fd and len(msg.data) == secured_length(4) == 16 and msg.dlc == 16
    assert int.from_bytes(msg.data[-TRAILER_BYTES:-MAC_BYTES], "big") == 1000
    frame = rx.decode(msg)
    assert isinstance(frame, Frame) and frame.signals == {"GlobalId": 2, "Sequence": 7}
    assert frame.message is msg  # the record keeps the secured frame as it was on the wire
    assert tx.authenticator.freshness == 1001


@pytest.mark.parametrize("index", [0, 1, 3, 10, 15])
def test_a_changed_bit_anywhere_is_a_bad_mac(database, index: int) -> None:
    tx, rx = _pair(database)
    msg = tx.encode("SYS_Fire", {"GlobalId": 2, "Sequence": 7})
    data = bytearray(msg.data)
    data[index] ^= 0x10
    forged = can.Message(arbitration_id=msg.arbitration_id, data=bytes(data), is_fd=True,
                         is_extended_id=False, dlc=16)
    result = rx.decode(forged)
    assert isinstance(result, Rejected) and result.reason is Reason.BAD_MAC
    assert rx.rejected == {"bad_mac": 1}
    assert isinstance(rx.decode(msg), Frame)  # the genuine frame still goes through


def test_the_same_frame_twice_is_stale_and_a_wrong_key_is_a_bad_mac(database) -> None:
    tx, rx = _pair(database)
    first, second = tx.encode("SYS_Fire", {"GlobalId": 1}), tx.encode("SYS_Fire", {"GlobalId": 1})
    assert isinstance(rx.decode(second), Frame)
    replayed = rx.decode(first)  # older freshness than the last one accepted for this id
    assert isinstance(replayed, Rejected) and replayed.reason is Reason.STALE
    assert isinstance(rx.decode(second), Rejected)
    rogue, _ = _pair(database, key=OTHER)
    forged = rx.decode(rogue.encode("SYS_Fire", {"GlobalId": 1}))
    assert isinstance(forged, Rejected) and forged.reason is Reason.BAD_MAC


def test_a_secured_endpoint_refuses_classic_frames_and_an_unsecured_one_fd_frames(database) -> None:
    plain = Endpoint(database, "SYS")
    tx, rx = _pair(database)
    result = rx.decode(plain.encode("SYS_Fire", {"GlobalId": 1}))
    assert isinstance(result, Rejected) and result.reason is Reason.BAD_MAC
    result = Endpoint(database).decode(tx.encode("SYS_Fire", {"GlobalId": 1}))
    assert isinstance(result, Rejected) and result.reason is Reason.FD_FRAME


def test_freshness_follows_the_clock_never_repeats_and_goes_on_from_a_retained_value() -> None:
    now = [50]
    auth = Authenticator(KEY, clock=lambda: now[0])
    assert [auth.next_freshness() for _ in range(3)] == [50, 51, 52]  # faster than the clock ticks
    now[0] = 90
    assert auth.next_freshness() == 90
    auth.continue_from(200)  # retained from before a restart, with the clock set back
    assert auth.next_freshness() == 200
    assert Authenticator(KEY).next_freshness() > 10**13  # the wall clock in 10 µs ticks since 2020


def test_a_frame_made_before_the_receiver_started_is_stale(database) -> None:
    tick = 10**13
    old, _ = _pair(database)
    old.authenticator._clock = lambda: tick  # a recording of an hour before
    recorded = old.encode("SYS_Fire", {"GlobalId": 1})
    receiver = Endpoint(database)
    receiver.secure(Authenticator(KEY, clock=lambda: tick + 360_000_000))
    result = receiver.decode(recorded)  # the first frame of its id it hears, and genuine
    assert isinstance(result, Rejected) and result.reason is Reason.STALE
    late = Authenticator(KEY, clock=lambda: tick + 50_000)  # queued half a second before it started
    receiver.secure(late)
    assert isinstance(receiver.decode(recorded), Frame)
