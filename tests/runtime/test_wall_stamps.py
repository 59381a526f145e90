"""Wall-clock stamps moved onto a run's clock: the offset must hold on a loaded machine.

Why: a bus monitor stamps each frame with the kernel's receive time (wall clock), moved onto the
run's clock by a measured offset, and `replay --verify` holds those stamps to a few milliseconds
against the scans that read the frames. A measurement taken while the process is preempted
between its clock reads must not become the offset for a second.
"""

from __future__ import annotations

import pytest

from plcnet.clock import WallStamps

WALL_AHEAD = 1_000_000.0  # the wall clock minus the run's clock


class Clocks:
    """A run clock and a wall clock; each wall read after a run read may come late by the next
    delay given (a preemption between the two reads)."""

    def __init__(self, delays: list[float]) -> None:
        self.run = 10.0
        self.delays = list(delays)
        self.reads = 0

    def clock(self) -> float:
        return self.run

    def wall(self) -> float:
        self.reads += 1
        if self.reads % 2 == 0:  # the read after the run clock's: late by a preemption, maybe
            late = self.delays.pop(0) if self.delays else 0.0001
            self.run += late
        return self.run + WALL_AHEAD


def error(stamps: WallStamps, clocks: Clocks) -> float:
    """How far the run time of a frame received now is off."""
    received = clocks.run + WALL_AHEAD
    return stamps.to_run(received) - (received - WALL_AHEAD)


def test_the_narrowest_of_its_tries_sets_the_offset() -> None:
    clocks = Clocks([0.3, 0.2, 0.0002])
    stamps = WallStamps(clocks.clock, clocks.wall)
    received = clocks.run + WALL_AHEAD
    assert stamps.to_run(received) == pytest.approx(received - WALL_AHEAD, abs=0.0002)
    assert stamps.uncertainty_s <= 0.0002


def test_a_loaded_moment_is_measured_again_soon_and_a_better_bracket_wins() -> None:
    clocks = Clocks([0.05] * WallStamps.TRIES + [0.0001])
    stamps = WallStamps(clocks.clock, clocks.wall)
    first = error(stamps, clocks)
    assert abs(first) >= 0.02  # every try was preempted: the offset is off by half a bracket
    clocks.run += WallStamps.RETRY_S * 2  # well within a second: measured again all the same
    second = error(stamps, clocks)
    assert abs(second) <= 0.0001


def test_a_wider_bracket_later_does_not_replace_a_tight_one() -> None:
    clocks = Clocks([0.0001])
    stamps = WallStamps(clocks.clock, clocks.wall)
    stamps.to_run(clocks.run + WALL_AHEAD)
    clocks.delays = [0.4] * WallStamps.TRIES  # the next calibration, a second on, is all preempted
    clocks.run += WallStamps.RECALIBRATE_S * 1.5
    late = error(stamps, clocks)
    assert abs(late) <= 0.0001 + WallStamps.SLEW * 2
