"""Event-driven scans change nothing but the speed under faults too.

On the simulated clock a machine controller does not scan at each heartbeat: it scans when a frame
it acts on arrives, and at the deadlines of the checks on its own clock (`next_check`: the
device's silence, a command's stall and repeat, a direct request's repeat). Lost, repeated,
damaged and delayed frames of controllers and devices, a stalled command, a device that falls
silent, and a controller that falls silent and comes back exercise every one of those deadlines:
the firings, the faults and the events of the run must be those of scanning every cycle, at the
same times.
"""

from __future__ import annotations

from typing import Any

import pytest

from plcnet.cell import load_cell
from plcnet.runtime.cellrun import CellRun
from plcnet.runtime.plan import plan_for_cell
from plcnet.testing.faulty_bus import inject_port_faults
from plcnet.testing.hil import private_bus

CELL = "cells/robot_cell.yaml"
DEVICE_NOISE = {"drop": 0.05, "duplicate": 0.03, "corrupt": 0.02, "delay": {"p": 0.05, "s": 0.03}}
CASES: dict[str, dict[str, Any]] = {
    "lossy bus": {m: {**DEVICE_NOISE, "seed": 7} for m in ("CV1", "R", "MC", "CV2")},
    "stalled grip": {"R": {"stall": {"grip": 2}}},
    "silent machining center": {"MC": {"crash": 14.0}},
    "silent controller": {},
}
CONTROLLER_SILENT = (14.0, 16.5)  # the MC controller falls silent, and runs again (then a reset)


def run_log(event_driven: bool, case: str) -> dict[str, list]:
    faults = CASES[case]
    lossy_controllers, silent_controller = case == "lossy bus", case == "silent controller"
    plan = plan_for_cell(load_cell(CELL))
    run = CellRun(plan, bus=private_bus(), clock="sim", event_driven=event_driven, faults=faults)
    try:
        if lossy_controllers:
            for node in run.controllers.values():
                inject_port_faults(node, drop=0.03, duplicate=0.02, corrupt=0.02, seed=3)
        if silent_controller:
            mc, system = run.controllers["MC"], run.controllers["system"]
            down, up = CONTROLLER_SILENT
            run.scheduler.at(down, mc.crash)
            run.scheduler.at(up, mc.resume)
            run.scheduler.at(up + 1.0, system.request_reset)
        run.run(workpieces=4, until=60.0)
        firings = [(round(f.time, 6), f.node, f.transition, f.gid) for f in run.log.firings]
        events = [(round(e.time, 6), e.kind, e.node, e.text) for e in run.log.events]
        return {"firings": firings, "events": events, "out": [run.workpieces_out]}
    finally:
        run.close()


@pytest.mark.parametrize("case", CASES)
def test_faulty_runs_scanning_on_demand_are_the_runs_scanning_every_cycle(case: str) -> None:
    every_cycle = run_log(False, case)
    on_demand = run_log(True, case)
    assert len(every_cycle["firings"]) > 20
    assert on_demand["firings"] == every_cycle["firings"]
    assert on_demand["events"] == every_cycle["events"]
