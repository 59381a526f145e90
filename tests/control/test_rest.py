"""What "at rest" means, read from real Status frames: cantools encodes them from the cell's DBC
and decodes them again (choices as names), for every kind and any content the frame can carry.

Why: a controller that starts without its retained state infers its marking from this answer, and
`plcnet home` stops when it says so; a wrong "at rest" would start a net from a marking the plant
is not in.
"""

from __future__ import annotations

import uuid
from pathlib import Path
from typing import Any

import pytest
from cantools.database.can import Database
from hypothesis import given, settings
from hypothesis import strategies as st

from plcnet.cell import Cell, Machine, MachineKind
from plcnet.clock import Scheduler, SimClock
from plcnet.control.rest import ACTUATED, rest_problem
from plcnet.devices import Emulator
from plcnet.fieldbus import Endpoint, Function, default_dbc_dir, load_dbc, message_name, position_codes
from plcnet.fieldbus.signals import status_signals
from plcnet.net.engine import Engine
from plcnet.rulebook import load

ROOT = Path(__file__).resolve().parents[2]
CELLS = ("robot_cell", "two_robot_cell")
AT_REST = ("idle", "done")


@pytest.fixture(scope="module", params=CELLS)
def loaded(request: pytest.FixtureRequest):
    return load(ROOT / "cells" / f"{request.param}.yaml")


@pytest.fixture(scope="module")
def paper():
    return load(ROOT / "cells" / "robot_cell.yaml")


def _status_message(database: Database, machine: str):
    return database.get_message_by_name(message_name(machine, Function.STATUS))


def _frame(database: Database, machine: str, signals: dict[str, Any]) -> dict[str, Any]:
    """The Status as it comes off the wire: encoded by cantools, decoded with choices as names."""
    message = _status_message(database, machine)
    raw = Endpoint(database).encode(message.name, signals)
    return database.decode_message(message.frame_id, raw.data, decode_choices=True)


def _choices(database: Database, machine: str, signal: str) -> list[str]:
    found = _status_message(database, machine).get_signal_by_name(signal).choices
    return [str(value) for value in found.values()]


def _flags(database: Database, machine: str) -> list[str]:
    return [s.name for s in _status_message(database, machine).signals if s.length == 1]


def _rest_signals(cell: Cell, machine: Machine) -> dict[str, Any]:
    """A Status at rest, written from the definition (the robot at its home)."""
    signals: dict[str, Any] = {"State": "idle", "Error": "none", "Code": "none", "Seq": 3}
    if machine.kind is MachineKind.ROBOT:
        signals["Position"] = machine.home
    return signals


def _oracle(cell: Cell, machine: Machine, status: dict[str, Any]) -> bool:
    """At rest as the definition states it, signal by signal."""
    if str(status["State"]) not in AT_REST:
        return False
    if machine.kind is MachineKind.ROBOT:
        return (str(status["Position"]) == machine.home and not status["Holding"]
                and not status["GripperClosed"] and not status["Moving"])
    if machine.kind is MachineKind.MACHINING_CENTER:
        return not (status["ViceClamped"] or status["PartPresent"] or status["Processing"])
    return not (status["PartPresent"] or status["Running"])


def _status_strategy(database: Database, machine: str) -> st.SearchStrategy[dict[str, Any]]:
    fields: dict[str, st.SearchStrategy[Any]] = {
        "State": st.sampled_from(_choices(database, machine, "State")),
        "Error": st.sampled_from(_choices(database, machine, "Error")),
        "Code": st.sampled_from(_choices(database, machine, "Code")),
        "Seq": st.integers(0, 255),
    }
    for flag in _flags(database, machine):
        fields[flag] = st.integers(0, 1)
    if "Position" in {s.name for s in _status_message(database, machine).signals}:
        fields["Position"] = st.sampled_from(_choices(database, machine, "Position"))
    return st.fixed_dictionaries(fields)


@settings(max_examples=300, deadline=None)
@given(data=st.data())
def test_at_rest_exactly_as_defined_for_any_status_of_any_kind(loaded, data: st.DataObject) -> None:
    cell, database = loaded.cell, loaded.database
    machine = data.draw(st.sampled_from(cell.machines))
    # Half the draws start from rest, so both answers are common.
    rest = {**dict.fromkeys(_flags(database, machine.name), 0), **_rest_signals(cell, machine)}
    signals = data.draw(st.one_of(_status_strategy(database, machine.name), st.just(rest)))
    status = _frame(database, machine.name, signals)
    problem = rest_problem(cell, machine, status)
    assert (problem is None) == _oracle(cell, machine, status), (signals, problem)
    if problem is not None:
        assert problem.startswith(f"{machine.name} ") and "\n" not in problem


@settings(max_examples=100, deadline=None)
@given(data=st.data())
def test_any_one_change_from_rest_is_named(loaded, data: st.DataObject) -> None:
    """From a Status at rest, setting one flag, moving the robot or leaving idle/done is not rest,
    and the phrase says what changed."""
    cell, database = loaded.cell, loaded.database
    machine = data.draw(st.sampled_from(cell.machines))
    rest = {**dict.fromkeys(_flags(database, machine.name), 0), **_rest_signals(cell, machine)}
    assert rest_problem(cell, machine, _frame(database, machine.name, rest)) is None
    changes = [("State", s) for s in _choices(database, machine.name, "State") if s not in AT_REST]
    changes += [(flag, 1) for flag in _flags(database, machine.name) if flag != "ProcessedPart"]
    if machine.kind is MachineKind.ROBOT:
        positions = _choices(database, machine.name, "Position")
        changes += [("Position", p) for p in positions if p != machine.home]
    signal, value = data.draw(st.sampled_from(changes))
    problem = rest_problem(cell, machine, _frame(database, machine.name, {**rest, signal: value}))
    assert problem is not None and problem.startswith(f"{machine.name} ")
    words = {"State": str(value), "Position": "away from its home",
             "Holding": "holding a part", "GripperClosed": "gripper closed", "Moving": "moving",
             "ViceClamped": "vice clamped", "PartPresent": "part", "Processing": "processing",
             "Running": "running"}
    assert words[signal] in problem, problem


