"""Design by refinement (paper §3–§4): a cell file becomes the task net, the conceptual net, the
detailed net (library subnets substituted down to the machines' commands), one local net per
active component and the coordinator table of global transitions.

    design = refine(load_cell("cells/robot_cell.yaml"))
    design.conceptual            # Net, Table 1
    design.local["R"]            # Net of the robot's controller
    design.globals[1].participants  # ("system", "CV1", "R", "MC")
"""

from plcnet.cell import SYSTEM
from plcnet.design.checks import LevelCheck, check_design
from plcnet.design.coordinator import COORDINATOR, DIRECT, GlobalTransition
from plcnet.design.refine import Design, RefinementError, Step, Substitution, refine

__all__ = [
    "COORDINATOR",
    "DIRECT",
    "SYSTEM",
    "Design",
    "GlobalTransition",
    "LevelCheck",
    "RefinementError",
    "Step",
    "Substitution",
    "check_design",
    "refine",
]
