"""The cell file: machines, workplaces, robot positions, the task, arbitration, faults.

It sits beside `plcnet.net` at the bottom of the layers: design, control, devices and fieldbus all
read the same `Cell`, and it imports nothing above it.
"""

from plcnet.cell.load import is_cell_file, load_cell, parse_cell
from plcnet.cell.model import (
    Cell,
    Machine,
    MachineKind,
    Operation,
    ResourcePolarity,
    ResourceRule,
    SystemNode,
    Workplace,
)

__all__ = [
    "Cell",
    "Machine",
    "MachineKind",
    "Operation",
    "ResourcePolarity",
    "ResourceRule",
    "SystemNode",
    "Workplace",
    "is_cell_file",
    "load_cell",
    "parse_cell",
]
