"""The per-cell DBC: ids and priorities, shared layouts, names, choices, cycle times, the shipped file."""

from __future__ import annotations

import itertools
import subprocess
import sys
from pathlib import Path

import can
import cantools
import pytest
from cantools.database.can import Database

from plcnet.cell import Cell, parse_cell
from plcnet.errors import InputError
from plcnet.fieldbus import (
    SYSTEM_NODE,
    Endpoint,
    Function,
    cell_database,
    cell_dbc_text,
    controller_node,
    device_node,
    position_codes,
    split_id,
    write_cell_dbc,
)

ROOT = Path(__file__).resolve().parents[2]
SHIPPED = ROOT / "dbc" / "robot_cell.dbc"

# Priority classes from highest (lowest ids) to lowest, as the package docstring promises.
PRIORITY_ORDER = ["Fire", "Release", "Fault", "Report", "Sync", "Command", "Status", "Resync", "Heartbeat"]


def _template(name: str) -> str:
    return name.split("_", 1)[1]


def _node_id(cell: Cell, prefix: str) -> int:
    return cell.system.node if prefix == SYSTEM_NODE else cell.machine(prefix).node


def test_every_id_is_function_code_plus_the_node_id_of_its_name(robot_cell: Cell, robot_db: Database):
    for message in robot_db.messages:
        prefix, template = message.name.split("_", 1)
        function, node = split_id(message.frame_id)
        assert function == Function[template.upper()].value, message.name
        assert node == _node_id(robot_cell, prefix), message.name
        assert not message.is_extended_frame and message.frame_id <= 0x7FF
        assert message.length <= 8


def test_priority_classes_are_ordered_by_id(robot_db: Database):
    ids: dict[str, list[int]] = {}
    for message in robot_db.messages:
        ids.setdefault(_template(message.name), []).append(message.frame_id)
    assert set(ids) == set(PRIORITY_ORDER)
    for higher, lower in itertools.pairwise(PRIORITY_ORDER):
        assert max(ids[higher]) < min(ids[lower]), (higher, lower)


def test_each_id_has_one_sender_and_machines_send_only_their_own(robot_cell: Cell, robot_db: Database):
    seen: dict[int, str] = {}
    for message in robot_db.messages:
        assert len(message.senders) == 1
        assert message.frame_id not in seen
        seen[message.frame_id] = message.senders[0]
    for machine in robot_cell.machines:
        sent = {m.name for m in robot_db.messages if m.senders == [controller_node(machine.name)]}
        assert sent == {f"{machine.name}_{t}" for t in ("Command", "Report", "Sync", "Fault", "Heartbeat")}
        status = robot_db.get_message_by_name(f"{machine.name}_Status")
        assert status.senders == [device_node(machine.name)]
        assert all(s.receivers == [controller_node(machine.name)] for s in status.signals)
        command = robot_db.get_message_by_name(f"{machine.name}_Command")
        assert all(s.receivers == [device_node(machine.name)] for s in command.signals)
    fire = robot_db.get_message_by_name("SYS_Fire")
    assert fire.senders == [SYSTEM_NODE]
    assert set(fire.signals[0].receivers) == {m.name for m in robot_cell.machines}
    assert {n.name for n in robot_db.nodes} == {SYSTEM_NODE} | {
        name for m in robot_cell.machines for name in (controller_node(m.name), device_node(m.name))
    }


def _layout(database: Database, name: str) -> list[tuple]:
    message = database.get_message_by_name(name)
    return [
        (s.name, s.start, s.length, s.byte_order, s.is_signed, s.scale, s.offset, s.choices)
        for s in message.signals
    ] + [message.length]


