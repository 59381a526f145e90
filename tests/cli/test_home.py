"""`plcnet home`: every machine of a cell brought to rest with the cell's controllers stopped.

Why: a cell whose controllers lost their state starts again from its initial marking only when
the plant is at rest; home gets it there through the machines' own commands (and the operator's
hands for the parts), and must never fight a controller that still runs.

The machines are driven away from rest by running the cell itself (the emulated plant, stopped
at moments where a robot grips, carries or works inside a machine, or at any moment) and by
commands sent straight to the devices. Most tests run `Homing` on the simulated clock beside the
emulated plant (the same code `plcnet home` runs); the command itself runs on the real clock
against a plant in another thread of this process (the `virtual` bus).
"""

from __future__ import annotations

import signal
import subprocess
import sys
import threading
import time
import uuid
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from plcnet.cell import MachineKind
from plcnet.cli import main
from plcnet.control.homing import Homing, HomingOutcome
from plcnet.control.plan import CellPlan
from plcnet.control.rest import rest_problem
from plcnet.devices.plant import Plant
from plcnet.devices.takeout import take_out
from plcnet.fieldbus import BusPort, Endpoint, open_bus
from plcnet.fieldbus.operator_dbc import OPERATOR_NODE, operator_database
from plcnet.rulebook import load
from plcnet.runtime.cellrun import CellRun
from plcnet.runtime.plan import plan_for_design

ROOT = Path(__file__).resolve().parents[2]
CELLS = ROOT / "cells"
TIMEOUT_S = 20.0


@pytest.fixture(scope="module")
def plans() -> dict[str, CellPlan]:
    return {name: plan_for_design(load(CELLS / f"{name}.yaml").design)
            for name in ("robot_cell", "two_robot_cell")}


def _channel() -> str:
    return f"virtual:{uuid.uuid4().hex}"


def _stop_controllers(run: CellRun) -> None:
    run.hold_and_stop()
    for node in run.controllers.values():
        node.port.close()
    run.controllers.clear()


def _stopped_run(plan: CellPlan, stop: Callable[[Plant], bool] | None = None, until: float | None = None,
                 **options: Any) -> CellRun:
    """The cell run on the simulated clock until `stop(plant)` (or time `until`), then its
    controllers stopped; the emulated plant goes on."""
    run = CellRun(plan, bus=_channel(), clock="sim", event_driven=False, **options)
    plant = run.emulator.plant
    try:
        run.run(until=until if until is not None else 60.0,
                stop=(lambda: stop(plant)) if stop is not None else None)
        assert stop is None or stop(plant), "the cell never got there"
        _stop_controllers(run)
    except BaseException:
        run.close()
        raise
    return run


def _home(
    run: CellRun, timeout_s: float = TIMEOUT_S, real_plant: bool = False
) -> tuple[HomingOutcome, Homing]:
    """Home the stopped cell on its own clock; `real_plant`: the TakeOut frames reach no device,
    as at a real plant, whose devices do not know them."""
    with open_bus(run.bus_spec) as bus, open_bus(_channel()) as elsewhere:
        homing = Homing(run.cell, run.database, bus, run.scheduler, timeout_s)
        if real_plant:
            homing.operator = BusPort(elsewhere, Endpoint(operator_database(), OPERATOR_NODE), owns_bus=False)
        homing.start()
        run.scheduler.run(stop=lambda: homing.finished)
    return homing.outcome(), homing


def _device_problems(run: CellRun) -> dict[str, str | None]:
    """What the emulated devices' own Status says (not what homing heard)."""
    return {name: rest_problem(run.cell, run.cell.machine(name), node.firmware.status())
            for name, node in run.emulator.nodes.items()}


def _assert_at_rest(run: CellRun, outcome: HomingOutcome) -> None:
    plant = run.emulator.plant
    assert outcome.at_rest, [m.line() for m in outcome.machines]
    assert _device_problems(run) == dict.fromkeys(run.cell.machine_names)
    assert plant.parts == {} and plant.check_conservation()
    for machine in outcome.machines:
        assert machine.line().startswith(f"{machine.machine.name}: ")


# -- moments where a part is in the way --------------------------------------------------------


def _gripping_inside(plant: Plant) -> bool:
    return any(body.inside is not None and body.holding is not None for body in plant.robots.values())


def _clamped(plant: Plant) -> bool:
    return any(part.clamped for part in plant.parts.values())


def _carrying(plant: Plant) -> bool:
    return any(part.location in plant.robots for part in plant.parts.values())


