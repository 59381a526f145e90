"""How long a CAN frame occupies the bus, and the bus load a recording implies.

Classic CAN with worst-case bit stuffing (Davis, Burns, Bril, Lukkien 2007): a data frame with an
11-bit identifier and n data bytes takes 47 + 8n + floor((34 + 8n - 1) / 4) bits, a 29-bit one
67 + 8n + floor((54 + 8n - 1) / 4); both counts include the 3-bit interframe space. An 8-byte
frame is 135 bits (11-bit) or 160 bits (29-bit). A remote frame carries no data bytes.

A CAN FD frame has two bit rates: its arbitration and trailer at the nominal rate, and, when it
switches (BRS), its data phase at the data bit rate. The trace layer cannot count FD bits itself
(the bit layout lives in the fieldbus layer), so the caller gives the bits of each phase of a
frame and the bit rates the recording ran at (`RecordedBus`). Without one, an FD frame is counted
with the classic formula over its data bytes at the nominal rate, a rough estimate.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from plcnet.trace.records import RawFrame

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


@dataclass(frozen=True)
class RecordedBus:
    """The bus a recording ran on, as far as it says, and how its CAN FD frames are timed.

    `phase_bits(frame)`: an FD frame's bits before the bit-rate switch and after it (stuff bits
    included); `bitrate`: the nominal rate (None: not said); `data_bitrate`: the data phase's rate
    (None: not said, and a frame that switches is counted at the nominal rate throughout, an upper
    bound); `source`: where the rates come from, or why there are none, in words for the summary."""

    phase_bits: Callable[[RawFrame], tuple[int, int]]
    bitrate: int | None
    data_bitrate: int | None
    source: str

    def data_rate(self, bitrate: int) -> int:
        """The data phase's rate on a bus at nominal `bitrate`: the recording's data bit rate, never
        below the nominal one (an FD bus's data phase is at least as fast as its arbitration)."""
        return max(bitrate, self.data_bitrate or bitrate)


def phase_load(
    nominal_bits: int, data_bits: int, duration_s: float, bitrate: int, data_bitrate: int
) -> float:
    """Fraction of the bus's time that `nominal_bits` at `bitrate` and `data_bits` (FD data phases)
    at `data_bitrate` take over `duration_s` (0.0 for no time)."""
    if duration_s <= 0:
        return 0.0
    return (nominal_bits / bitrate + data_bits / data_bitrate) / duration_s
