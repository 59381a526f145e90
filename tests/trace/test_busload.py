"""Frame lengths with worst-case stuffing against the published values, and the load they imply."""

from __future__ import annotations

import pytest

from plcnet.trace.busload import bus_load, frame_bits


@pytest.mark.parametrize(
    ("data_bytes", "extended", "bits"),
    [
        (8, False, 135),  # Davis et al. 2007: the longest 11-bit frame
        (8, True, 160),  # and the longest 29-bit frame
        (0, False, 55),
        (0, True, 80),
        (1, False, 65),  # 47 + 8 + floor(41 / 4)
        (2, False, 75),
        (4, True, 120),  # 67 + 32 + floor(85 / 4)
    ],
)
def test_frame_bits_known_values(data_bytes: int, extended: bool, bits: int) -> None:
    assert frame_bits(data_bytes, extended) == bits


def test_saturated_bus_matches_physical_frame_rate() -> None:
    # FACTS: at 1 Mbit/s about 7,400 frames/s of 8-byte 11-bit frames with worst-case stuffing.
    assert int(1_000_000 / frame_bits(8)) == 7407
    assert bus_load(7407 * frame_bits(8), 1.0, 1_000_000) == pytest.approx(1.0, abs=2e-4)


def test_bus_load_is_bits_over_capacity() -> None:
    assert bus_load(135 * 100, 0.1, 500_000) == pytest.approx(0.27)
    assert bus_load(1000, 0.0, 500_000) == 0.0


def test_negative_length_is_refused() -> None:
    with pytest.raises(ValueError, match="data_bytes"):
        frame_bits(-1)
