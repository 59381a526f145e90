"""The `plcnet-sim` python-can interface: a wire with real timing, shared frames and hardware filters.

Checked on generated traffic (hypothesis, seeded): one frame on the wire at a time, each lasting
its own bits, the wire never idle while a frame waits, the lowest identifier winning among the
frames ready, each sender's frames in order, every receiver given exactly what its filters pass
(the same frame object for all), and an injected error costing an error frame and a resend.
"""

from __future__ import annotations

import re
import time

import can
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from plcnet.clock import Scheduler, SimClock
from plcnet.fieldbus.bits import ERROR_FRAME_BITS, crc, frame_bits, frame_duration
from plcnet.fieldbus.simbus import SimWire, WireFrame, arbitration_key

BITRATE = 500_000


def _message(frame_id: int, data: bytes, extended: bool = False) -> can.Message:
    return can.Message(arbitration_id=frame_id, data=data, is_extended_id=extended)


def _wire(bitrate: int = BITRATE) -> tuple[Scheduler, SimWire]:
    scheduler = Scheduler(SimClock())
    return scheduler, SimWire(bitrate, scheduler)


def _bus(wire: SimWire, name: str, ids: set[int] | None = None) -> can.BusABC:
    filters = None if ids is None else [{"can_id": i, "can_mask": 0x7FF, "extended": False} for i in ids]
    return can.Bus(interface="plcnet-sim", channel="test", wire=wire, node=name, can_filters=filters)


def _drain(bus: can.BusABC) -> list[WireFrame]:
    out = []
    while (msg := bus.recv(0)) is not None:
        out.append(msg)
    return out


sends = st.lists(
    st.tuples(
        st.integers(0, 3),  # sender
        st.integers(0, 2000),  # queued at, in microseconds
        st.integers(0, 0x7FF),  # identifier
        st.binary(min_size=0, max_size=8),
    ),
    min_size=1, max_size=40,
)


def _reference_schedule(traffic: list[tuple[int, int, int, bytes]]) -> list[tuple[str, int, bytes, float]]:
    """What a CAN bus does with this traffic, worked out plainly: whenever the wire is free, the
    frames at the head of their senders' queues that are ready compete; lowest identifier wins.
    An empty set of accepted identifiers is no filter (python-can's rule)."""
    queues = {s: sorted(((t / 1e6, k, i, d) for k, (s2, t, i, d) in enumerate(traffic) if s2 == s))
              for s in {s for s, _, _, _ in traffic}}
    idle, out = 0.0, []
    while any(queues.values()):
        heads = {s: q[0] for s, q in queues.items() if q}
        start = max(idle, min(h[0] for h in heads.values()))
        ready = [(arbitration_key(_message(h[2], h[3])), h[0], s) for s, h in heads.items() if h[0] <= start]
        _, _, winner = min(ready)
        _, _, frame_id, data = queues[winner].pop(0)
        out.append((f"n{winner}", frame_id, data, start))
        idle = start + frame_duration(_message(frame_id, data), BITRATE)
    return out


@settings(max_examples=150, derandomize=True, deadline=None)
@given(sends, st.sets(st.integers(0, 0x7FF), max_size=20))
def test_the_wire_carries_generated_traffic_as_a_can_bus_does(
    traffic: list[tuple[int, int, int, bytes]], accepted: set[int]
) -> None:
    scheduler, wire = _wire()
    senders = [_bus(wire, f"n{i}") for i in range(4)]
    listener = _bus(wire, "listener", accepted)
    everyone = _bus(wire, "everyone")
    for sender, at_us, frame_id, data in traffic:
        def send(s: int = sender, i: int = frame_id, d: bytes = data) -> None:
            senders[s].send(_message(i, d))
        scheduler.at(at_us / 1e6, send)
    scheduler.run()
    try:
        frames = _drain(everyone)
        got = [(f.sender, f.arbitration_id, bytes(f.data), f.started_at) for f in frames]
        expected = _reference_schedule(traffic)
        assert [g[:3] for g in got] == [e[:3] for e in expected]
        assert [g[3] for g in got] == pytest.approx([e[3] for e in expected], abs=1e-12)
        previous_end = 0.0
        for frame in frames:
            assert frame.timestamp == pytest.approx(frame.started_at + frame_duration(frame, BITRATE))
            assert frame.started_at >= max(previous_end, frame.queued_at) - 1e-12
            previous_end = frame.timestamp
        heard = _drain(listener)
        assert heard == [f for f in frames if not accepted or f.arbitration_id in accepted]
        assert all(any(h is f for f in frames) for h in heard)  # the same object, not a copy
        assert wire.stats.frames == len(traffic)
        assert wire.stats.busy_s == pytest.approx(sum(f.timestamp - f.started_at for f in frames))
    finally:
        for bus in (*senders, listener, everyone):
            bus.shutdown()


def test_an_ideal_wire_delivers_at_once_like_virtual() -> None:
    _, wire = _wire(0)
    a, b = _bus(wire, "a"), _bus(wire, "b")
    try:
        a.send(_message(0x10, b"\x01\x02"))
        got = b.recv(0)
        assert got is not None and bytes(got.data) == b"\x01\x02" and got.timestamp == 0.0
        assert a.recv(0) is None  # not its own frame
    finally:
        a.shutdown()
        b.shutdown()


def test_an_injected_error_costs_an_error_frame_and_a_resend() -> None:
    scheduler, wire = _wire()
    a, b = _bus(wire, "a"), _bus(wire, "b")
    try:
        wire.inject_errors(1, frame_id=0x55)
        msg = _message(0x55, b"\xAA" * 8)
        a.send(msg)
        scheduler.run()
        frames = _drain(b)
        assert len(frames) == 1
        duration = frame_duration(msg, BITRATE)
        assert frames[0].started_at == pytest.approx(duration + ERROR_FRAME_BITS / BITRATE)
        assert frames[0].timestamp == pytest.approx(2 * duration + ERROR_FRAME_BITS / BITRATE)
        assert wire.stats.errors == 1 and wire.stats.frames == 1
    finally:
        a.shutdown()
        b.shutdown()


