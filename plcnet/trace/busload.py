"""How long a CAN frame occupies the bus, and the bus load a recording implies.

Classic CAN with worst-case bit stuffing (Davis, Burns, Bril, Lukkien 2007): a data frame with an
11-bit identifier and n data bytes takes 47 + 8n + floor((34 + 8n - 1) / 4) bits, a 29-bit one
67 + 8n + floor((54 + 8n - 1) / 4); both counts include the 3-bit interframe space. An 8-byte
frame is 135 bits (11-bit) or 160 bits (29-bit). A remote frame carries no data bytes. CAN FD
frames are counted with the same formula over their data bytes at the nominal rate, an upper
bound that ignores the bit rate switch.
"""

from __future__ import annotations

BITRATES = (125_000, 250_000, 500_000, 1_000_000)


def frame_bits(data_bytes: int, extended: bool = False) -> int:
    """Worst-case bits on the wire for one classic data frame, interframe space included."""
    if data_bytes < 0:
        raise ValueError(f"data_bytes must be >= 0, not {data_bytes}")
    payload = 8 * data_bytes
    if extended:
        return 67 + payload + (54 + payload - 1) // 4
    return 47 + payload + (34 + payload - 1) // 4


def bus_load(total_bits: int, duration_s: float, bitrate: int) -> float:
    """Fraction of the bus's capacity that `total_bits` over `duration_s` takes (0.0 for no time)."""
    if duration_s <= 0:
        return 0.0
    return total_bits / (duration_s * bitrate)
