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


@pytest.mark.parametrize("kind", list(MachineKind))
def test_the_library_vocabulary_is_what_the_firmware_and_its_dbc_speak(kind: MachineKind) -> None:
    """cells/library/machine_kinds.yaml, devices/vocabulary.py and dbc/kinds/ are three copies of
    one vocabulary: the commands a net may send are the firmware's codes, the signals a net may
    read are gate signals a Status of the kind gives, and every command parameter has a signal."""
    from plcnet.design.vocabulary import POSITION_SIGNAL, load_vocabulary
    from plcnet.fieldbus.signals import status_signals

    vocabulary = load_vocabulary(CELL.parent / "library").of(kind.value)
    assert {code for code, _ in vocabulary.commands} == set(CODES[kind]) - {"none", "reset"}
    for code, params in vocabulary.commands:
        command = cantools.database.load_file(KINDS / f"{kind.value}.dbc").get_message_by_name("Command")
        carried = {s.name for s in command.signals} - {"CRC", "Counter", "Code", "Seq"}
        assert {"".join(p.capitalize() for p in name.split("_")) for name, _ in params} <= carried, code
    status = {flag: 1 for flag in STATUS_FLAGS[kind]} | {"State": "done", "Code": "none", "Seq": 0}
    if "Position" in status:
        status["Position"], status["Moving"] = "P1", 0
    given = {name.split(".", 1)[1] for name in status_signals("M", status, ("P1",))}
    readable = {s for s in vocabulary.signals if s != POSITION_SIGNAL}
    assert readable <= given, readable - given
    assert (POSITION_SIGNAL in vocabulary.signals) == ("at_P1" in given)