def test_a_base_frame_beats_an_extended_one_with_the_same_first_bits() -> None:
    base = _message(0x123, b"")
    extended = _message(0x123 << 18, b"", extended=True)
    remote = can.Message(arbitration_id=0x123, is_remote_frame=True, is_extended_id=False)
    assert arbitration_key(base) < arbitration_key(remote) < arbitration_key(extended)


def _arbitration_bits(msg: can.Message) -> list[int]:
    """The arbitration field as the bits a transceiver sends, one by one (ISO 11898-1)."""
    rtr = [1 if msg.is_remote_frame else 0]
    if msg.is_extended_id:
        ident = msg.arbitration_id
        return ([ident >> (28 - k) & 1 for k in range(11)] + [1, 1]
                + [ident >> (17 - k) & 1 for k in range(18)] + rtr)
    return [msg.arbitration_id >> (10 - k) & 1 for k in range(11)] + rtr + [0]


_FRAMES = st.builds(
    lambda extended, frame_id, remote: can.Message(
        arbitration_id=frame_id & (0x1FFFFFFF if extended else 0x7FF), is_extended_id=extended,
        is_remote_frame=remote),
    st.booleans(), st.integers(0, 0x1FFFFFFF), st.booleans(),
)


@settings(max_examples=300, derandomize=True, deadline=None)
@given(_FRAMES, _FRAMES)
def test_arbitration_keys_order_frames_as_their_bits_do(a: can.Message, b: can.Message) -> None:
    """The wire compares one number per frame; the bus compares bits until one is dominant."""
    bits_a, bits_b = _arbitration_bits(a), _arbitration_bits(b)
    assert (arbitration_key(a) < arbitration_key(b)) == (bits_a < bits_b)
    assert (arbitration_key(a) == arbitration_key(b)) == (bits_a == bits_b)


def test_python_can_opens_it_by_name_and_shares_a_channel_in_real_time() -> None:
    assert "plcnet-sim" in can.VALID_INTERFACES
    with can.Bus(interface="plcnet-sim", channel="shared-test", bitrate=125_000) as a, \
         can.Bus(interface="plcnet-sim", channel="shared-test", bitrate=125_000) as b:
        started = time.monotonic()
        a.send(_message(0x7, b"\x00" * 8))
        got = b.recv(timeout=2.0)
        waited = time.monotonic() - started
        assert got is not None and got.arbitration_id == 0x7
        # It arrived no sooner than its bits take at 125 kbit/s.
        assert waited >= frame_bits(got) / 125_000 * 0.9


def _stuffed(bits: list[int]) -> list[int]:
    out: list[int] = []
    run, last = 0, -1
    for bit in bits:
        out.append(bit)
        run, last = (run + 1, last) if bit == last else (1, bit)
        if run == 5:
            out.append(1 - bit)
            run, last = 1, 1 - bit
    return out


@settings(max_examples=300, derandomize=True, deadline=None)
@given(st.integers(0, 0x1FFFFFFF), st.binary(max_size=8), st.booleans(), st.booleans())
def test_a_frame_lasts_its_stuffed_bits(frame_id: int, data: bytes, extended: bool, remote: bool) -> None:
    """The count equals the length of the frame actually stuffed bit by bit, whose CRC checks."""
    from plcnet.fieldbus.bits import CRC15_POLY, TRAILER_BITS, _header, _payload

    msg = can.Message(arbitration_id=frame_id if extended else frame_id & 0x7FF, data=data,
                      is_extended_id=extended, is_remote_frame=remote, dlc=len(data))
    body = _header(msg) + _payload(msg)
    body += [(crc(body, CRC15_POLY, 15) >> s) & 1 for s in range(14, -1, -1)]
    assert crc(body, CRC15_POLY, 15) == 0  # a receiver's check of the whole field passes
    assert frame_bits(msg) == len(_stuffed(body)) + TRAILER_BITS
    payload = 0 if remote else 8 * len(data)
    header = 67 if extended else 47
    assert header + payload <= frame_bits(msg) <= header + payload + (header - 13 + payload - 1) // 4


@pytest.mark.parametrize(("given", "said"), [
    ({"bitrate": -1}, "bitrate -1: must be a whole number of bit/s from 0 to 1000000"),
    ({"bitrate": "abc"}, "bitrate 'abc': must be a whole number"),
    ({"bitrate": 1.5}, "bitrate 1.5: must be a whole number"),
    ({"bitrate": 10**12}, "bitrate 1000000000000: must be a whole number"),
    ({"bitrate": 500_000, "data_bitrate": -3}, "data_bitrate -3: must be a whole number of bit/s from 5"),
    ({"bitrate": 500_000, "data_bitrate": "x"}, "data_bitrate 'x': must be a whole number"),
])
def test_a_bus_with_a_bit_rate_no_wire_has_is_refused_when_it_is_made(given: dict, said: str) -> None:
    """A negative data rate made FD frames arrive before they were sent; text failed at each send."""
    with pytest.raises(ValueError, match=re.escape(said)):
        can.Bus(interface="plcnet-sim", channel="bad-rate-test", **given)


def test_a_bit_rate_given_as_text_as_configuration_files_give_it_is_taken() -> None:
    with can.Bus(interface="plcnet-sim", channel="text-rate-test", bitrate="250000") as bus:
        assert bus.wire.bitrate == 250_000
