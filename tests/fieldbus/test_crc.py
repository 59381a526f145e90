"""CRC-8 SAE J1850 against its published check value and an independent implementation."""

from __future__ import annotations

from crccheck.crc import Crc8SaeJ1850
from hypothesis import given
from hypothesis import strategies as st

from plcnet.fieldbus.crc import INIT, crc8_sae_j1850, crc8_update, data_id_state


def test_check_value_of_the_standard():
    # The catalogue check value of CRC-8/SAE-J1850 over "123456789".
    assert crc8_sae_j1850(b"123456789") == 0x4B
    assert crc8_sae_j1850(b"") == 0x00  # init 0xFF xor 0xFF


@given(st.binary(max_size=16))
def test_agrees_with_crccheck(data: bytes):
    assert crc8_sae_j1850(data) == Crc8SaeJ1850.calc(data)


@given(st.integers(0, 0x7FF), st.binary(max_size=8))
def test_data_id_state_is_the_crc_of_the_id_bytes_first(frame_id: int, data: bytes):
    resumed = crc8_sae_j1850(data, data_id_state(frame_id))
    assert resumed == Crc8SaeJ1850.calc(bytes([frame_id & 0xFF, frame_id >> 8]) + data)
    assert crc8_update(INIT, b"") == INIT
