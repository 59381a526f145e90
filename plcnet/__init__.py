"""plcnet: a hierarchical, distributed Petri-net PLC for multi-robot cells on CAN.

`plcnet.__version__` is read from the installed package's metadata when first asked for (reading
it costs more than starting a small command should).
"""

from __future__ import annotations

from functools import cache


@cache
def _installed_version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("plcnet")
    except PackageNotFoundError:  # running from a source tree that was never installed
        return "0.0.0+source"


def __getattr__(name: str) -> str:
    if name == "__version__":
        return _installed_version()
    raise AttributeError(f"module 'plcnet' has no attribute {name!r}")
