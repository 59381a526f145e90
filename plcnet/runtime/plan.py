"""The runtime's plan of a cell, from the design layer's refinement."""

from __future__ import annotations

from plcnet.cell.model import Cell
from plcnet.cell.participants import SYSTEM
from plcnet.control.plan import CellPlan, ControllerPlan, GlobalSpec
from plcnet.design import Design, refine


def plan_for_cell(cell: Cell) -> CellPlan:
    """Refine the cell (every level checked) and say what each controller runs.

    It trusts the cell beyond what refining it needs: a cell file is loaded through the rule book
    (`plcnet.rulebook.load`, then `plan_for_design`), as `plcnet run` does.
    """
    return plan_for_design(refine(cell))


def plan_for_design(design: Design) -> CellPlan:
    """What each controller of a designed cell runs."""
    cell = design.cell
    local = dict(design.local)
    controllers = [ControllerPlan(SYSTEM, cell.system.node, cell.system.scan_ms / 1e3, local[SYSTEM])]
    for machine in cell.machines:
        if machine.name in local:
            net = local[machine.name]
            cycle_s = machine.scan_ms / 1e3
            controllers.append(ControllerPlan(machine.name, machine.node, cycle_s, net, machine))
    globals_ = tuple(
        GlobalSpec(
            gid=g.gid,
            number=int(g.gid.lstrip("G")),
            participants=tuple(g.participants),
            parts=tuple(g.parts),
            via=g.via,
            label=g.label,
        )
        for g in design.globals
    )
    return CellPlan(cell, tuple(controllers), globals_, cell.system.heartbeat_ms / 1e3)
