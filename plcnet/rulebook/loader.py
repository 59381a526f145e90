"""The one loader: a cell file becomes a checked `Design`, or one line naming the broken rule."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from cantools.database.can import Database

from plcnet.cell import library_folder, load_cell
from plcnet.cell.model import Cell
from plcnet.design import Design, refine
from plcnet.design.library import Library
from plcnet.rulebook.bus_rules import check_bus_rules
from plcnet.rulebook.cell_rules import check_cell_rules
from plcnet.rulebook.library_rules import check_library_rules


@dataclass(frozen=True)
class LoadedCell:
    """A cell that passed every rule: its design and its bus."""

    design: Design
    database: Database

    @property
    def cell(self) -> Cell:
        return self.design.cell


def load(path: str | Path, library: str | Path | None = None) -> LoadedCell:
    """Read, check and design a cell file (what check, design, run, emulate and dbc all do).

    `InputError` (exit 2) for a broken rule, `RefinementError` (exit 1) when a refinement step
    breaks safeness or liveness.
    """
    return checked(load_cell(path), library)


def checked(cell: Cell, library: str | Path | None = None) -> LoadedCell:
    """The rules on a cell already read (a cell built in code goes through the same rules)."""
    check_cell_rules(cell)
    folder = Path(library) if library else library_folder(cell)
    check_library_rules(cell, Library(folder))
    design = refine(cell, folder)
    return LoadedCell(design, check_bus_rules(design))
