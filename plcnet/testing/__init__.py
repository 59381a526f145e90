"""Testing cells, plcnet's and users' own: the cell under test with emulated machines, its bus
monitor, controller-side frame faults and the oracles (`plcnet.testing.hil` has them all; the
pytest plugin `plcnet.testing.plugin` gives the `hil_cell` and `remote_bus` fixtures), a
python-can-remote bus shared across processes, and generated cell files
(`plcnet.testing.cells`; `plcnet.testing.cellcheck.try_cell` checks, runs and judges one).
How to test your own cell: docs/testing.md.

The names below but the remote bus are looked up on first use: pytest loads the plugin (and so
this package) in every project that installs plcnet, and `python -m plcnet.testing.cells` must
not find its own module imported already.
"""

from importlib import import_module
from typing import Any

from plcnet.testing.remote_bus import RemoteBusServer, free_loopback_port

_LAZY = {
    **{name: "plcnet.testing.cells" for name in ("CellShape", "GeneratedCell", "Limits", "generate_cell",
                                                 "write_cell")},
    **{name: "plcnet.testing.hil" for name in (
        "BusMonitor", "FaultyBus", "HilCell", "expected_route", "firing_sequence_problem",
        "global_firing_problems", "inject_port_faults", "path_problems", "private_bus", "recorded_log",
        "route_problems", "start_cell", "workpiece_paths")},
}

__all__ = ["RemoteBusServer", "free_loopback_port", *_LAZY]


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        return getattr(import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'plcnet.testing' has no attribute {name!r}")
