"""Shared fixtures: a python-can-remote bus for tests that span processes."""

from __future__ import annotations

import uuid
from collections.abc import Iterator

import pytest

from plcnet.testing.remote_bus import RemoteBusServer


@pytest.fixture
def remote_bus() -> Iterator[str]:
    """The `remote:ws://127.0.0.1:PORT/` spec of a fresh python-can-remote server (loopback only)."""
    with RemoteBusServer(f"test-{uuid.uuid4().hex[:8]}") as spec:
        yield spec


@pytest.fixture
def hil_cell() -> Iterator[object]:
    """`hil_cell(CELL, **options)` starts a cell (`plcnet.testing.hil.start_cell`) on a private bus;
    every cell started is closed after the test."""
    from plcnet.testing.hil import HilCell, start_cell

    started: list[HilCell] = []

    def start(cell: object, **options: object) -> HilCell:
        started.append(start_cell(cell, **options))  # type: ignore[arg-type]
        return started[-1]

    yield start
    for cell in started:
        cell.close()
