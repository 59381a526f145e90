"""plcnet's pytest plugin: the fixtures for testing a cell, in any project that installs plcnet.

Registered with the `pytest11` entry point (pyproject.toml), so pytest loads it by itself:
`def test_my_cell(hil_cell): cell = hil_cell("my_cell.yaml"); ...` needs no conftest.py. It
imports the runtime only when a fixture is used, so pytest starts as fast without it.
Leave it out with `pytest -p no:plcnet`. How to use it: docs/testing.md.
"""

from __future__ import annotations

import uuid
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any

import pytest

if TYPE_CHECKING:
    from plcnet.cell.model import Cell
    from plcnet.control.plan import CellPlan
    from plcnet.testing.hilcell import HilCell


@pytest.fixture
def hil_cell() -> Iterator[Callable[..., HilCell]]:
    """`hil_cell(CELL, **options)` starts a cell (`plcnet.testing.start_cell`: a cell file, a
    `Cell` or a plan; by default on a private virtual bus and the simulated clock); every cell
    started is closed after the test."""
    from plcnet.testing.hilcell import start_cell

    started: list[HilCell] = []

    def start(cell: str | Path | Cell | CellPlan, **options: Any) -> HilCell:
        started.append(start_cell(cell, **options))
        return started[-1]

    yield start
    for cell in started:
        cell.close()


@pytest.fixture
def remote_bus() -> Iterator[str]:
    """The `remote:ws://127.0.0.1:PORT/` spec of a fresh python-can-remote server (loopback only),
    for a cell spread over several processes; needs python-can-remote installed."""
    from plcnet.testing.remote_bus import RemoteBusServer

    with RemoteBusServer(f"test-{uuid.uuid4().hex[:8]}") as spec:
        yield spec
