"""Helpers for tests of plcnet and of users' cells: a python-can-remote bus shared across processes,
and generated cell files (`plcnet.testing.cells`; `plcnet.testing.cellcheck.try_cell` checks, runs
and judges one).
"""

from plcnet.testing.cells import CellShape, GeneratedCell, Limits, generate_cell, write_cell
from plcnet.testing.remote_bus import RemoteBusServer, free_loopback_port

__all__ = [
    "CellShape", "GeneratedCell", "Limits", "RemoteBusServer", "free_loopback_port", "generate_cell",
    "write_cell",
]