def test_cv1_and_cv2_share_a_layout_with_their_own_ids(robot_cell: Cell, robot_db: Database):
    for template in ("Command", "Status", "Report", "Heartbeat"):
        cv1 = robot_db.get_message_by_name(f"CV1_{template}")
        cv2 = robot_db.get_message_by_name(f"CV2_{template}")
        assert _layout(robot_db, cv1.name) == _layout(robot_db, cv2.name)
        assert cv1.frame_id != cv2.frame_id
        assert cv1.frame_id & 0x7F == robot_cell.machine("CV1").node
        assert cv2.frame_id & 0x7F == robot_cell.machine("CV2").node
    # The same frame bytes decode the same way under either id.
    endpoint = Endpoint(robot_db)
    data = endpoint.encode("CV1_Command", {"Code": "carry_in", "Seq": 9}).data
    cv2 = robot_db.get_message_by_name("CV2_Command")
    assert cv2.decode(data) == robot_db.get_message_by_name("CV1_Command").decode(data)


def test_position_codes_number_workplaces_then_positions_in_file_order(robot_cell: Cell):
    assert position_codes(robot_cell) == {
        "none": 0, "S12": 1, "S32": 2, "S41": 3, "S11": 4, "S31": 5, "S42": 6,
    }


def test_target_and_position_signals_name_the_cells_positions(robot_cell: Cell, robot_db: Database):
    expected = {code: name for name, code in position_codes(robot_cell).items()}
    found = 0
    for message in robot_db.messages:
        for signal in message.signals:
            if signal.name in ("Target", "Position"):
                found += 1
                assert {k: str(v) for k, v in signal.choices.items()} == expected, message.name
    assert found >= 2  # the robot's Command.Target and Status.Position at least


def test_heartbeats_and_status_carry_their_cycle_time(robot_cell: Cell, robot_db: Database):
    text = cell_dbc_text(robot_cell)
    reloaded = cantools.database.load_string(text, database_format="dbc")
    for message in reloaded.messages:
        if message.name.endswith("_Heartbeat"):
            assert message.cycle_time == robot_cell.system.heartbeat_ms
            assert f'BA_ "GenMsgCycleTime" BO_ {message.frame_id} {message.cycle_time};' in text
        elif message.name.endswith(("_Fire", "_Report", "_Command")):
            assert message.cycle_time is None


def test_coordination_messages_have_value_tables(robot_db: Database):
    def choices(message: str, signal: str) -> set[str]:
        found = robot_db.get_message_by_name(message).get_signal_by_name(signal).choices
        return {str(value) for value in found.values()}

    assert choices("R_Heartbeat", "State") >= {"init", "run", "hold", "fault"}
    assert choices("R_Report", "State") == {"enabled", "withdrawn"}
    assert choices("R_Sync", "Kind") >= {"request", "reply", "interlock"}
    assert "refused" in choices("MC_Fault", "Code")


def test_shipped_robot_cell_dbc_equals_a_fresh_generation(robot_cell: Cell):
    fix = "regenerate: plcnet dbc cells/robot_cell.yaml -o dbc/robot_cell.dbc"
    assert SHIPPED.read_bytes() == cell_dbc_text(robot_cell).encode(), fix


def test_cantools_command_line_decodes_a_candump_log_of_codec_frames(tmp_path: Path, robot_db: Database):
    endpoint = Endpoint(robot_db)
    frames = [
        endpoint.encode("R_Command", {"Code": "move", "Target": "S32", "Seq": 4}),
        endpoint.encode("SYS_Fire", {"GlobalId": 5, "Sequence": 17}),
        endpoint.encode("MC_Heartbeat", {"State": "hold", "Lateness": 12.5, "Overruns": 3}),
    ]
    log = tmp_path / "bus.log"
    with can.CanutilsLogWriter(str(log), channel="vcan0") as writer:
        for index, frame in enumerate(frames):
            frame.timestamp = 100.0 + index
            writer.on_message_received(frame)
    with log.open() as stdin:
        result = subprocess.run(
            [sys.executable, "-m", "cantools", "decode", str(SHIPPED)],
            stdin=stdin, capture_output=True, text=True, timeout=60, check=True,
        )
    out = result.stdout
    assert "R_Command(" in out and "Target: S32" in out and "Code: move" in out and "Seq: 4" in out
    assert "SYS_Fire(" in out and "GlobalId: 5" in out and "Sequence: 17" in out
    assert "MC_Heartbeat(" in out and "State: hold" in out and "Lateness: 12.5 ms" in out
    assert "Unknown" not in out and "failed" not in out.lower()


