"""The cell file: machines, workplaces, robot positions, the task, arbitration, faults; and the
names of the controllers that take part in running it (`participants`: `SYSTEM`, `Via`).

It sits beside `plcnet.net` at the bottom of the layers: design, control, devices and fieldbus all
read the same `Cell`, and it imports nothing above it.
"""

from plcnet.cell.library import library_folder
from plcnet.cell.load import is_cell_file, load_cell, parse_cell
from plcnet.cell.model import (
    BusTiming,
    Cell,
    Machine,
    MachineKind,
    Operation,
    ResourcePolarity,
    ResourceRule,
    SystemNode,
    Workplace,
)
from plcnet.cell.participants import SYSTEM, Via

__all__ = [
    "SYSTEM",
    "BusTiming",
    "Cell",
    "Machine",
    "MachineKind",
    "Operation",
    "ResourcePolarity",
    "ResourceRule",
    "SystemNode",
    "Via",
    "Workplace",
    "is_cell_file",
    "library_folder",
    "load_cell",
    "parse_cell",
]
