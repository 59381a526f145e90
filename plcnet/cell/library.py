"""Where a cell's subtask nets are: the folder its `library` names, else one beside it, else the
library shipped with plcnet.

A cell written anywhere can use the standard subtasks (carry_in, transfer, process...) without a
copy of them, as a PLC project uses its vendor's standard function blocks: a `library` folder
beside the cell file takes their place (whole, not net by net, so one cell never mixes two
versions of a library), and a cell that names its library (`library: DIR`, relative to the cell
file) uses that one and no other.
"""

from __future__ import annotations

from pathlib import Path

from plcnet.cell.model import Cell
from plcnet.cell.shipped import shipped_folder

BESIDE = "library"  # the folder a cell that names none uses, when it has one beside it


def library_folder(cell: Cell) -> Path:
    """The folder of `cell`'s subtask nets (see the module docstring)."""
    base = Path(cell.file).parent if cell.file else Path()
    if cell.library is not None:
        return base / cell.library
    beside = base / BESIDE
    return beside if beside.is_dir() else shipped_folder("cells/library")
