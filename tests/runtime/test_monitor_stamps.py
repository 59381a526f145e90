"""When the bus monitor says a frame of another process arrived.

A node's scans and its recording's monitor share one interpreter: a scan (or a busy host) can keep
the monitor's thread waiting while frames queue in its socket. Stamped when the thread gets them,
those frames would go on record later than the scans that read them, by as long as the thread
waited. The monitor stamps each with when the bus received it instead, moved onto the run's clock.
"""

from __future__ import annotations

import time
import uuid
from pathlib import Path

import can

from plcnet.cell import load_cell
from plcnet.fieldbus import Endpoint, cell_database
from plcnet.runtime.recording import BusMonitor

CELL = Path(__file__).resolve().parents[2] / "cells" / "robot_cell.yaml"
DATABASE = cell_database(load_cell(CELL))
RUN_NOW = 100.0  # the run's clock when the monitor's thread gets the frame


class Calls:
    """An observer that keeps what the monitor records."""

    def __init__(self) -> None:
        self.frames: list[tuple[float, str | None, str]] = []

    def frame(self, stamp: float, node: str | None, direction: str, _msg: can.Message) -> None:
        self.frames.append((stamp, node, direction))


def recorded_at(received_ago: float | None, *, realtime: bool = True) -> float:
    """The stamp the monitor records for R's Status received `received_ago` s before its thread
    gets it (None: a message without a timestamp)."""
    calls = Calls()
    monitor = BusMonitor(f"virtual:stamps-{uuid.uuid4().hex}", calls, lambda: RUN_NOW,  # type: ignore[arg-type]
                         DATABASE, ["CV1", "MC"], realtime=realtime)
    try:
        msg = Endpoint(DATABASE, "R_DEV").encode("R_Status", {})
        msg.timestamp = 0.0 if received_ago is None else time.time() - received_ago
        monitor.on_message_received(msg)
    finally:
        monitor.close()
    [(stamp, node, direction)] = calls.frames
    assert (node, direction) == ("R_DEV", "rx")
    return stamp


def test_a_frame_the_monitor_gets_late_is_stamped_when_the_bus_received_it() -> None:
    stamp = recorded_at(0.35)
    assert RUN_NOW - 0.36 < stamp < RUN_NOW - 0.34


def test_a_timestamp_that_cannot_be_a_wait_leaves_the_frame_at_the_monitor_time() -> None:
    assert recorded_at(BusMonitor.LONGEST_WAIT_S + 5.0) == RUN_NOW  # the wall clock stepped
    assert recorded_at(-1.0) == RUN_NOW  # a timestamp in the future
    assert recorded_at(None) == RUN_NOW  # an interface that gives none


def test_on_the_simulated_clock_the_wall_clock_stamp_is_not_used() -> None:
    assert recorded_at(0.35, realtime=False) == RUN_NOW
