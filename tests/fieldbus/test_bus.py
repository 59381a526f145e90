"""Opening buses from specs and python-can configuration; BusPort sending, polling and monitoring."""

from __future__ import annotations

import can
import pytest
from cantools.database.can import Database

from plcnet.errors import InputError
from plcnet.fieldbus import (
    BusPort,
    BusSpec,
    Endpoint,
    Frame,
    open_bus,
    open_monitor,
    parse_bus_spec,
    resolve_bus_spec,
)


@pytest.fixture
def no_can_config(monkeypatch, tmp_path):
    """No python-can configuration from this machine: no env vars, no config files, no can.rc."""
    for name in ("CAN_INTERFACE", "CAN_CHANNEL", "CAN_BITRATE", "CAN_CONFIG"):
        monkeypatch.delenv(name, raising=False)
    monkeypatch.setenv("HOME", str(tmp_path))
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(can, "rc", {})
    monkeypatch.setattr("can.util.CONFIG_FILES", ["~/.canrc"])  # under the empty HOME above


@pytest.mark.parametrize(
    ("spec", "expected"),
    [
        ("virtual:plcnet", BusSpec("virtual", "plcnet")),
        ("socketcan:vcan0", BusSpec("socketcan", "vcan0")),
        ("remote:ws://127.0.0.1:54701/", BusSpec("remote", "ws://127.0.0.1:54701/")),
        ("virtual", BusSpec("virtual", None)),
        (" virtual : cell ", BusSpec("virtual", "cell")),
    ],
)
def test_specs_split_at_the_first_colon(spec, expected):
    assert parse_bus_spec(spec) == expected


@pytest.mark.parametrize(
    ("spec", "message"),
    [
        ("nosuchbus:x", "--bus nosuchbus:x: unknown interface 'nosuchbus'"),
        (":vcan0", "--bus :vcan0: expected INTERFACE:CHANNEL"),
        ("socketcan:vcan0", "--bus socketcan:vcan0: cannot open:"),
        ("remote:ws://127.0.0.1:1/", "--bus remote:ws://127.0.0.1:1/: cannot open:"),
    ],
)
def test_bad_specs_and_buses_that_cannot_open_are_one_line_errors(spec, message):
    with pytest.raises(InputError) as caught:
        open_bus(spec)
    text = str(caught.value)
    assert text.startswith(message) and "\n" not in text


def test_default_is_the_virtual_plcnet_channel(no_can_config):
    assert resolve_bus_spec(None) == (BusSpec("virtual", "plcnet"), {})
    with open_bus() as bus, open_bus("virtual:plcnet") as other:
        assert "plcnet" in bus.channel_info
        other.send(can.Message(arbitration_id=0x10, data=b"\x01", is_extended_id=False))
        assert bus.recv(1).data == b"\x01"


def test_environment_configuration_is_used_when_no_spec_is_given(no_can_config, monkeypatch):
    monkeypatch.setenv("CAN_INTERFACE", "virtual")
    monkeypatch.setenv("CAN_CHANNEL", "from_env")
    spec, _ = resolve_bus_spec(None)
    assert spec == BusSpec("virtual", "from_env")
    with open_bus() as bus, open_bus("virtual:from_env") as other:
        other.send(can.Message(arbitration_id=0x11, is_extended_id=False))
        assert bus.recv(1).arbitration_id == 0x11
    monkeypatch.setenv("CAN_INTERFACE", "socketcan")
    monkeypatch.setenv("CAN_CHANNEL", "vcan0")
    with pytest.raises(InputError, match=r"^--bus socketcan:vcan0: cannot open"):
        open_bus()
    monkeypatch.setenv("CAN_INTERFACE", "bogus")
    with pytest.raises(InputError, match="python-can configuration"):
        open_bus()


def test_config_file_is_used_when_no_spec_is_given(no_can_config, tmp_path, monkeypatch):
    (tmp_path / ".canrc").write_text("[default]\ninterface = virtual\nchannel = from_file\n")
    assert resolve_bus_spec(None)[0] == BusSpec("virtual", "from_file")
    monkeypatch.setenv("CAN_CHANNEL", "env_wins")
    assert resolve_bus_spec(None)[0] == BusSpec("virtual", "env_wins")


def test_port_sends_polls_without_blocking_and_monitor_sees_all(robot_db: Database):
    with (
        BusPort.open(robot_db, "R", "virtual:port_test") as robot,
        BusPort.open(robot_db, "SYS", "virtual:port_test") as system,
        open_monitor("virtual:port_test") as monitor,
    ):
        assert system.poll() == []  # nothing yet, and no waiting
        robot.send("R_Report", {"GlobalId": 2, "State": "enabled", "Part": 2})
        system.send("SYS_Fire", {"GlobalId": 2})
        robot.bus.send(can.Message(arbitration_id=0x7FF, is_extended_id=False), timeout=1)
        frames = system.poll()
        assert [f.name for f in frames] == ["R_Report"]
        assert frames[0].signals["State"] == "enabled" and frames[0].timestamp > 0
        assert frames[0].message.arbitration_id == 0x203
        assert system.endpoint.rejected == {"unknown_id": 1}
        assert [f.name for f in robot.poll()] == ["SYS_Fire"]
        seen = []
        while (msg := monitor.recv(0)) is not None:
            seen.append(msg.arbitration_id)
        assert seen == [0x203, 0x081, 0x7FF]
        assert robot.sent == 1 and system.sent == 1


def test_a_full_queue_counts_a_failed_send_instead_of_hanging(robot_db: Database):
    endpoint = Endpoint(robot_db, "SYS")
    with (
        open_bus("virtual:full_test", rx_queue_size=1) as sink,
        BusPort(open_bus("virtual:full_test"), endpoint, send_timeout=0.01) as port,
    ):
        assert port.send("SYS_Heartbeat", {"State": "run"}) is not None
        assert port.send("SYS_Heartbeat", {"State": "run"}) is None  # sink's queue is full
        assert port.failed_sends == {"SYS_Heartbeat": 1} and port.last_send_error
        assert isinstance(Endpoint(robot_db).decode(sink.recv(0)), Frame)
        assert port.send("SYS_Heartbeat", {"State": "run"}) is not None


class _KernelFiltered(can.BusABC):
    """A bus that filters before its queue (as SocketCAN's kernel does) from the moment the filter
    is set: what it queued before stays queued."""

    def __init__(self) -> None:
        super().__init__(channel="kernel")
        self.queue: list[can.Message] = []

    def _apply_filters(self, filters: object) -> None:
        self._is_filtered = True

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        return (self.queue.pop(0) if self.queue else None), True

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        pass


def test_a_frame_queued_before_the_kernel_filter_is_not_read(robot_db: Database) -> None:
    """A slow start: the socket queued frames before `accept_only` set its filter. The node reads
    only its own identifiers even so, as its replay (which filters the recorded inputs) will."""
    sender = Endpoint(robot_db)
    wanted = sender.encode("R_Status", {})
    other = sender.encode("MC_Status", {})
    bus = _KernelFiltered()
    bus.queue += [other, wanted, other]
    port = BusPort(bus, Endpoint(robot_db, "R"))
    port.accept_only([wanted.arbitration_id])
    received = port.receive()
    port.close()
    assert [item.message.arbitration_id for item in received] == [wanted.arbitration_id]
