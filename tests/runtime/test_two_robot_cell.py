"""The second cell: two robots with a mid-air handover (three direct global transitions between
R1 and R2), on the simulated clock."""

from __future__ import annotations

from runtime_cells import TWO_ROBOT_CELL

from plcnet.control.plan import SYSTEM, Via
from plcnet.testing.hil import HilCell, firing_sequence_problem, global_firing_problems, path_problems

HANDOVER_PATH = ("S12", "R1", "S32", "R1", "R2", "S41", "out")


def test_the_two_robot_cell_hands_every_workpiece_over(hil_cell) -> None:
    cell: HilCell = hil_cell(TWO_ROBOT_CELL)
    assert cell.run_until(lambda: cell.holding() or cell.run.workpieces_out >= 10, timeout=300.0)
    assert cell.settle()
    assert cell.faults() == [] and cell.holds() == []
    assert cell.run.workpieces_out >= 10
    assert path_problems(cell.plant, HANDOVER_PATH) == []
    assert global_firing_problems(cell.log, cell.plan, within=0.0) == []
    system_net = cell.plan.controller(SYSTEM).net
    assert firing_sequence_problem(cell.conceptual_sequence(), system_net) is None
    # The handover's direct synchronisations between the robots each fired once a workpiece.
    direct = [g for g in cell.plan.globals if g.via is Via.DIRECT and set(g.machines) == {"R1", "R2"}]
    assert len(direct) == 3
    for spec in direct:
        parts = [f for f in cell.log.firings if f.gid == spec.gid]
        assert len(parts) == 2 * len([f for f in parts if f.node == "R2"]) >= 20, spec.gid
