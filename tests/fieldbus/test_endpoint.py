"""Endpoint: E2E encode/decode round trips, every rejection reason, counters, and a fuzz test."""

from __future__ import annotations

import json

import can
import pytest
from cantools.database.can import Database
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from plcnet.errors import InputError
from plcnet.fieldbus import Endpoint, Frame, Reason, Rejected
from plcnet.fieldbus.e2e import COUNTER, CRC


def _sample_signals(database: Database, name: str, seed: int) -> dict:
    """Valid, non-default values for every signal of a message (choices by name)."""
    values = {}
    message = database.get_message_by_name(name)
    for index, signal in enumerate(message.signals):
        if signal.name in (COUNTER, CRC):
            continue
        if signal.choices:
            names = [str(v) for v in signal.choices.values()]
            values[signal.name] = names[(seed + index) % len(names)]
            continue
        low = signal.minimum if signal.minimum is not None else 0
        high = signal.maximum if signal.maximum is not None else (1 << signal.length) - 1
        raw_span = (high - low) / signal.scale
        values[signal.name] = low + ((seed * 7 + index * 3) % (int(raw_span) + 1)) * signal.scale
        if signal.scale == 1:
            values[signal.name] = int(values[signal.name])
    return values


def test_every_message_round_trips_with_e2e(robot_db: Database):
    sender = Endpoint(robot_db)
    receiver = Endpoint(robot_db)
    for message in robot_db.messages:
        for seed in range(20):  # past one counter wrap-around
            signals = _sample_signals(robot_db, message.name, seed)
            msg = sender.encode(message.name, signals)
            assert msg.arbitration_id == message.frame_id and not msg.is_extended_id
            assert msg.dlc == len(msg.data) == message.length
            frame = receiver.decode(msg)
            assert isinstance(frame, Frame), (message.name, frame)
            assert frame.name == message.name and frame.sender == message.senders[0]
            assert frame.counter == seed % 16
            assert frame.signals.keys() == signals.keys()
            for key, value in signals.items():
                expected = pytest.approx(value) if isinstance(value, float) else value
                assert frame.signals[key] == expected, (message.name, key)
            json.dumps(frame.signals)  # plain values only
    assert receiver.accepted == 20 * len(robot_db.messages)
    assert not receiver.rejected


def test_encoding_is_cantools_with_the_crc_over_data_id_and_bytes(robot_db: Database):
    from plcnet.fieldbus.crc import crc8_sae_j1850

    msg = Endpoint(robot_db).encode("SYS_Fire", {"GlobalId": 3, "Sequence": 9})
    message = robot_db.get_message_by_name("SYS_Fire")
    decoded = message.decode(msg.data)
    assert decoded["GlobalId"] == 3 and decoded["Sequence"] == 9 and decoded["Counter"] == 0
    without_crc = bytes(msg.data[1:])  # the template puts the CRC in byte 0
    assert decoded["CRC"] == crc8_sae_j1850(bytes([0x81, 0x00]) + without_crc)


def test_counter_advances_mod_16_per_message(robot_db: Database):
    endpoint = Endpoint(robot_db)
    message = robot_db.get_message_by_name("R_Heartbeat")
    counters = [message.decode(endpoint.encode("R_Heartbeat").data)["Counter"] for _ in range(18)]
    assert counters == [*range(16), 0, 1]
    assert message.decode(Endpoint(robot_db).encode("R_Heartbeat").data)["Counter"] == 0
    other = robot_db.get_message_by_name("R_Report")
    assert other.decode(endpoint.encode("R_Report", {"GlobalId": 1}).data)["Counter"] == 0


def _frame(robot_db: Database, name: str = "R_Report", **signals) -> can.Message:
    return Endpoint(robot_db).encode(name, {"GlobalId": 2, **signals} if name == "R_Report" else signals)


