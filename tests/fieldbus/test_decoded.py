"""Decoded signals as a recording keeps them: remembered past the counter and CRC, equal to cantools.

Checked on generated payloads (hypothesis, seeded) of every message of the shipped cells'
databases and of a database with messages the shortcut must not take (no E2E layout, a counter
with choices, a multiplexed message): the same values, in the same order, as cantools' own
decode of each payload, and the same error where cantools refuses one.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import cantools
import pytest
from cantools.database.can import Database
from hypothesis import given, settings
from hypothesis import strategies as st

from plcnet.cell import load_cell
from plcnet.fieldbus import cell_database
from plcnet.fieldbus.decoded import DecodedSignals, plain

ROOT = Path(__file__).resolve().parents[2]

ODD_MESSAGES = """VERSION ""

BU_: A B

BO_ 256 Plain: 2 A
 SG_ Speed : 0|12@1+ (0.5,0) [0|2047] "" B
 SG_ Flag : 12|1@1+ (1,0) [0|1] "" B

BO_ 257 NamedCounter: 3 A
 SG_ CRC : 0|8@1+ (1,0) [0|255] "" B
 SG_ Counter : 8|4@1+ (1,0) [0|15] "" B
 SG_ Mode : 12|4@1+ (1,0) [0|15] "" B

BO_ 258 Muxed: 3 A
 SG_ CRC : 0|8@1+ (1,0) [0|255] "" B
 SG_ Counter : 8|4@1+ (1,0) [0|15] "" B
 SG_ Page M : 12|4@1+ (1,0) [0|15] "" B
 SG_ Low m0 : 16|8@1+ (1,0) [0|255] "" B
 SG_ High m1 : 16|8@1+ (1,0) [0|255] "" B

VAL_ 257 Counter 0 "zero" 1 "one" ;
VAL_ 257 Mode 0 "off" 1 "on" ;
"""


def _databases() -> list[Database]:
    names = ("robot_cell.yaml", "two_robot_cell.yaml", "two_step_line.yaml")
    cells = [ROOT / "cells" / name for name in names]
    odd = cantools.database.load_string(ODD_MESSAGES, "dbc")
    return [*(cell_database(load_cell(path)) for path in cells), odd]


DATABASES = _databases()
MESSAGES = [(index, message.frame_id) for index, db in enumerate(DATABASES) for message in db.messages]


def _cantools(database: Database, frame_id: int, data: bytes) -> list[tuple[str, Any]] | str:
    try:
        decoded = database.get_message_by_frame_id(frame_id).decode(data, decode_choices=True, scaling=True)
    except Exception as exc:
        return type(exc).__name__
    return [(name, plain(value)) for name, value in decoded.items()]


def _ours(decoder: DecodedSignals, frame_id: int, data: bytes) -> list[tuple[str, Any]] | str:
    try:
        signals = decoder.of(frame_id, data)
    except Exception as exc:
        return type(exc).__name__
    assert signals is not None
    return list(signals.items())


@settings(max_examples=400, derandomize=True, deadline=None)
@given(st.sampled_from(MESSAGES), st.data())
def test_every_payload_decodes_as_cantools_decodes_it(message: tuple[int, int], data: st.DataObject) -> None:
    index, frame_id = message
    database = DATABASES[index]
    decoder = DecodedSignals(database, kept=8)  # small: forgetting is exercised too
    length = database.get_message_by_frame_id(frame_id).length
    # Payloads that share everything but counter and CRC (the remembered case), and odd lengths.
    first = data.draw(st.binary(min_size=length, max_size=length))
    alike = st.one_of(  # the cells' E2E fields: CRC in byte 0, the counter in byte 1's low bits
        st.integers(0, 255).map(lambda b: bytes([b]) + first[1:]),
        st.integers(0, 15).map(lambda n: first[:1] + bytes([first[1] & 0xF0 | n]) + first[2:]),
    )
    others = st.one_of(st.binary(min_size=length, max_size=length), st.binary(max_size=length + 1))
    payloads = [first, *data.draw(st.lists(st.one_of(alike, others), max_size=8))]
    for payload in payloads:
        assert _ours(decoder, frame_id, payload) == _cantools(database, frame_id, payload), payload.hex()


def test_an_unknown_identifier_has_no_signals() -> None:
    assert DecodedSignals(DATABASES[-1]).of(0x7FF, b"\0\0") is None


@pytest.mark.parametrize("frame_id", [256, 257, 258])
def test_messages_off_the_shortcut_still_decode_as_cantools(frame_id: int) -> None:
    database = DATABASES[-1]
    decoder = DecodedSignals(database)
    for value in range(0, 256, 17):
        payload = bytes([value, value ^ 0x5A, 0x01]) if frame_id != 256 else bytes([value, 0x0F])
        assert _ours(decoder, frame_id, payload) == _cantools(database, frame_id, payload)
