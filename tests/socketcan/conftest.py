"""Tests on the kernel's CAN stack (SocketCAN, vcan0): marked, skipped or failed by one policy.

Why: these tests need a kernel with SocketCAN, which this machine and CI's do not have; they
run inside scripts/vcan-run (a user-mode Linux guest with vcan0) or on any Linux host with
vcan0. Every test in this folder gets the `socketcan` marker. Without a usable vcan0 they are
skipped with the reason, except when PLCNET_REQUIRE_SOCKETCAN=1 (CI sets it for the run inside
the guest): then a missing vcan0 is a failure, so they can never be skipped silently there.
"""

from __future__ import annotations

import os
import shutil
import socket
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import NoReturn

import can
import pytest

CHANNEL = "vcan0"
HERE = Path(__file__).resolve().parent
REQUIRE_ENV = "PLCNET_REQUIRE_SOCKETCAN"
IFF_UP = 0x1
_problem_key = pytest.StashKey[str]()


def socketcan_problem(channel: str = CHANNEL) -> str:
    """Why SocketCAN on `channel` cannot be used here, or "" when it can."""
    if not hasattr(socket, "AF_CAN"):
        return "this Python has no socket.AF_CAN"
    iface = Path("/sys/class/net") / channel
    if not iface.exists():
        return (
            f"no {channel} interface (create it with `ip link add dev {channel} type vcan`, "
            f"or run the tests under scripts/vcan-run)"
        )
    if not int((iface / "flags").read_text(), 16) & IFF_UP:
        return f"{channel} is down (`ip link set up {channel}`)"
    try:
        with socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW) as raw:
            raw.bind((channel,))
    except OSError as exc:
        return f"cannot open a CAN_RAW socket on {channel}: {exc}"
    return ""


def socketcan_required() -> bool:
    return os.environ.get(REQUIRE_ENV) == "1"


def unavailable(reason: str) -> NoReturn:
    """Skip, or fail when CI requires SocketCAN: the one place the policy lives."""
    if socketcan_required():
        pytest.fail(f"{REQUIRE_ENV}=1 but {reason}", pytrace=False)
    pytest.skip(reason)


@pytest.hookimpl(tryfirst=True)
def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Mark every test in this folder, before `-m` selects on markers."""
    for item in items:
        if item.path.is_relative_to(HERE):
            item.add_marker(pytest.mark.socketcan)


def pytest_runtest_setup(item: pytest.Item) -> None:
    if item.get_closest_marker("socketcan") is None:
        return
    stash = item.config.stash
    if _problem_key not in stash:
        stash[_problem_key] = socketcan_problem()
    if stash[_problem_key]:
        unavailable(f"no SocketCAN: {stash[_problem_key]}")


@pytest.fixture
def vcan_channel() -> str:
    """The SocketCAN interface the tests use."""
    return CHANNEL


@pytest.fixture
def socketcan_bus(vcan_channel: str) -> Iterator[Callable[..., can.BusABC]]:
    """Open python-can socketcan buses on vcan0 (each its own kernel socket); all shut at teardown."""
    buses: list[can.BusABC] = []

    def open_bus(**kwargs) -> can.BusABC:
        bus = can.Bus(interface="socketcan", channel=vcan_channel, **kwargs)
        buses.append(bus)
        return bus

    yield open_bus
    for bus in buses:
        bus.shutdown()


@pytest.fixture
def can_utils() -> Callable[[str], str]:
    """Path of a can-utils program (candump, cansend, canplayer...), by the same skip/fail policy."""

    def tool(name: str) -> str:
        path = shutil.which(name)
        if path is None:
            unavailable(f"{name} not found on PATH (can-utils; scripts/vcan-run provides it)")
        return path

    return tool