def _clone(msg: can.Message, **changes) -> can.Message:
    fields = {
        "arbitration_id": msg.arbitration_id, "data": bytes(msg.data), "is_extended_id": msg.is_extended_id,
        "dlc": msg.dlc,
    }
    fields.update(changes)
    if "data" in changes and "dlc" not in changes:
        fields["dlc"] = len(changes["data"])
    return can.Message(**fields)


def test_every_rejection_reason_is_produced_and_counted(robot_db: Database):
    good = _frame(robot_db)
    flipped = bytearray(good.data)
    flipped[2] ^= 0x01
    cases = {
        Reason.EXTENDED_ID: _clone(good, is_extended_id=True),
        Reason.REMOTE_FRAME: can.Message(arbitration_id=good.arbitration_id, is_remote_frame=True,
                                         is_extended_id=False, dlc=good.dlc),
        Reason.ERROR_FRAME: can.Message(is_error_frame=True, is_extended_id=False),
        Reason.FD_FRAME: _clone(good, is_fd=True),
        Reason.UNKNOWN_ID: _clone(good, arbitration_id=0x7FF),
        Reason.WRONG_LENGTH: _clone(good, data=bytes(good.data) + b"\x00"),
        Reason.BAD_CRC: _clone(good, data=bytes(flipped)),
    }
    endpoint = Endpoint(robot_db)
    for reason, msg in cases.items():
        result = endpoint.decode(msg)
        assert isinstance(result, Rejected) and result.reason == reason, (reason, result)
        assert result.message is msg and result.detail
    assert endpoint.rejected == {reason.value: 1 for reason in cases}
    assert endpoint.accepted == 0

    sender = Endpoint(robot_db)
    first, second, third = (sender.encode("R_Heartbeat") for _ in range(3))
    sender.encode("R_Heartbeat")  # counter 3 is never delivered
    fifth = sender.encode("R_Heartbeat")
    sixth = sender.encode("R_Heartbeat")
    receiver = Endpoint(robot_db)
    assert isinstance(receiver.decode(second), Frame)  # the first frame seen sets the expectation
    assert receiver.decode(second).reason == Reason.REPEATED_COUNTER
    assert isinstance(receiver.decode(third), Frame)
    assert receiver.decode(first).reason == Reason.SKIPPED_COUNTER  # 0 after 2: a step of 14
    assert receiver.decode(fifth).reason == Reason.SKIPPED_COUNTER  # 4 after 0: one frame lost
    assert isinstance(receiver.decode(sixth), Frame)  # resynchronised on the skipped frame
    assert receiver.rejected == {"repeated_counter": 1, "skipped_counter": 2}


def test_a_frame_copied_to_another_id_fails_the_crc(robot_db: Database):
    msg = Endpoint(robot_db).encode("CV1_Command", {"Code": "carry_in", "Seq": 1})
    cv2 = robot_db.get_message_by_name("CV2_Command").frame_id
    result = Endpoint(robot_db).decode(_clone(msg, arbitration_id=cv2))
    assert isinstance(result, Rejected) and result.reason == Reason.BAD_CRC


def test_counter_gap_tolerates_lost_frames_and_counts_them(robot_db: Database):
    sender = Endpoint(robot_db)
    frames = [sender.encode("MC_Status") for _ in range(6)]
    receiver = Endpoint(robot_db, counter_gap=2)
    assert isinstance(receiver.decode(frames[0]), Frame)
    assert isinstance(receiver.decode(frames[2]), Frame)  # one lost: tolerated
    assert receiver.lost == 1
    assert receiver.decode(frames[5]).reason == Reason.SKIPPED_COUNTER  # two lost: too many
    with pytest.raises(InputError):
        Endpoint(robot_db, counter_gap=0)


