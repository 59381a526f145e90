"""Shared fixtures: the two shipped cells refined once per test session (refining is pure)."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from plcnet.cell import load_cell
from plcnet.design import Design, refine

ROOT = Path(__file__).resolve().parents[2]
PAPER_CELL = ROOT / "cells" / "robot_cell.yaml"
TWO_ROBOT_CELL = ROOT / "cells" / "two_robot_cell.yaml"
LIBRARY = ROOT / "cells" / "library"


@pytest.fixture(scope="session")
def paper() -> Design:
    return refine(load_cell(PAPER_CELL))


@pytest.fixture(scope="session")
def two_robots() -> Design:
    return refine(load_cell(TWO_ROBOT_CELL))


@pytest.fixture
def cell_dir(tmp_path: Path) -> Path:
    """A folder with a copy of the library, for cells and library nets a test may change."""
    shutil.copytree(LIBRARY, tmp_path / "library")
    return tmp_path