def _carrying_away(plant: Plant) -> bool:
    """A robot stands away from its home with a part in its gripper, outside every workplace."""
    return any(body.holding is not None and body.inside is None and not body.moving
               and body.position != plant.cell.machine(name).home for name, body in plant.robots.items())


def _processing(plant: Plant) -> bool:
    return any(vice.processing for vice in plant.vices.values())


def _carrying_in(plant: Plant) -> bool:
    return any(belt.running for belt in plant.belts.values()) and not plant.parts


def _handing_over(plant: Plant) -> bool:
    return any(len(part.holders) == 2 for part in plant.parts.values())


@pytest.mark.parametrize(("cell", "moment"), [
    ("robot_cell", _gripping_inside),
    ("robot_cell", _clamped),
    ("robot_cell", _carrying),
    ("robot_cell", _carrying_away),
    ("robot_cell", _processing),
    ("robot_cell", _carrying_in),
    ("two_robot_cell", _handing_over),
    ("two_robot_cell", _carrying),
])
def test_home_brings_every_machine_to_rest_and_takes_every_part_out(plans, cell: str, moment) -> None:
    with _stopped_run(plans[cell], moment) as run:
        robots_holding = {n for n, body in run.emulator.plant.robots.items() if body.holding is not None}
        away = {n for n, body in run.emulator.plant.robots.items()
                if body.position != run.cell.machine(n).home and not body.moving}
        outcome, _ = _home(run)
        _assert_at_rest(run, outcome)
        lines = {m.machine.name: m.line() for m in outcome.machines}
        for robot in robots_holding:
            assert "part taken out" in lines[robot]
        for robot in away:
            assert "homed from" in lines[robot]


