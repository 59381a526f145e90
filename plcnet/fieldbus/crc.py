"""CRC-8 SAE J1850 as AUTOSAR E2E profile 1 uses it (poly 0x1D, init 0xFF, final xor 0xFF).

cantools computes AUTOSAR end-to-end CRCs only for ARXML databases, so the DBC side needs its own.
`crccheck` (installed with cantools) has this CRC as `Crc8SaeJ1850`, and tests/fieldbus/test_crc.py
checks that both agree on random data; but the endpoint checks every frame on the bus, and
crccheck takes 6.5 µs a frame against 0.5 µs for this table with the data-id state computed once
per identifier (measured on these machines), so the hot path keeps the table.
"""

from __future__ import annotations

from collections.abc import Iterable

POLY = 0x1D
INIT = 0xFF
XOR_OUT = 0xFF


def _table() -> tuple[int, ...]:
    table = []
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = ((crc << 1) ^ POLY) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
        table.append(crc)
    return tuple(table)


TABLE = _table()


def crc8_update(state: int, data: Iterable[int]) -> int:
    """Feed `data` into a running (not yet final-xored) CRC state."""
    table = TABLE
    for byte in data:
        state = table[state ^ byte]
    return state


def crc8_sae_j1850(data: Iterable[int], state: int = INIT) -> int:
    """The finished checksum of `data`, starting from `state` (the init value unless resumed)."""
    return crc8_update(state, data) ^ XOR_OUT


def data_id_state(frame_id: int) -> int:
    """The CRC state after the data id (frame id low byte, then high byte), computed once per id."""
    return crc8_update(INIT, (frame_id & 0xFF, frame_id >> 8 & 0xFF))
