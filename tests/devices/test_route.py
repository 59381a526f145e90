"""A workpiece's route: the operations of the task done to it, so a part may pass several machines.

The machining centers are driven through their DBC frames (a Rig) to see what they refuse, and
whole cells run with their controllers on the simulated clock to see every part's route.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
from devicerig import Rig

from plcnet.cell.load import load_cell
from plcnet.cli import main
from plcnet.devices.route import RouteStep
from plcnet.testing.hil import expected_route, route_problems, start_cell

CELLS = Path(__file__).resolve().parents[1] / "data" / "cells"
TWO_MC = CELLS / "two_machining_centers.yaml"
TWO_PROCESS = CELLS / "two_process.yaml"
TWO_TRANSFERS = CELLS / "two_transfers.yaml"

Step = tuple[str, str, dict[str, Any]]

# A part from CV1 into a machining center's vice at `workplace` (approached from `front`),
# clamped, the robot out again.
def into_vice(machine: str, workplace: str, front: str) -> list[Step]:
    return [
        ("CV1", "carry_in", {}),
        ("R", "move", {"Target": "S11"}),
        ("R", "approach", {"Target": "S12"}),
        ("R", "grip", {}),
        ("R", "retreat", {}),
        ("R", "move", {"Target": front}),
        ("R", "approach", {"Target": workplace}),
        ("R", "release", {}),
        (machine, "clamp", {}),
        ("R", "retreat", {}),
    ]


def _done(rig: Rig, steps: list[Step]) -> None:
    for machine, code, params in steps:
        status = rig.driver.do(machine, code, **params)
        assert (status["State"], status["Error"]) == ("done", "none"), (machine, code, status)


def _route(rig: Rig, part: int = 1) -> list[tuple[str, tuple[str, ...], str, int | None]]:
    return [(s.operation, s.machines, s.workplace, s.program) for s in rig.plant.parts[part].route]


@pytest.fixture
def two_mc(rig_factory: Callable[..., Rig]) -> Rig:
    return rig_factory(load_cell(TWO_MC))


@pytest.fixture
def two_process(rig_factory: Callable[..., Rig]) -> Rig:
    return rig_factory(load_cell(TWO_PROCESS))


# --- the machining center decides from the part's route ----------------------------------------

def test_a_second_process_of_the_same_operation_is_refused_part_processed(two_mc: Rig) -> None:
    _done(two_mc, [*into_vice("MC1", "S32", "S31"), ("MC1", "process", {"Program": 0})])
    assert _route(two_mc) == [
        ("carry_in", ("CV1",), "S12", None),
        ("load1", ("CV1", "R", "MC1"), "S32", None),
        ("process1", ("MC1",), "S32", 0),
    ]
    assert two_mc.driver.status["MC1"]["ProcessedPart"] == 1
    again = two_mc.driver.do("MC1", "process", Program=0)
    assert (again["State"], again["Error"]) == ("error", "part_processed")
    assert len(two_mc.plant.parts[1].route) == 3


def test_a_part_processed_by_one_machine_is_processed_by_the_next(two_mc: Rig) -> None:
    _done(two_mc, [*into_vice("MC1", "S32", "S31"), ("MC1", "process", {"Program": 0})])
    _done(two_mc, [
        ("R", "approach", {"Target": "S32"}), ("R", "grip", {}), ("MC1", "unclamp", {}),
        ("R", "retreat", {}), ("R", "move", {"Target": "S51"}), ("R", "approach", {"Target": "S52"}),
        ("R", "release", {}), ("MC2", "clamp", {}), ("R", "retreat", {}),
    ])
    # MC1 processed it, but MC2's processing is still due: MC2 does not call it processed
    assert two_mc.driver.status["MC2"]["ProcessedPart"] == 0
    assert two_mc.driver.status["MC2"]["PartPresent"] == 1
    _done(two_mc, [("MC2", "process", {"Program": 0})])
    assert two_mc.driver.status["MC2"]["ProcessedPart"] == 1
    assert [s[0] for s in _route(two_mc)] == ["carry_in", "load1", "process1", "move12", "process2"]
    assert _route(two_mc)[3] == ("move12", ("R", "MC1", "MC2"), "S52", None)
    assert _route(two_mc)[4] == ("process2", ("MC2",), "S52", 0)


def test_a_process_the_route_does_not_have_next_is_refused_not_due(two_mc: Rig) -> None:
    """The part skipped MC1: MC2's processing is not due yet (load1 is)."""
    _done(two_mc, into_vice("MC2", "S52", "S51"))
    assert _route(two_mc) == [("carry_in", ("CV1",), "S12", None)]  # placed at S52: not load1's target
    status = two_mc.driver.do("MC2", "process", Program=0)
    assert (status["State"], status["Error"], status["ProcessedPart"]) == ("error", "not_due", 0)
    assert len(two_mc.plant.parts[1].route) == 1
    assert not two_mc.plant.vices["MC2"].processing