def test_counters_are_kept_per_id_and_forget_resets_them(robot_db: Database):
    cv1, cv2 = Endpoint(robot_db), Endpoint(robot_db)
    receiver = Endpoint(robot_db)
    a = [cv1.encode("CV1_Heartbeat") for _ in range(3)]
    b = cv2.encode("CV2_Heartbeat")
    assert isinstance(receiver.decode(a[1]), Frame)
    assert isinstance(receiver.decode(b), Frame)  # another sender: its own expectation
    assert isinstance(receiver.decode(a[2]), Frame)
    receiver.forget(a[0].arbitration_id)
    assert isinstance(receiver.decode(a[0]), Frame)  # as after a restart of CV1


def test_encode_refuses_what_the_node_does_not_send_and_bad_values(robot_db: Database):
    endpoint = Endpoint(robot_db, node="R")
    assert endpoint.sends("R_Command") and not endpoint.sends("SYS_Fire")
    with pytest.raises(InputError, match="R does not send SYS_Fire"):
        endpoint.encode("SYS_Fire", {"GlobalId": 1})
    with pytest.raises(InputError, match="unknown message"):
        endpoint.encode("R_Nothing")
    with pytest.raises(InputError, match="unknown signal"):
        endpoint.encode("R_Command", {"Velocity": 3})
    with pytest.raises(InputError, match="cannot encode"):
        endpoint.encode("R_Command", {"Seq": 256})
    with pytest.raises(InputError, match="cannot encode"):
        endpoint.encode("R_Command", {"Target": "S99"})
    with pytest.raises(InputError, match="cannot encode"):  # a value that cannot even be a key
        endpoint.encode("R_Command", {"Seq": [1]})
    # a value refused once is refused again (the remembered encodes hold only what passed)
    for _ in range(2):
        with pytest.raises(InputError, match="cannot encode"):
            endpoint.encode("R_Command", {"Seq": 256})
    # A failed encode does not advance the counter.
    frame = Endpoint(robot_db).decode(endpoint.encode("R_Command", {"Seq": 1}))
    assert frame.counter == 0


def test_missing_signals_take_their_defaults(robot_db: Database):
    frame = Endpoint(robot_db).decode(Endpoint(robot_db).encode("SYS_Release"))
    assert frame.signals == {"GlobalId": 1, "Sequence": 0, "Reason": "unspecified"}


# -- fuzz: anything at all may arrive on a bus ------------------------------------------------------

@st.composite
def random_frames(draw, valid: list[can.Message]) -> can.Message:
    kind = draw(st.sampled_from(["random", "mutated", "valid", "flags"]))
    if kind == "random":
        extended = draw(st.booleans())
        frame_id = draw(st.integers(0, 0x1FFFFFFF if extended else 0x7FF))
        data = draw(st.binary(max_size=8))
        return can.Message(arbitration_id=frame_id, data=data, is_extended_id=extended, dlc=len(data))
    base = draw(st.sampled_from(valid))
    if kind == "valid":
        return base
    if kind == "flags":
        return can.Message(
            arbitration_id=base.arbitration_id, data=bytes(base.data), dlc=draw(st.integers(0, 15)),
            is_extended_id=draw(st.booleans()), is_remote_frame=draw(st.booleans()),
            is_error_frame=draw(st.booleans()), is_fd=draw(st.booleans()),
        )
    data = bytearray(base.data)
    for _ in range(draw(st.integers(1, 3))):
        if data:
            data[draw(st.integers(0, len(data) - 1))] = draw(st.integers(0, 255))
    if draw(st.booleans()):
        data = data[: draw(st.integers(0, 8))] + draw(st.binary(max_size=2))
    return can.Message(arbitration_id=base.arbitration_id, data=bytes(data), is_extended_id=False,
                       dlc=len(data))


