"""A cell written anywhere finds its subtask nets: its named library, else one beside it, else
the shipped one; a recording of it carries the library it used.

Why: an engineer writes a cell in a folder of their own with the standard subtasks (carry_in,
transfer, process...) and no copy of them; that must check, run and replay as the shipped cells do.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from plcnet.cell import library_folder, load_cell
from plcnet.cell.shipped import shipped_folder
from plcnet.cli import main
from plcnet.trace.reader import TraceReader

ROOT = Path(__file__).resolve().parents[2]
PAPER_CELL = ROOT / "cells" / "robot_cell.yaml"


def own_cell(folder: Path, extra: str = "") -> Path:
    """The paper's cell in a folder of its own, with no library beside it."""
    path = folder / "cell.yaml"
    path.write_text(PAPER_CELL.read_text(encoding="utf-8") + extra, encoding="utf-8")
    return path


def test_a_cell_with_no_library_uses_the_shipped_one_and_its_recording_carries_it(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = own_cell(tmp_path)
    assert library_folder(load_cell(path)) == shipped_folder("cells/library")
    assert main(["check", str(path)]) == 0
    record = tmp_path / "run.mcap"
    assert main(["run", str(path), "--clock", "sim", "--workpieces", "1", "--quiet",
                 "--record", str(record)]) == 0
    names = {item.name for item in TraceReader(record).attachments()}  # from the cell's parent
    folder = tmp_path.name
    shipped = {f"{folder}/library/{p.name}" for p in shipped_folder("cells/library").glob("*.yaml")}
    assert f"{folder}/cell.yaml" in names and shipped and shipped <= names  # where it looks first
    capsys.readouterr()
    assert main(["replay", "--verify", str(record)]) == 0


def test_a_library_beside_the_cell_takes_the_shipped_ones_place_whole(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = own_cell(tmp_path)
    beside = tmp_path / "library"
    shutil.copytree(shipped_folder("cells/library"), beside)
    (beside / "carry_in.yaml").unlink()  # not taken from the shipped library instead
    assert library_folder(load_cell(path)) == beside
    assert main(["check", str(path)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and str(beside / "carry_in.yaml") in err, err


def test_a_library_the_cell_names_is_the_only_one_it_uses(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = own_cell(tmp_path, "\nlibrary: nets\n")
    assert library_folder(load_cell(path)) == tmp_path / "nets"
    assert main(["check", str(path)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "nets/" in err and str(path) in err, err
