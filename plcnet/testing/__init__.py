"""Helpers for tests of plcnet and of users' cells: a python-can-remote bus shared across processes."""

from plcnet.testing.remote_bus import RemoteBusServer, free_loopback_port

__all__ = ["RemoteBusServer", "free_loopback_port"]
