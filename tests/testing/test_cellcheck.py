"""The harness: a cell that runs clean, one refused, one failing, each judged as such."""

from __future__ import annotations

import shutil
from pathlib import Path

from plcnet.cell import load_cell
from plcnet.testing.cellcheck import FAILED, RAN, REFUSED, expected_route, reason_class, try_cell
from plcnet.testing.cells import generate_cell, write_cell

CELLS = Path(__file__).resolve().parents[2] / "cells"


def copy_of(name: str, folder: Path, change: tuple[str, str] | None = None) -> Path:
    """A cell of cells/ in `folder` (its library found where it is), optionally with one edit."""
    text = (CELLS / f"{name}.yaml").read_text(encoding="utf-8")
    if change is not None:
        assert change[0] in text
        text = text.replace(*change)
    path = folder / f"{name}.yaml"
    path.write_text(text + f"\nlibrary: {(CELLS / 'library').as_posix()}\n", encoding="utf-8")
    return path


def test_the_paper_cell_runs_clean(tmp_path: Path) -> None:
    outcome = try_cell(CELLS / "robot_cell.yaml", workpieces=5, record=tmp_path / "run.mcap")
    assert (outcome.verdict, outcome.detail) == (RAN, "")
    assert outcome.workpieces == 5 and outcome.states and outcome.machines == 4
    assert outcome.counts is not None
    assert min(outcome.counts.rounds[f"G{k}"] for k in range(1, 10)) >= 4
    assert outcome.counts.fires >= sum(outcome.counts.rounds[f"G{k}"] for k in range(1, 8))


def test_the_routes_of_the_shipped_cells() -> None:
    assert expected_route(load_cell(CELLS / "robot_cell.yaml")) == ("S12", "R", "S32", "R", "S41", "out")
    assert expected_route(load_cell(CELLS / "two_robot_cell.yaml")) == (
        "S12", "R1", "S32", "R1", "R2", "S41", "out")


def test_a_cell_the_rule_book_refuses_is_refused_with_its_line(tmp_path: Path) -> None:
    path = copy_of("robot_cell", tmp_path, ("home: S11", "home: S12"))  # a home inside a workplace
    outcome = try_cell(path)
    assert outcome.verdict == REFUSED and outcome.stage == "design"
    assert str(path) in outcome.detail and "S12" in outcome.detail
    assert "Traceback" not in outcome.detail


def test_a_cell_whose_library_deadlocks_is_refused(tmp_path: Path) -> None:
    library = tmp_path / "library"
    shutil.copytree(CELLS / "library", library)
    transfer = library / "transfer.yaml"
    text = transfer.read_text(encoding="utf-8")
    picked = "in: [picking, holding, opening, ready]"
    assert picked in text
    # The source's "holding" place is never emptied: the next transfer marks it again.
    transfer.write_text(text.replace(picked, "in: [picking, opening, ready]"), encoding="utf-8")
    path = tmp_path / "cell.yaml"
    path.write_text((CELLS / "robot_cell.yaml").read_text(encoding="utf-8") + "\nlibrary: library\n",
                    encoding="utf-8")
    outcome = try_cell(path)
    assert (outcome.verdict, outcome.stage) == (REFUSED, "design")
    assert "transfer" in outcome.detail and "deadlock" in outcome.detail


def test_a_cell_that_stalls_fails_at_run(tmp_path: Path) -> None:
    path = copy_of("robot_cell", tmp_path, ("    resource: busy\n", "    resource: busy\n"
                                            "    faults: {stall: [grip]}\n"))
    outcome = try_cell(path, workpieces=2)
    assert (outcome.verdict, outcome.stage) == (FAILED, "run")
    assert "hold" in outcome.detail and "stall" in outcome.detail
    assert outcome.workpieces == 0


def test_reasons_name_kinds_not_the_cells_names(tmp_path: Path) -> None:
    cell = load_cell(write_cell(generate_cell(5), tmp_path))
    robot = next(m.name for m in cell.machines if m.kind.value == "robot")
    text = f"{robot} device silent for 0.170 s at {cell.workplaces[0].name}\nmore"
    assert reason_class(text, cell) == "ROBOT device silent for N s at WORKPLACE"
    assert reason_class("not safe after 1 2 3 10", None) == reason_class("not safe after 4 5", None)
