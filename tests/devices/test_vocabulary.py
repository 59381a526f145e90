"""The firmware's names are exactly the kind DBC files' value tables, and the files fit the bus."""

from __future__ import annotations

from pathlib import Path

import cantools
import pytest

from plcnet.cell import MachineKind
from plcnet.cell.load import load_cell
from plcnet.devices.vocabulary import CODES, STATUS_FLAGS, Error, State
from plcnet.fieldbus import Function, cell_database, position_codes

KINDS = Path(__file__).resolve().parents[2] / "dbc" / "kinds"
CELL = Path(__file__).resolve().parents[2] / "cells" / "robot_cell.yaml"


def _choices(kind: MachineKind, message: str, signal: str) -> set[str]:
    db = cantools.database.load_file(KINDS / f"{kind.value}.dbc", strict=True)
    choices = db.get_message_by_name(message).get_signal_by_name(signal).choices or {}
    return {str(name) for name in choices.values()}


@pytest.mark.parametrize("kind", list(MachineKind))
def test_codes_states_and_errors_match_the_kind_file(kind: MachineKind) -> None:
    assert _choices(kind, "Command", "Code") == set(CODES[kind])
    assert _choices(kind, "Status", "Code") == set(CODES[kind])
    assert _choices(kind, "Status", "State") == {s.value for s in State}
    assert _choices(kind, "Status", "Error") == {e.value for e in Error}


@pytest.mark.parametrize("kind", list(MachineKind))
def test_kind_file_layout(kind: MachineKind) -> None:
    db = cantools.database.load_file(KINDS / f"{kind.value}.dbc", strict=True)
    command = db.get_message_by_name("Command")
    status = db.get_message_by_name("Status")
    assert (command.frame_id, status.frame_id) == (Function.COMMAND.base_id, Function.STATUS.base_id)
    for message in (command, status):
        assert message.length <= 8 and not message.is_extended_frame
        crc = message.get_signal_by_name("CRC")
        counter = message.get_signal_by_name("Counter")
        assert (crc.start, crc.length, counter.length) == (0, 8, 4)
        assert message.get_signal_by_name("Seq").length == 8
    assert status.cycle_time == 50
    common = ("CRC", "Counter", "State", "Code", "Seq", "Error")
    flags = [s.name for s in status.signals if s.name not in common]
    assert flags == list(STATUS_FLAGS[kind])


def test_the_cell_database_names_the_positions_of_the_robot() -> None:
    cell = load_cell(CELL)
    db = cell_database(cell)
    target = db.get_message_by_name("R_Command").get_signal_by_name("Target")
    position = db.get_message_by_name("R_Status").get_signal_by_name("Position")
    codes = {name: code for code, name in ((int(c), str(n)) for c, n in target.choices.items())}
    assert codes == position_codes(cell)
    assert {str(n) for n in position.choices.values()} == {"none", "S11", "S12", "S31", "S32", "S41", "S42"}
