"""plcnet: a hierarchical, distributed Petri-net PLC for multi-robot cells on CAN."""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("plcnet")
except PackageNotFoundError:  # running from a source tree that was never installed
    __version__ = "0.0.0+source"