@pytest.fixture(scope="module")
def valid_frames(robot_db: Database) -> list[can.Message]:
    sender = Endpoint(robot_db)
    return [sender.encode(m.name) for m in robot_db.messages for _ in range(3)]


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_fuzz_no_frame_escapes_and_every_frame_is_decoded_or_counted(robot_db, valid_frames, data):
    endpoint = Endpoint(robot_db)
    frames = data.draw(st.lists(random_frames(valid_frames), max_size=40))
    accepted = 0
    for msg in frames:
        result = endpoint.decode(msg)
        assert isinstance(result, Frame | Rejected)
        if isinstance(result, Frame):
            accepted += 1
            assert not msg.is_extended_id and not msg.is_remote_frame and not msg.is_error_frame
            assert len(msg.data) == robot_db.get_message_by_frame_id(msg.arbitration_id).length
            json.dumps(result.signals)
        else:
            assert result.reason in set(Reason)
    assert accepted == endpoint.accepted
    assert accepted + sum(endpoint.rejected.values()) == len(frames)
    assert endpoint.rejected.get(Reason.UNDECODABLE, 0) == 0  # every failure has a precise reason


PROBE_DBC = """VERSION ""
BU_: Probe
BO_ 256 Probe_Status: 8 Probe
 SG_ CRC : 7|8@0+ (1,0) [0|255] "" Vector__XXX
 SG_ Counter : 11|4@0+ (1,0) [0|15] "" Vector__XXX
 SG_ Level : 15|4@0+ (1,0) [0|15] "" Vector__XXX
 SG_ Speed : 23|12@0+ (1,0) [0|4095] "" Vector__XXX
 SG_ Temp : 32|10@1- (0.5,-10) [-200|200] "" Vector__XXX
 SG_ Mode : 48|3@1+ (1,0) [0|7] "" Vector__XXX
 SG_ Flag : 55|1@1+ (1,0) [0|1] "" Vector__XXX
BO_ 257 Probe_Beat: 2 Probe
 SG_ Counter : 0|4@1+ (1,0) [0|15] "" Vector__XXX
 SG_ State : 4|4@1+ (1,0) [0|15] "" Vector__XXX
 SG_ CRC : 8|8@1+ (1,0) [0|255] "" Vector__XXX
VAL_ 256 Mode 0 "Idle" 1 "Run" 2 "Fault" ;
"""


MODES = st.sampled_from(["Idle", "Run", "Fault"])


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(values=st.lists(st.tuples(st.integers(0, 4095), st.integers(-40, 40), MODES, st.integers(0, 1),
                                 st.integers(0, 15)), min_size=1, max_size=40))
def test_remembered_payloads_are_what_cantools_encodes_and_decodes(values) -> None:
    """With the counter laid over remembered payloads (big- and little-endian fields, a counter
    beside other signals in one byte), every frame is cantools' own encoding with counter and CRC,
    and every decode is cantools' decode, however often values repeat under other counters."""
    import cantools

    database = cantools.database.load_string(PROBE_DBC, "dbc")
    sender, receiver = Endpoint(database), Endpoint(database)
    for number, (speed, temp, mode, flag, state) in enumerate(values * 3):  # repeats: remembered ones
        status = {"Level": state, "Speed": speed, "Temp": temp / 2, "Mode": mode, "Flag": flag}
        for name, signals in (("Probe_Status", status), ("Probe_Beat", {"State": state})):
            msg = sender.encode(name, signals)
            message = database.get_message_by_name(name)
            spec_crc = receiver._by_name[name].crc(msg.data)
            plain = {**signals, "Counter": number % 16}
            if "Mode" in plain:
                plain["Mode"] = {"Idle": 0, "Run": 1, "Fault": 2}[mode]
            assert bytes(msg.data) == message.encode({**plain, "CRC": spec_crc})
            frame = receiver.decode(msg)
            assert isinstance(frame, Frame), frame
            assert frame.counter == number % 16
            decoded = message.decode(msg.data, decode_choices=True)
            assert frame.signals == {k: (str(v) if k == "Mode" else v) for k, v in decoded.items()
                                     if k not in (COUNTER, CRC)}
