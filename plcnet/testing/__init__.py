"""Helpers for tests of plcnet and of users' cells: a python-can-remote bus shared across processes,
and generated cell files (`plcnet.testing.cells`; `plcnet.testing.cellcheck.try_cell` checks, runs
and judges one).

The generator's names are looked up on first use, so `python -m plcnet.testing.cells` does not
find its own module imported already.
"""

from importlib import import_module
from typing import Any

from plcnet.testing.remote_bus import RemoteBusServer, free_loopback_port

_LAZY = {name: "plcnet.testing.cells" for name in ("CellShape", "GeneratedCell", "Limits", "generate_cell",
                                                   "write_cell")}

__all__ = ["RemoteBusServer", "free_loopback_port", *_LAZY]


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        return getattr(import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'plcnet.testing' has no attribute {name!r}")
