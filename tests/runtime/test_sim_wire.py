"""The simulated clock on plcnet-sim: an ideal wire runs a cell exactly as python-can's virtual bus
does, and a timed one delays every frame by its bits on the wire.

Why: `--clock sim` runs on plcnet-sim by default so that a simulation predicts the bus; with the
timing taken out (`bus: {bitrate: 0}`) nothing else may differ, firing for firing, or the
prediction would be of another cell.
"""

from __future__ import annotations

import dataclasses
from itertools import pairwise

import pytest
from runtime_cells import ROBOT_CELL, TWO_ROBOT_CELL

from plcnet.cell import BusTiming, load_cell
from plcnet.fieldbus.bits import frame_duration
from plcnet.fieldbus.simbus import WireFrame
from plcnet.runtime.cellrun import SIM_BUS, CellRun
from plcnet.runtime.plan import plan_for_cell
from plcnet.testing.hil import private_bus

WORKPIECES = 4


def _run(cell, bus: str) -> CellRun:
    run = CellRun(plan_for_cell(cell), bus=bus, clock="sim", keep_frames=True)
    run.run(workpieces=WORKPIECES, until=WORKPIECES * 40.0)
    run.close()
    return run


def _firings(run: CellRun) -> list[tuple[float, str, str, str | None]]:
    return [(f.time, f.node, f.transition, f.gid) for f in run.log.firings]


@pytest.mark.parametrize("path", [ROBOT_CELL, TWO_ROBOT_CELL], ids=["paper", "two_robots"])
def test_an_ideal_wire_fires_exactly_as_the_virtual_bus(path) -> None:
    cell = load_cell(path)
    ideal = _run(dataclasses.replace(cell, bus=BusTiming(0)), SIM_BUS)
    virtual = _run(cell, private_bus())
    assert ideal.bus_spec.startswith("plcnet-sim") and virtual.bus_spec.startswith("virtual")
    assert ideal.workpieces_out == virtual.workpieces_out == WORKPIECES
    assert len(_firings(ideal)) > 40
    assert _firings(ideal) == _firings(virtual)
    frames = [(round(t, 9), bytes(m.data), m.arbitration_id) for t, _node, m in ideal.log.frames]
    assert frames == [(round(t, 9), bytes(m.data), m.arbitration_id) for t, _node, m in virtual.log.frames]


def test_a_timed_wire_carries_one_frame_at_a_time_for_its_bits() -> None:
    cell = load_cell(ROBOT_CELL)
    assert cell.bus.bitrate == 500_000  # the default
    run = CellRun(plan_for_cell(dataclasses.replace(cell, bus=BusTiming(125_000))), bus=SIM_BUS, clock="sim",
                  keep_frames=True)
    wire = run.sim_wire
    assert wire is not None and wire.bitrate == 125_000
    crossed: list[WireFrame] = []  # every frame as it left the wire, its last bit passed
    wire.on_arrival.append(crossed.append)
    run.run(workpieces=WORKPIECES, until=WORKPIECES * 40.0)
    run.close()
    assert run.workpieces_out == WORKPIECES
    stats = wire.stats
    assert stats.frames == len(crossed) > 1000
    assert 0 <= len(run.log.frames) - len(crossed) <= 10  # sent, still queued when the run stopped
    # one frame at a time: each starts when it was queued or the one before ended, whichever is later
    durations = [frame_duration(f, 125_000) for f in crossed]
    on_wire = stats.busy_s - sum(durations)  # a frame still on the wire when the run stopped, if any
    assert -1e-9 <= on_wire <= 160 / 125_000
    for frame, duration in zip(crossed, durations, strict=True):
        assert frame.timestamp == pytest.approx(frame.started_at + duration, abs=1e-9)
        assert frame.started_at >= frame.queued_at
    for before, after in pairwise(crossed):
        assert after.started_at >= before.timestamp - 1e-9
    assert stats.arbitration_losses > 0  # frames queued together: the lower identifier went first
    # the cell runs slower than on an ideal wire, and finishes the same work
    ideal = _run(dataclasses.replace(cell, bus=BusTiming(0)), SIM_BUS)
    assert run.scheduler.now() > ideal.scheduler.now()