def test_the_phrases_an_operator_reads(paper) -> None:
    cell, database = paper.cell, paper.database

    def problem(name: str, **signals: Any) -> str | None:
        machine = cell.machine(name)
        base = {**dict.fromkeys(_flags(database, name), 0), **_rest_signals(cell, machine)}
        return rest_problem(cell, machine, _frame(database, name, {**base, **signals}))

    assert problem("R", Position="S31", Holding=1, GripperClosed=1) == \
        "R at S31 holding a part, away from its home S11"
    assert problem("R", Holding=1, GripperClosed=1) == "R at S11 holding a part"
    assert problem("R", Position="S32") == "R at S32, away from its home S11"
    assert problem("R", GripperClosed=1) == "R at S11 with its gripper closed"
    assert problem("MC", ViceClamped=1, PartPresent=1) == "MC vice clamped on a part"
    assert problem("MC", PartPresent=1) == "MC has a part in its vice"
    assert problem("CV1", PartPresent=1) == "CV1 has a part on its workplace"
    assert problem("CV2", State="fault", Error="interlock") == "CV2 in fault (interlock)"
    assert problem("R", State="busy", Code="home", Moving=1, Position="S31") == \
        "R busy with home, moving, at S31, away from its home S11"
    assert problem("CV1", State="done", Code="carry_out") is None


def test_a_raw_position_code_reads_as_its_name(paper) -> None:
    cell, database = paper.cell, paper.database
    robot = cell.machine("R")
    message = _status_message(database, "R")
    for name, code in position_codes(cell).items():
        signals = {**dict.fromkeys(_flags(database, "R"), 0), **_rest_signals(cell, robot), "Position": name}
        data = Endpoint(database).encode(message.name, signals).data
        raw = database.decode_message(message.frame_id, data, decode_choices=False)["Position"]
        assert raw == code
        decoded = database.decode_message(message.frame_id, data, decode_choices=True)
        assert rest_problem(cell, robot, {**decoded, "Position": raw}) == rest_problem(cell, robot, decoded)
        assert (rest_problem(cell, robot, decoded) is None) == (name == robot.home)


def test_a_status_without_a_needed_signal_is_not_rest(paper) -> None:
    cell, database = paper.cell, paper.database
    for machine in cell.machines:
        rest = _frame(database, machine.name, {**dict.fromkeys(_flags(database, machine.name), 0),
                                               **_rest_signals(cell, machine)})
        assert rest_problem(cell, machine, rest) is None
        for signal in ("State", *ACTUATED[machine.kind]):
            partial = {k: v for k, v in rest.items() if k != signal}
            problem = rest_problem(cell, machine, partial)
            assert problem is not None and signal in problem


def test_actuated_signals_are_in_each_kinds_status() -> None:
    assert set(ACTUATED) == set(MachineKind)
    for kind, names in ACTUATED.items():
        status = load_dbc(default_dbc_dir() / "kinds" / f"{kind.value}.dbc").get_message_by_name("Status")
        assert set(names) <= {s.name for s in status.signals}, kind


def test_a_fresh_emulated_plant_is_at_rest(loaded) -> None:
    """The emulated firmware starts where the nets start: every machine's first Status is rest."""
    cell, database = loaded.cell, loaded.database
    emulator = Emulator(cell, Scheduler(SimClock()), bus=f"virtual:{uuid.uuid4().hex}", database=database)
    try:
        for name, node in emulator.nodes.items():
            data = node.endpoint.encode(node.status_name, node.firmware.status()).data
            status = database.decode_message(_status_message(database, name).frame_id, data)
            assert rest_problem(cell, cell.machine(name), status) is None, name
    finally:
        emulator.close()


def test_an_entry_conveyor_with_a_part_waiting_is_not_rest_because_its_net_cannot_start(loaded) -> None:
    """The choice in rest.py's docstring, checked on the nets: at its initial marking the entry
    conveyor's local net can carry in only with its workplace empty."""
    design, database = loaded.design, loaded.database
    cell = design.cell
    entry = {m for op in cell.operations if op.source == cell.entry for m in op.machines
             if cell.machine(m).kind is MachineKind.CONVEYOR}
    assert entry
    for name in entry:
        machine = cell.machine(name)
        signals = {**dict.fromkeys(_flags(database, name), 0), **_rest_signals(cell, machine)}
        rest = _frame(database, name, signals)
        waiting = _frame(database, name, {**signals, "PartPresent": 1})
        assert rest_problem(cell, machine, rest) is None
        assert rest_problem(cell, machine, waiting) == f"{name} has a part on its workplace"
        net = design.local[name]
        assert Engine(net, status_signals(name, _plain(rest))).enabled
        assert not Engine(net, status_signals(name, _plain(waiting))).enabled


def _plain(status: dict[str, Any]) -> dict[str, Any]:
    """cantools' decoded values as `Endpoint.decode` gives them (choices as plain names)."""
    return {k: v if isinstance(v, int | float) else str(v) for k, v in status.items()}
