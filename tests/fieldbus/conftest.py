"""Fixtures of the fieldbus tests: the paper's cell, its database, a throwaway kind folder."""

from __future__ import annotations

import shutil
from collections.abc import Callable
from pathlib import Path

import pytest
from cantools.database.can import Database

from plcnet.cell import Cell, load_cell
from plcnet.fieldbus import cell_database, default_dbc_dir

ROOT = Path(__file__).resolve().parents[2]
ROBOT_CELL = ROOT / "cells" / "robot_cell.yaml"

# A minimal firmware kind, independent of the real kind files, so the generator's own rules are
# tested even while those files change.
TOY_KIND = """VERSION ""

BU_: Controller Device

BO_ 768 Command: 3 Controller
 SG_ CRC : 0|8@1+ (1,0) [0|255] "" Device
 SG_ Counter : 8|4@1+ (1,0) [0|15] "" Device
 SG_ Target : 16|8@1+ (1,0) [0|255] "" Device

BO_ 896 Status: 4 Device
 SG_ Counter : 0|4@1+ (1,0) [0|15] "" Controller
 SG_ Busy : 4|1@1+ (1,0) [0|1] "" Controller
 SG_ CRC : 8|8@1+ (1,0) [0|255] "" Controller
 SG_ Position : 16|8@1+ (1,0) [0|255] "" Controller
 SG_ Speed : 24|8@1- (0.5,0) [-64|63.5] "m/s" Controller

BA_DEF_ BO_ "GenMsgCycleTime" INT 0 65535;
BA_DEF_DEF_ "GenMsgCycleTime" 0;
BA_ "GenMsgCycleTime" BO_ 896 20;
"""


@pytest.fixture(scope="session")
def robot_cell() -> Cell:
    return load_cell(ROBOT_CELL)


@pytest.fixture(scope="session")
def robot_db(robot_cell: Cell) -> Database:
    return cell_database(robot_cell)


@pytest.fixture
def toy_dbc_dir(tmp_path: Path) -> Callable[..., Path]:
    """Makes a dbc folder with the real coordination templates and one kind text for every kind."""

    def make(kind_text: str = TOY_KIND, coordination: str | None = None) -> Path:
        folder = tmp_path / "dbc"
        (folder / "kinds").mkdir(parents=True, exist_ok=True)
        if coordination is None:
            shutil.copy(default_dbc_dir() / "coordination.dbc", folder / "coordination.dbc")
        else:
            (folder / "coordination.dbc").write_text(coordination)
        for kind in ("conveyor", "robot", "machining_center"):
            (folder / "kinds" / f"{kind}.dbc").write_text(kind_text)
        return folder

    return make


@pytest.fixture
def toy_kind() -> str:
    return TOY_KIND
