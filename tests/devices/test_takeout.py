"""The operator's TakeOut frame at the emulated plant: what it takes out, what it leaves alone.

Why: `plcnet home` relies on it to empty an emulated cell as an operator would; taking a part
that is clamped, or out of a machine in motion, would be a plant no operator could make, and a
part that vanished without a trace would break the plant's books.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import can
import pytest
from devicerig import PAPER_SEQUENCE, Rig

from plcnet.cell.load import load_cell
from plcnet.devices.takeout import OPERATOR
from plcnet.errors import InputError
from plcnet.fieldbus import BusPort, Endpoint, cell_database, split_id
from plcnet.fieldbus.operator_dbc import (
    NODE_SIGNAL,
    OPERATOR_FILE,
    OPERATOR_NODE,
    TAKE_OUT,
    operator_database,
)

ROOT = Path(__file__).resolve().parents[2]


class Operator:
    """The operator's side of the bus: TakeOut frames, E2E protected."""

    def __init__(self, rig: Rig) -> None:
        self.rig = rig
        self.port = BusPort(can.Bus(interface="virtual", channel=rig.channel),
                            Endpoint(operator_database(), OPERATOR_NODE))

    def take_out(self, machine: str) -> None:
        self.port.send(TAKE_OUT, {NODE_SIGNAL: self.rig.cell.machine(machine).node})
        self.rig.driver.settle(0.06)


@pytest.fixture
def rig() -> Iterator[Rig]:
    made = Rig(load_cell(ROOT / "cells" / "robot_cell.yaml"))
    yield made
    made.close()


@pytest.fixture
def operator(rig: Rig) -> Iterator[Operator]:
    made = Operator(rig)
    yield made
    made.port.close()


def _steps_until(rig: Rig, last: tuple[str, str]) -> None:
    for machine, code, params in PAPER_SEQUENCE:
        status = rig.driver.do(machine, code, **params)
        assert status["State"] == "done", (machine, code, status)
        if (machine, code) == last:
            return


def test_a_part_on_a_conveyor_is_taken_out_only_by_its_own_node(rig: Rig, operator: Operator) -> None:
    _steps_until(rig, ("CV1", "carry_in"))
    assert rig.plant.part_at("S12") is not None
    operator.take_out("CV2")
    assert rig.plant.part_at("S12") is not None
    assert rig.driver.status["CV1"]["PartPresent"] == 1
    operator.take_out("CV1")
    assert rig.plant.parts == {}
    assert rig.driver.status["CV1"]["PartPresent"] == 0
    assert [(by, time > 0) for _, by, time in rig.plant.exited] == [(OPERATOR, True)]
    assert rig.plant.retired == {} and rig.plant.check_conservation()


def test_a_clamped_part_stays_until_the_vice_opens(rig: Rig, operator: Operator) -> None:
    _steps_until(rig, ("MC", "clamp"))
    operator.take_out("MC")
    operator.take_out("R")  # the robot still holds nothing: it let go in the vice
    assert rig.plant.part_at("S32") is not None and rig.driver.status["MC"]["PartPresent"] == 1
    assert rig.driver.do("MC", "unclamp")["State"] == "done"
    operator.take_out("MC")
    assert rig.plant.parts == {} and rig.plant.check_conservation()


def test_a_part_in_a_gripper_goes_and_the_gripper_opens(rig: Rig, operator: Operator) -> None:
    _steps_until(rig, ("R", "grip"))
    assert rig.driver.status["R"]["Holding"] == 1 and rig.driver.status["R"]["GripperClosed"] == 1
    operator.take_out("R")
    status = rig.driver.status["R"]
    assert (status["Holding"], status["GripperClosed"]) == (0, 0)
    assert rig.plant.parts == {} and rig.driver.status["CV1"]["PartPresent"] == 0
    assert rig.plant.check_conservation()


def test_nothing_is_taken_from_a_machine_that_runs_a_command(rig: Rig, operator: Operator) -> None:
    _steps_until(rig, ("R", "grip"))
    seq = rig.driver.send("R", "retreat")
    rig.driver.settle(0.01)
    assert rig.emulator.firmware("R").running is not None
    operator.take_out("R")
    assert len(rig.plant.parts) == 1
    rig.driver.wait("R", seq)
    operator.take_out("R")
    assert rig.plant.parts == {}


def test_a_damaged_take_out_frame_is_counted_and_ignored(rig: Rig, operator: Operator) -> None:
    _steps_until(rig, ("CV1", "carry_in"))
    frame = operator.port.endpoint.encode(TAKE_OUT, {NODE_SIGNAL: rig.cell.machine("CV1").node})
    data = bytearray(frame.data)
    data[2] ^= 0x01  # another node id, with the CRC of the first
    node = rig.emulator.nodes["CV1"]
    before = node.endpoint.rejected["bad_crc"]
    operator.port.send_raw(can.Message(arbitration_id=frame.arbitration_id, data=bytes(data),
                                       is_extended_id=False))
    rig.driver.settle(0.06)
    assert node.endpoint.rejected["bad_crc"] == before + 1 and rig.plant.part_at("S12") is not None


@pytest.mark.parametrize("cell", sorted((ROOT / "cells").glob("*.yaml")))
def test_the_take_out_id_is_no_frame_of_any_cell(cell: Path) -> None:
    take_out = operator_database().get_message_by_name(TAKE_OUT)
    ids = {message.frame_id for message in cell_database(load_cell(cell)).messages}
    assert take_out.frame_id not in ids
    assert split_id(take_out.frame_id)[1] == 0  # node id 0: no cell's node


def test_an_operator_file_with_a_cell_frames_id_is_refused(tmp_path: Path) -> None:
    text = (ROOT / "dbc" / OPERATOR_FILE).read_text().replace("1664", "899")  # 0x383, R_Status
    (tmp_path / OPERATOR_FILE).write_text(text)
    with pytest.raises(InputError, match="may collide"):
        operator_database(tmp_path)
