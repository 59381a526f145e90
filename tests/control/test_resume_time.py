"""A controller that runs again after falling silent restarts its own clocks at the time on record.

On a real clock every read of it is later than the one before; a replay gives the resume the
time of its `recover` event. The device's silence and the command's stall are measured from that
time, or a replay (and the snapshot a rotated recording begins with) would not find them where
the run had them.
"""

from __future__ import annotations

from plcnet.cell import load_cell
from plcnet.clock import SimClock
from plcnet.control.machine import MachineController
from plcnet.runtime.cellrun import CellRun
from plcnet.runtime.plan import plan_for_cell
from plcnet.testing.hil import private_bus


class Creeping(SimClock):
    """A simulated clock that moves on a microsecond at every read, as a real one does."""

    def now(self) -> float:
        self._now += 1e-6
        return self._now


def test_a_resumed_machine_controller_measures_from_its_recover_event() -> None:
    run = CellRun(plan_for_cell(load_cell("cells/robot_cell.yaml")), bus=private_bus(), clock="sim")
    try:
        run.start()
        run.run(stop=lambda: run.controllers["R"].command_sent_at is not None, until=10.0)
        robot = run.controllers["R"]
        assert isinstance(robot, MachineController) and robot.completed_seq != robot.command_seq
        robot.crash()
        creeping = Creeping(run.scheduler.now())
        run.scheduler.clock = creeping
        robot.resume()
        [recover] = [e for e in run.log.events if (e.kind, e.node) == ("recover", "R")]
        assert robot.last_status_at == recover.time
        assert robot.command_sent_at == recover.time
        assert creeping.now() > recover.time + 1e-6  # the clock did move on while it resumed
    finally:
        run.close()
