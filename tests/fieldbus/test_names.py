"""The wire contract's names: message names from (owner, function) and back, nodes, value tables."""

from __future__ import annotations

from enum import StrEnum

import pytest
from cantools.database.can import Database

from plcnet.cell import SYSTEM, Cell
from plcnet.fieldbus import (
    E2E_SIGNALS,
    SYSTEM_NODE,
    Function,
    MessageName,
    bus_node,
    controller_of,
    device_node,
    function_of,
    load_dbc,
    message_name,
    messages_by_id,
    parse_message_name,
    split_id,
    system_message,
)
from plcnet.fieldbus.cell_dbc import default_dbc_dir
from plcnet.fieldbus.vocabulary import RESET_CODE, VALUE_TABLES


def test_every_message_of_the_cell_parses_to_the_function_and_node_of_its_id_and_back(
    robot_cell: Cell, robot_db: Database
) -> None:
    for message in robot_db.messages:
        parsed = parse_message_name(message.name)
        assert parsed is not None, message.name
        function, node = split_id(message.frame_id)
        assert parsed.function == function, message.name
        system = parsed.owner == SYSTEM_NODE
        assert node == (robot_cell.system.node if system else robot_cell.machine(parsed.owner).node)
        assert message_name(*parsed) == str(parsed) == message.name


def test_a_message_is_owned_by_its_machine_or_the_system_whoever_sends_it(robot_db: Database) -> None:
    status = robot_db.get_message_by_name(message_name("R", Function.STATUS))
    assert status.senders == [device_node("R")]  # the device sends the machine's Status
    assert parse_message_name(status.name) == MessageName("R", Function.STATUS)
    fire = robot_db.get_message_by_name(system_message(Function.FIRE))
    assert fire.name == "SYS_Fire" and fire.senders == [SYSTEM_NODE]


def test_an_owner_with_underscores_keeps_them() -> None:
    assert parse_message_name("CV_1_Heartbeat") == ("CV_1", Function.HEARTBEAT)
    assert message_name("CV_1", Function.REPORT) == "CV_1_Report"


@pytest.mark.parametrize("name", ["Status", "_Status", "R_Nothing", "R", "", "R_status"])
def test_a_name_not_of_the_form_is_none(name: str) -> None:
    assert parse_message_name(name) is None
    assert function_of(name) is None


def test_the_plan_s_controllers_are_the_dbc_s_nodes(robot_cell: Cell, robot_db: Database) -> None:
    nodes = {node.name for node in robot_db.nodes}
    controllers = (SYSTEM, *robot_cell.machine_names)
    assert {bus_node(c) for c in controllers} | {device_node(m) for m in robot_cell.machine_names} == nodes
    assert [controller_of(bus_node(c)) for c in controllers] == list(controllers)
    assert controller_of(device_node("R")) is None


def test_messages_by_id_finds_each_message_at_its_id(robot_db: Database) -> None:
    by_id = messages_by_id(robot_db)
    assert len(by_id) == len(robot_db.messages)
    assert all(by_id[m.frame_id] is m for m in robot_db.messages)


def _table(database: Database, template: str, signal: str) -> set[str]:
    message = database.get_message_by_name(template)
    choices = message.get_signal_by_name(signal).choices or {}
    return {str(value) for value in choices.values()}


@pytest.mark.parametrize("vocabulary", sorted(VALUE_TABLES, key=lambda v: v.__name__))
def test_each_vocabulary_is_its_dbc_value_table(vocabulary: type[StrEnum]) -> None:
    template, signal = VALUE_TABLES[vocabulary]
    folder = default_dbc_dir()
    files = [folder / "coordination.dbc"] if template not in ("Command", "Status") else \
        sorted((folder / "kinds").glob("*.dbc"))
    assert files
    for path in files:
        assert _table(load_dbc(path), template, signal) == {v.value for v in vocabulary}, path.name


def test_the_e2e_signals_are_in_every_template() -> None:
    folder = default_dbc_dir()
    for path in [folder / "coordination.dbc", *sorted((folder / "kinds").glob("*.dbc"))]:
        for message in load_dbc(path).messages:
            assert {s.name for s in message.signals} >= E2E_SIGNALS, (path.name, message.name)


def test_every_kind_resets_with_the_same_code() -> None:
    kinds = sorted((default_dbc_dir() / "kinds").glob("*.dbc"))
    assert kinds
    for path in kinds:
        assert RESET_CODE in _table(load_dbc(path), "Command", "Code"), path.name