@settings(max_examples=8, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(when=st.floats(0.05, 14.0))
def test_home_from_any_moment_of_the_paper_cell(plans, when: float) -> None:
    with _stopped_run(plans["robot_cell"], until=when) as run:
        outcome, _ = _home(run)
        _assert_at_rest(run, outcome)


def test_devices_in_error_or_fault_are_reset_first(plans) -> None:
    with _stopped_run(plans["robot_cell"], _carrying_away) as run:
        robot = run.emulator.firmware("R")
        run.scheduler.run(stop=lambda: robot.running is None)  # the move it was making ends
        assert run.emulator.plant.robots["R"].holding is not None
        driver = BusPort(open_bus(run.bus_spec), Endpoint(run.database))
        with driver:
            # Each frame twice: the device may refuse the first one's alive counter (it last heard
            # the stopped controller's), and ignores the second as a repeat if it took the first.
            for _ in range(2):
                driver.send("R_Command", {"Code": "release", "Seq": 201})  # outside a workplace: a fault
                driver.send("CV2_Command", {"Code": "carry_in", "Seq": 202})  # CV2 only carries out
                run.scheduler.run(until=run.scheduler.now() + 0.1)
        assert (run.emulator.firmware("R").state.value, run.emulator.firmware("CV2").state.value) == \
            ("fault", "error")
        outcome, _ = _home(run)
        _assert_at_rest(run, outcome)
        lines = {m.machine.name: m.line() for m in outcome.machines}
        assert lines["R"] == "R: reset from fault (mid_air_release), part taken out, homed from S31"
        assert lines["CV2"] == "CV2: reset from error (no_part)"


def test_a_machine_at_rest_is_left_alone(plans) -> None:
    with _stopped_run(plans["robot_cell"], until=0.0) as run:
        outcome, homing = _home(run)
        _assert_at_rest(run, outcome)
        assert [m.line() for m in outcome.machines] == [f"{n}: at rest" for n in run.cell.machine_names]
        assert homing.operator.sent == 0
        assert all(m.port.sent == 0 for m in homing.machines.values())


def test_a_command_that_keeps_failing_is_named_with_what_the_operator_must_do(plans) -> None:
    with CellRun(plans["robot_cell"], bus=_channel(), clock="sim", nodes=(), event_driven=False,
                 faults={"R": {"fail": {"home": "injected"}}}) as run:
        run.start()
        driver = BusPort(open_bus(run.bus_spec), Endpoint(run.database))
        with driver:
            driver.send("R_Command", {"Code": "move", "Target": "S31", "Seq": 9})
            run.scheduler.run(until=1.0)
        assert run.emulator.plant.robots["R"].position == "S31"
        outcome, _ = _home(run, timeout_s=5.0)
        assert not outcome.at_rest
        lines = {m.machine.name: m.line() for m in outcome.machines}
        assert lines["R"] == (
            "R in error (injected), at S31, away from its home S11 (home ended in error (injected) "
            "2 times): clear the error at the machine; bring it to its home position, "
            "then run plcnet home again"
        )
        assert {n: line for n, line in lines.items() if n != "R"} == {
            n: f"{n}: at rest" for n in run.cell.machine_names if n != "R"}
        assert _device_problems(run)["R"] is not None


def test_at_a_real_plant_the_operator_is_told_what_to_take_out(plans) -> None:
    with _stopped_run(plans["robot_cell"], _carrying_away) as run:
        outcome, _ = _home(run, timeout_s=3.0, real_plant=True)
        assert not outcome.at_rest
        lines = {m.machine.name: m.line() for m in outcome.machines}
        assert lines["R"] == ("R at S31 holding a part, away from its home S11: take the part out of "
                              "its gripper, then run plcnet home again")
        assert len(run.emulator.plant.parts) == 1


def test_once_the_operator_took_the_part_out_by_hand_home_goes_on(plans) -> None:
    with _stopped_run(plans["robot_cell"], _carrying_away) as run:
        plant = run.emulator.plant
        hands = run.scheduler.after(2.0, lambda: take_out(plant, "R", run.scheduler.now()))
        outcome, _ = _home(run, real_plant=True)
        assert hands.runs == 1
        _assert_at_rest(run, outcome)
        assert {m.machine.name: m.line() for m in outcome.machines}["R"] == \
            "R: part taken out, homed from S31"


def test_homing_refuses_beside_a_running_controller_and_sends_nothing(plans) -> None:
    with CellRun(plans["robot_cell"], bus=_channel(), clock="sim", event_driven=False) as run:
        run.run(until=2.0)
        outcome, homing = _home(run)
        assert outcome.heartbeat is not None and outcome.heartbeat.endswith("_Heartbeat")
        assert not outcome.at_rest
        assert homing.operator.sent == 0
        assert all(m.port.sent == 0 for m in homing.machines.values())


def test_every_robot_kind_line_names_its_machine(plans) -> None:
    """The two-robot cell has two robots with their own homes: each is homed to its own."""
    with _stopped_run(plans["two_robot_cell"], _handing_over) as run:
        outcome, _ = _home(run)
        _assert_at_rest(run, outcome)
        for name, body in run.emulator.plant.robots.items():
            assert run.cell.machine(name).kind is MachineKind.ROBOT
            assert body.position == run.cell.machine(name).home


# -- the command, on the real clock ------------------------------------------------------------


class _PlantThread:
    """The cell on the real clock in a thread: run until `stop(plant)`, controllers stopped there
    unless `keep_controllers`; then only the emulated plant goes on, until `close()`."""

    def __init__(self, plan: CellPlan, stop: Callable[[Plant], bool], keep_controllers: bool = False):
        self.bus = _channel()
        self.run = CellRun(plan, bus=self.bus, clock="real")
        self.ready = threading.Event()
        self._end = threading.Event()
        self._stop = stop
        self._keep = keep_controllers
        self._thread = threading.Thread(target=self._work, name="plant")
        self._thread.start()
        assert self.ready.wait(60), "the cell never got there"

    def _work(self) -> None:
        plant = self.run.emulator.plant
        try:
            self.run.run(stop=lambda: self._stop(plant) or self._end.is_set())
            if not self._keep:
                _stop_controllers(self.run)
        finally:
            self.ready.set()
        self.run.scheduler.run(stop=self._end.is_set)

    def close(self) -> None:
        self._end.set()
        self._thread.join(30)
        self.run.close()


@pytest.fixture
def plant_thread(plans) -> Iterator[Callable[..., _PlantThread]]:
    made: list[_PlantThread] = []

    def make(stop: Callable[[Plant], bool], **options: Any) -> _PlantThread:
        made.append(_PlantThread(plans["robot_cell"], stop, **options))
        return made[-1]

    yield make
    for thread in made:
        thread.close()


def test_plcnet_home_on_a_stopped_cell(plant_thread, capsys) -> None:
    cell = plant_thread(_carrying_away)
    code = main(["home", str(CELLS / "robot_cell.yaml"), "--bus", cell.bus, "--timeout", str(TIMEOUT_S)])
    out, err = capsys.readouterr()
    cell.close()
    assert code == 0, out + err
    lines = out.splitlines()
    assert [line.split(":", 1)[0] for line in lines] == list(cell.run.cell.machine_names)
    assert "R: part taken out, homed from S31" in lines
    assert _device_problems(cell.run) == dict.fromkeys(cell.run.cell.machine_names)
    assert cell.run.emulator.plant.parts == {} and cell.run.emulator.plant.check_conservation()


def test_plcnet_home_refuses_while_a_controller_runs(plant_thread, capsys) -> None:
    cell = plant_thread(lambda plant: True, keep_controllers=True)
    code = main(["home", str(CELLS / "robot_cell.yaml"), "--bus", cell.bus])
    out, err = capsys.readouterr()
    assert code == 2
    assert out == ""
    assert len(err.splitlines()) == 1 and "a controller is running" in err and "_Heartbeat" in err
    assert cell.run.controllers and all(n.state.value == "run" for n in cell.run.controllers.values())


@pytest.mark.parametrize(("args", "message"), [
    (["home", "no_such_cell.yaml"], "no_such_cell.yaml"),
    (["home", str(CELLS / "robot_cell.yaml"), "--bus", "nothing:here"], "--bus nothing:here"),
    (["home", str(CELLS / "robot_cell.yaml"), "--timeout", "0"], "--timeout"),
])
def test_bad_input_is_one_line_and_exit_2(args: list[str], message: str, capsys) -> None:
    assert main(args) == 2
    out, err = capsys.readouterr()
    assert out == "" and len(err.splitlines()) == 1 and message in err and "Traceback" not in err


def test_a_broken_cell_file_names_its_line(tmp_path: Path, capsys) -> None:
    broken = tmp_path / "broken.yaml"
    text = (CELLS / "robot_cell.yaml").read_text().replace("node: 3", "node: 300")
    broken.write_text(text)
    (tmp_path / "library").symlink_to(CELLS / "library")
    assert main(["home", str(broken)]) == 2
    out, err = capsys.readouterr()
    assert out == "" and len(err.splitlines()) == 1 and err.startswith(f"plcnet home: {broken}:")


def _statuses(port: BusPort, names: tuple[str, ...], seconds: float) -> dict[str, dict[str, Any]]:
    """The latest Status of each machine heard on `port` within `seconds` (real time)."""
    found: dict[str, dict[str, Any]] = {}
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline and len(found) < len(names):
        for frame in port.poll():
            owner = frame.name.removesuffix("_Status")
            if owner in names and frame.name.endswith("_Status"):
                found[owner] = frame.signals
        time.sleep(0.01)
    return found


def test_plcnet_home_across_processes_against_plcnet_emulate(remote_bus: str, tmp_path: Path) -> None:
    """As deployed: the plant is `plcnet emulate` in its own process, home another one."""
    cell_file = CELLS / "robot_cell.yaml"
    loaded = load(cell_file)
    cell, names = loaded.cell, loaded.cell.machine_names
    emulate = subprocess.Popen(
        [sys.executable, "-m", "plcnet", "emulate", str(cell_file), "--bus", remote_bus, "--quiet",
         "--no-record"], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, cwd=tmp_path)
    try:
        with BusPort(open_bus(remote_bus), Endpoint(loaded.database)) as driver:
            assert len(_statuses(driver, names, 60)) == len(names), "plcnet emulate never came up"
            driver.send("CV1_Command", {"Code": "carry_in", "Seq": 1})
            driver.send("R_Command", {"Code": "move", "Target": "S31", "Seq": 1})
            time.sleep(1.5)
            away = _statuses(driver, names, 10)
        assert away["CV1"]["PartPresent"] == 1 and away["R"]["Position"] == "S31"
        home = subprocess.run(
            [sys.executable, "-m", "plcnet", "home", str(cell_file), "--bus", remote_bus, "--timeout", "30"],
            capture_output=True, text=True, timeout=120, cwd=tmp_path)
        assert home.returncode == 0, home.stdout + home.stderr
        assert home.stdout.splitlines() == ["CV1: part taken out", "R: homed from S31", "MC: at rest",
                                            "CV2: at rest"]
        with BusPort(open_bus(remote_bus), Endpoint(loaded.database)) as listener:
            after = _statuses(listener, names, 10)
        assert {n: rest_problem(cell, cell.machine(n), after[n]) for n in names} == dict.fromkeys(names)
    finally:
        emulate.send_signal(signal.SIGTERM)
        _, err = emulate.communicate(timeout=60)
    assert emulate.returncode == 0, err