def test_write_cell_dbc_and_the_cli_agree(tmp_path: Path, robot_cell: Cell):
    from plcnet.cli import main

    written = write_cell_dbc(robot_cell, tmp_path / "a.dbc")
    assert main(["dbc", str(ROOT / "cells" / "robot_cell.yaml"), "-o", str(tmp_path / "b.dbc")]) == 0
    assert written.read_text() == (tmp_path / "b.dbc").read_text() == SHIPPED.read_text()


def test_the_generator_follows_any_kind_file(toy_dbc_dir, robot_cell: Cell):
    database = cell_database(robot_cell, toy_dbc_dir())
    status = database.get_message_by_name("R_Status")
    assert status.frame_id == 0x380 + robot_cell.machine("R").node
    assert status.cycle_time == 20
    assert str(status.get_signal_by_name("Position").choices[2]) == "S32"
    endpoint = Endpoint(database)
    frame = endpoint.decode(endpoint.encode("R_Status", {"Busy": 1, "Position": "S41", "Speed": -2.5}))
    assert frame.signals == {"Busy": 1, "Position": "S41", "Speed": -2.5}


CELL_TEMPLATE = """name: tiny
system: {{node: 1}}
machines:
  {name}: {{kind: robot, node: {node}}}
positions: {{P1: first}}
workplaces:
  W1: {{machine: {name}}}
task:
  operations:
    - {{name: op_in, subtask: carry_in, from: entry, to: W1, machines: [{name}]}}
    - {{name: op_out, subtask: carry_out, from: W1, to: exit, machines: [{name}]}}
"""


def _tiny(name: str = "X", node: int = 2) -> Cell:
    return parse_cell(CELL_TEMPLATE.format(name=name, node=node), "tiny.yaml")


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (lambda k: k.replace("BO_ 768 Command", "BO_ 769 Command"), "not the base id 0x300"),
        (lambda k: k.replace(' SG_ CRC : 0|8@1+ (1,0) [0|255] "" Device\n', ""), "needs an 8-bit"),
        (lambda k: k.replace("SG_ CRC : 8|8@1+", "SG_ CRC : 5|8@1+"), "byte-aligned"),
        (lambda k: k.replace("SG_ Counter : 8|4@1+", "SG_ Counter : 8|3@1+"), "4-bit unsigned"),
        (lambda k: k.replace("BO_ 896 Status", "BO_ 1024 Other"), "expected only Command, Status"),
        (lambda k: k.replace("BO_ 896 Status: 4", "BO_ 896 Status: 9"), "at most 8 data bytes"),
        (lambda k: k.replace("Target : 16|8", "Target : 16|1"), "1 bits, too few for 2 position codes"),
        (lambda k: k.replace("Command: 3 Controller", "Command: three Controller"), "cannot load DBC"),
    ],
)
def test_bad_kind_files_are_one_line_errors_naming_the_file(toy_dbc_dir, toy_kind, change, message):
    folder = toy_dbc_dir(change(toy_kind))
    with pytest.raises(InputError) as caught:
        cell_database(_tiny(), folder)
    text = str(caught.value)
    assert message in text and "\n" not in text
    assert text.startswith(str(folder)), text


def test_missing_files_and_names_that_clash_are_input_errors(toy_dbc_dir, tmp_path: Path):
    folder = toy_dbc_dir()
    (folder / "kinds" / "robot.dbc").unlink()
    with pytest.raises(InputError, match="no such DBC file"):
        cell_database(_tiny(), folder)
    with pytest.raises(InputError, match="clashes"):
        cell_database(_tiny(name="SYS"), toy_dbc_dir())
    with pytest.raises(InputError, match="no such DBC file"):
        cell_database(_tiny(), tmp_path / "nowhere")
