"""Cells that fail mid-run, built past the cell loader and the design checks (which refuse them).

The paper's cell is planned as it is, then the machining center's `process` command is given a
program number its Command frame cannot carry (`Program` is 8 bits), so the failure can only
show when the controller encodes the frame, once the part is in the vice.
"""

from __future__ import annotations

from dataclasses import replace

from runtime_cells import ROBOT_CELL

from plcnet.cell import load_cell
from plcnet.control.plan import CellPlan
from plcnet.net.model import Command, Net
from plcnet.runtime.plan import plan_for_cell

BAD_PROGRAM = 4711


def _with_program(command: Command, program: int) -> Command:
    if command.code != "process":
        return command
    params = dict(command.params)
    params["program"] = program
    return Command.of(command.machine, command.code, params)


def _net_with_program(net: Net, program: int) -> Net:
    places = tuple(
        replace(p, commands=tuple(_with_program(c, program) for c in p.commands)) for p in net.places
    )
    return replace(net, places=places)


def plan_with_program(program: int = BAD_PROGRAM) -> CellPlan:
    """The paper's cell's plan, its `process` commands sending `program`."""
    plan = plan_for_cell(load_cell(ROBOT_CELL))
    controllers = tuple(replace(c, net=_net_with_program(c.net, program)) for c in plan.controllers)
    patched = replace(plan, controllers=controllers)
    sent = [cmd for c in patched.controllers for p in c.net.places for cmd in p.commands
            if cmd.code == "process"]
    assert sent and all(cmd.param_dict["program"] == program for cmd in sent)
    return patched
