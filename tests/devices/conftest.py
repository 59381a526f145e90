"""Fixtures of the device tests: rigs of emulated machines with a driver (see devicerig)."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from typing import Any

import pytest
from devicerig import CELL_FILE, Rig

from plcnet.cell import Cell
from plcnet.cell.load import load_cell


@pytest.fixture
def cell() -> Cell:
    return load_cell(CELL_FILE)


@pytest.fixture
def rig_factory() -> Iterator[Callable[..., Rig]]:
    rigs: list[Rig] = []

    def make(cell: Cell | None = None, **options: Any) -> Rig:
        rig = Rig(cell or load_cell(CELL_FILE), **options)
        rigs.append(rig)
        return rig

    yield make
    for rig in rigs:
        rig.close()


@pytest.fixture
def rig(rig_factory: Callable[..., Rig]) -> Rig:
    return rig_factory()