def test_two_programs_in_a_row_at_one_workplace_each_when_due(two_process: Rig) -> None:
    rig = two_process
    _done(rig, into_vice("MC", "S32", "S31"))
    early = rig.driver.do("MC", "process", Program=2)  # finish before rough
    assert (early["State"], early["Error"]) == ("error", "not_due")
    unknown = rig.driver.do("MC", "process", Program=9)  # a program the route does not have
    assert (unknown["State"], unknown["Error"]) == ("error", "not_due")
    _done(rig, [("MC", "process", {"Program": 1})])
    assert rig.driver.status["MC"]["ProcessedPart"] == 0  # finish still due here
    rough_again = rig.driver.do("MC", "process", Program=1)
    assert (rough_again["State"], rough_again["Error"]) == ("error", "part_processed")
    _done(rig, [("MC", "process", {"Program": 2})])
    assert rig.driver.status["MC"]["ProcessedPart"] == 1
    finish_again = rig.driver.do("MC", "process", Program=2)
    assert (finish_again["State"], finish_again["Error"]) == ("error", "part_processed")
    assert _route(rig)[2:] == [("rough", ("MC",), "S32", 1), ("finish", ("MC",), "S32", 2)]
    assert rig.plant.parts[1].program == 2


def test_route_steps_are_frozen_and_in_time_order(two_process: Rig) -> None:
    _done(two_process, [*into_vice("MC", "S32", "S31"), ("MC", "process", {"Program": 1})])
    route = two_process.plant.parts[1].route
    assert all(isinstance(step, RouteStep) for step in route)
    with pytest.raises(AttributeError):
        route[0].operation = "other"  # type: ignore[misc]
    times = [step.time for step in route]
    assert times == sorted(times) and times[0] >= 1.0  # carry_in takes carry_s = 1.0


# --- whole cells, controllers and all ----------------------------------------------------------

def test_two_machining_centers_run_five_workpieces_each_routed_through_both() -> None:
    cell = load_cell(TWO_MC)
    with start_cell(cell) as hil:
        assert hil.run_workpieces(5, timeout=300)
        assert hil.faults() == [] and hil.holds() == []
        routes = hil.routes()
    assert len(routes) >= 5
    expected = [
        ("carry_in", ("CV1",), "S12", None),
        ("load1", ("CV1", "R", "MC1"), "S32", None),
        ("process1", ("MC1",), "S32", 0),
        ("move12", ("R", "MC1", "MC2"), "S52", None),
        ("process2", ("MC2",), "S52", 0),
        ("unload", ("R", "MC2", "CV2"), "S41", None),
        ("carry_out", ("CV2",), "S41", None),
    ]
    assert list(expected_route(cell)) == expected
    for route in routes.values():
        assert [(s.operation, s.machines, s.workplace, s.program) for s in route] == expected


def test_the_same_machine_in_two_operations_in_a_row_runs() -> None:
    assert main(["check", str(TWO_PROCESS)]) == 0
    with start_cell(TWO_PROCESS) as hil:
        assert hil.run_workpieces(3, timeout=300)
        assert hil.faults() == [] and hil.holds() == []
        assert route_problems(hil.plant) == []
        for route in hil.routes().values():
            rough, finish = route[2], route[3]
            assert (rough.operation, rough.program, finish.operation, finish.program) == (
                "rough", 1, "finish", 2)
            assert finish.time - rough.time >= 2.0  # process_s = 2.0: one program after the other


def test_route_problems_finds_a_part_off_its_route() -> None:
    with start_cell(TWO_PROCESS) as hil:
        assert hil.run_workpieces(1, timeout=120)
        part = hil.plant.retired[1]
        assert route_problems(hil.plant) == []
        part.route[2], part.route[3] = part.route[3], part.route[2]
        problems = route_problems(hil.plant)
    assert len(problems) == 2 and problems[0].startswith("workpiece 1: route")
    assert "out of time order" in problems[1]


def test_one_robot_in_two_transfers_in_a_row_serves_other_parts_while_the_part_waits() -> None:
    """load1 then move12, both by R: the part waits in MC1 between them and R is free meanwhile
    (the conceptual net's pause), so R unloads the part before it from MC2 in that time."""
    cell = load_cell(TWO_TRANSFERS)
    with start_cell(cell) as hil:
        assert hil.run_workpieces(5, timeout=300)
        assert hil.faults() == [] and hil.holds() == []
        assert route_problems(hil.plant) == []
        routes = hil.routes()
    assert [s.operation for s in routes[1]] == [op.name for op in cell.operations]
    at = {wid: {s.operation: s.time for s in route} for wid, route in routes.items()}
    interleaved = [wid for wid in list(at)[1:]
                   if at[wid]["load1"] < at[wid - 1]["unload"] < at[wid]["move12"]]
    assert interleaved, at
