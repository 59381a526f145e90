"""Opening python-can buses from an "INTERFACE:CHANNEL" spec, or from python-can's configuration.

Every failure to open is one InputError line naming the spec, never a traceback: the spec usually
comes from `--bus` on the command line.
"""

from __future__ import annotations

import socket
from collections import deque
from dataclasses import dataclass
from typing import Any

import can
from can.util import load_environment_config, load_file_config

from plcnet.errors import InputError

MONITOR_QUEUE_BYTES = 4 << 20  # a SocketCAN monitor's receive queue: about a second of a saturated bus
SO_RCVBUFFORCE = getattr(socket, "SO_RCVBUFFORCE", 33)

# The python-can interfaces that take the CAN FD data phase's bit rate, and the keyword each takes
# it as (python-can 4.6). SocketCAN's bit rates are the kernel's (`ip link set can0 type can
# bitrate 500000 dbitrate 2000000 fd on`); `virtual` and `remote` have none.
DATA_BITRATE_KEYWORDS = {
    "etas": "data_bitrate", "ixxat": "data_bitrate", "kvaser": "data_bitrate", "neovi": "data_bitrate",
    "vector": "data_bitrate", "nixnet": "fd_bitrate", "plcnet-sim": "data_bitrate",
}

DEFAULT_INTERFACE = "virtual"
DEFAULT_CHANNEL = "plcnet"
DEFAULT_SPEC = f"{DEFAULT_INTERFACE}:{DEFAULT_CHANNEL}"


@dataclass(frozen=True)
class BusSpec:
    """A parsed bus spec; `channel` None lets the interface choose (virtual: `plcnet`)."""

    interface: str
    channel: str | None

    def __str__(self) -> str:
        return self.interface if self.channel is None else f"{self.interface}:{self.channel}"


def parse_bus_spec(spec: str) -> BusSpec:
    """Split "INTERFACE:CHANNEL" at the first ':' (so `remote:ws://host:port/` keeps its URL)."""
    text = spec.strip()
    interface, sep, channel = text.partition(":")
    interface = interface.strip()
    if not interface:
        raise InputError(f"--bus {spec}: expected INTERFACE:CHANNEL, e.g. {DEFAULT_SPEC}")
    if interface not in can.VALID_INTERFACES:
        known = ", ".join(sorted(can.VALID_INTERFACES))
        raise InputError(f"--bus {spec}: unknown interface {interface!r} (known: {known})")
    channel = channel.strip()
    return BusSpec(interface, channel if sep and channel else None)


def _configured_interface() -> Any:
    """The interface python-can's own configuration names (environment, config files), if any."""
    for source in (can.rc, load_environment_config(), load_file_config()):
        value = source.get("interface") or source.get("bustype")
        if value:
            return value
    return None


def resolve_bus_spec(spec: str | None) -> tuple[BusSpec, dict[str, Any]]:
    """The spec to open and extra configuration: explicit, python-can's configuration, or the default."""
    if spec is not None:
        return parse_bus_spec(spec), {}
    if _configured_interface() is None:
        return BusSpec(DEFAULT_INTERFACE, DEFAULT_CHANNEL), {}
    try:
        config = dict(can.util.load_config())
    except Exception as exc:  # python-can raises its own and plain errors for bad config
        raise InputError(f"python-can configuration: {_one_line(exc)}") from exc
    interface = config.pop("interface")
    channel = config.pop("channel", None)
    return BusSpec(str(interface), None if channel is None else str(channel)), config


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split()) or type(exc).__name__


IN_PROCESS_INTERFACES = frozenset({"virtual", "plcnet-sim"})  # no other process reaches these


def shared_with_other_processes(spec: str | None) -> bool:
    """Whether another process or a device may put frames on this bus: every interface but
    python-can's in-process `virtual` and plcnet's simulated wire (a spec that does not parse:
    assumed shared)."""
    try:
        interface = resolve_bus_spec(spec)[0].interface
    except InputError:
        return True
    return interface not in IN_PROCESS_INTERFACES


def open_bus(spec: str | None = None, **kwargs: Any) -> can.BusABC:
    """A python-can bus; close it (`with open_bus(...) as bus:`) or it warns and leaks.

    `spec` is "INTERFACE:CHANNEL" (`virtual:plcnet`, `socketcan:vcan0`,
    `remote:ws://127.0.0.1:PORT/`, any python-can interface); None uses python-can's configuration
    (config files, CAN_INTERFACE/CAN_CHANNEL) and falls back to `virtual:plcnet`. Keyword
    arguments go to `can.Bus` and win over the configuration.
    """
    parsed, config = resolve_bus_spec(spec)
    channel = parsed.channel
    if channel is None and parsed.interface == DEFAULT_INTERFACE:
        channel = DEFAULT_CHANNEL
    options = {**config, **kwargs}
    if parsed.interface == "socketcan":
        # FD sockets: a secured cell's frames are CAN FD (plcnet.fieldbus.secoc); classic frames
        # pass through them as before.
        options.setdefault("fd", True)
    label = spec if spec is not None else str(BusSpec(parsed.interface, channel))
    try:
        return can.Bus(interface=parsed.interface, channel=channel, **options)
    except Exception as exc:  # an interface can fail in any way (OSError, CanError, ImportError...)
        raise InputError(f"--bus {label}: cannot open: {_one_line(exc)}") from exc


def fd_options(spec: str | None, data_bitrate: int | None) -> dict[str, Any]:
    """The `open_bus` keywords for a cell whose CAN FD frames switch to `data_bitrate` (the cell
    file's `bus: {data_bitrate: N}`), where the spec's interface takes it; {} otherwise."""
    if data_bitrate is None:
        return {}
    keyword = DATA_BITRATE_KEYWORDS.get(resolve_bus_spec(spec)[0].interface)
    if keyword is None:
        return {}
    return {"fd": True, keyword: data_bitrate}


def open_monitor(spec: str | None = None, **kwargs: Any) -> can.BusABC:
    """A bus on the same channel that only listens: it receives every frame the other nodes send.

    On `virtual` every bus object of a channel gets each frame another one sends; on `remote` every
    client of the server does; on SocketCAN every socket does (loopback is on by default). The
    caller must not send on it, so a recorder never adds traffic.

    A SocketCAN monitor's receive queue is made room for `MONITOR_QUEUE_BYTES`: the kernel drops
    what a full queue cannot take, and a recorder whose thread waits on a busy host must not lose
    frames the nodes read (the default holds a few hundred).
    """
    bus = open_bus(spec, **kwargs)
    sock = getattr(bus, "socket", None)
    if isinstance(sock, socket.socket):
        for option in (SO_RCVBUFFORCE, socket.SO_RCVBUF):  # FORCE: past rmem_max, with CAP_NET_ADMIN
            try:
                sock.setsockopt(socket.SOL_SOCKET, option, MONITOR_QUEUE_BYTES)
                break
            except OSError:
                continue
    return bus


def send_with_timeout(bus: can.BusABC, msg: can.Message, timeout: float) -> str | None:
    """Send without ever blocking forever; the error's one-line text when the frame did not go."""
    try:
        bus.send(msg, timeout=timeout)
    except (can.CanError, OSError, ValueError) as exc:
        return _one_line(exc)
    return None


def take_queued(queue: deque[Any], limit: int | None = None) -> list[Any]:
    """The first `limit` items of a receive queue (None: all), taken off it: the `drain` of a bus
    that hands a port what it received at once (`BusPort.receive`)."""
    if limit is None or limit >= len(queue):
        items = list(queue)
        queue.clear()
        return items
    return [queue.popleft() for _ in range(limit)]
