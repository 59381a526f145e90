"""Busy resource places at work: a robot whose busy place guards three runs of operations, and a
cell where every machine's place means "busy"; both pass `plcnet check` and run."""

from __future__ import annotations

from pathlib import Path

from runtime_cells import ROOT

from plcnet.cli import main
from plcnet.testing.hil import HilCell, global_firing_problems, route_problems

CELLS = ROOT / "tests" / "data" / "cells"


def all_busy(folder: Path) -> Path:
    """The paper's cell with every resource place meaning busy (the conveyors' and MC's too)."""
    text = (ROOT / "cells" / "robot_cell.yaml").read_text(encoding="utf-8")
    for machine in ("conveyor", "machining_center"):
        text = text.replace(f"    kind: {machine}\n", f"    kind: {machine}\n    resource: busy\n")
    text = text.replace("\nmachines:", f"\nlibrary: {ROOT / 'cells' / 'library'}\nmachines:", 1)
    path = folder / "all_busy.yaml"
    path.write_text(text, encoding="utf-8")
    return path


def runs_clean(cell: HilCell, workpieces: int) -> None:
    assert cell.run_until(lambda: cell.holding() or cell.run.workpieces_out >= workpieces, timeout=300.0)
    assert cell.settle()
    assert cell.faults() == [] and cell.holds() == []
    assert route_problems(cell.plant) == []
    assert global_firing_problems(cell.log, cell.plan, within=0.0) == []


def test_one_busy_robot_between_two_machining_centers_passes_check_and_runs(hil_cell, capsys) -> None:
    path = CELLS / "two_mc_busy.yaml"
    assert main(["check", str(path)]) == 0
    assert "contacts on guard places: 9 (R busy)" in capsys.readouterr().out
    runs_clean(hil_cell(path), 5)


def test_every_place_busy_passes_check_and_runs(hil_cell, tmp_path: Path, capsys) -> None:
    path = all_busy(tmp_path)
    assert main(["check", str(path)]) == 0
    out = capsys.readouterr().out
    assert "6 (CV1 busy)" in out and "8 (MC busy)" in out
    runs_clean(hil_cell(path), 5)
