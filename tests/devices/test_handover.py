"""Two robots in one plant: the mid-air handover of cells/two_robot_cell.yaml, through frames.

R1 holds the machined part out at H1, R2 grips it at H2 (the cell file says H2 meets H1) while
R1 still holds it, R1 lets go once R2 holds, R2 carries it to CV2. Also the meeting-point syntax
of the cell file and the refusals and faults around the handover.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
from devicerig import Rig
from hypothesis import given, settings
from hypothesis import strategies as st

from plcnet.cell import Cell
from plcnet.cell.load import load_cell, parse_cell
from plcnet.clock import Scheduler, SimClock
from plcnet.devices import FIRMWARE, Plant
from plcnet.errors import InputError
from plcnet.fieldbus import cell_dbc_text
from plcnet.fieldbus.signals import status_signals
from plcnet.testing.hil import workpiece_paths

ROOT = Path(__file__).resolve().parents[2]
TWO_ROBOT_CELL = ROOT / "cells" / "two_robot_cell.yaml"
Step = tuple[str, str, dict[str, Any]]

# One workpiece from CV1 into MC, processed, out to R1 (the loading half of the local nets' sequence).
TO_R1: list[Step] = [
    ("CV1", "carry_in", {}),
    ("R1", "move", {"Target": "S11"}),  # already there: R1 starts at home
    ("R1", "approach", {"Target": "S12"}),
    ("R1", "grip", {}),
    ("R1", "retreat", {}),
    ("R1", "move", {"Target": "S31"}),
    ("R1", "approach", {"Target": "S32"}),
    ("R1", "release", {}),
    ("MC", "clamp", {}),
    ("R1", "retreat", {}),
    ("MC", "process", {"Program": 7}),
    ("R1", "move", {"Target": "S31"}),  # already there
    ("R1", "approach", {"Target": "S32"}),
    ("R1", "grip", {}),
    ("MC", "unclamp", {}),
    ("R1", "retreat", {}),
]
MEET: list[Step] = [("R1", "move", {"Target": "H1"}), ("R2", "move", {"Target": "H2"})]
HAND_OVER: list[Step] = [("R2", "grip", {}), ("R1", "release", {})]
TO_CV2: list[Step] = [
    ("R1", "home", {}),
    ("R2", "move", {"Target": "S42"}),
    ("R2", "approach", {"Target": "S41"}),
    ("R2", "release", {}),
    ("R2", "retreat", {}),
    ("R2", "home", {}),
    ("CV2", "carry_out", {}),
]
WHOLE = TO_R1 + MEET + HAND_OVER + TO_CV2


@pytest.fixture
def two_robot_cell() -> Cell:
    return load_cell(TWO_ROBOT_CELL)


@pytest.fixture
def rig2(rig_factory: Callable[..., Rig], two_robot_cell: Cell) -> Rig:
    return rig_factory(two_robot_cell)


def _done(rig: Rig, steps: list[Step]) -> None:
    for (machine, code, _), status in zip(steps, rig.run_sequence(steps), strict=True):
        assert (status["State"], status["Code"], status["Error"]) == ("done", code, "none"), (
            machine, code, status,
        )


def _holding(rig: Rig) -> tuple[int, int]:
    return rig.driver.status["R1"]["Holding"], rig.driver.status["R2"]["Holding"]


# --- the cell file ----------------------------------------------------------------------------

def test_the_cell_file_says_where_the_grippers_meet(two_robot_cell: Cell) -> None:
    assert two_robot_cell.meeting_points == (("H1", "H2"),)
    assert two_robot_cell.meets("H1") == "H2" and two_robot_cell.meets("H2") == "H1"
    assert two_robot_cell.meets("S31") is None
    # both forms of an entry give (name, label) pairs, as every caller of `positions` reads them
    labels = dict(two_robot_cell.positions)
    assert labels["H2"] == "R2 facing H1, its gripper around the part R1 holds out"
    assert labels["H1"] == "R1 holding the part out at the handover point"
    assert two_robot_cell.position_names == ("S11", "S31", "H1", "H2", "S42", "S51")


def test_shipped_two_robot_cell_dbc_equals_a_fresh_generation(two_robot_cell: Cell) -> None:
    fix = "regenerate: plcnet dbc cells/two_robot_cell.yaml -o dbc/two_robot_cell.dbc"
    shipped = ROOT / "dbc" / "two_robot_cell.dbc"
    assert shipped.read_bytes() == cell_dbc_text(two_robot_cell).encode(), fix


POSITIONS = """name: meet
machines:
  R1: {kind: robot, node: 2, home: A}
  R2: {kind: robot, node: 3, home: D}
  CV: {kind: conveyor, node: 4}
positions:
%s
workplaces:
  W: {machine: CV, approach: A}
task:
  operations:
    - {name: c, subtask: carry_in, from: entry, to: W, machines: [CV]}
    - {name: o, subtask: carry_out, from: W, to: exit, machines: [CV]}
"""


@pytest.mark.parametrize(
    ("entries", "pairs"),
    [
        ("  A: plain label\n  B: {label: b, meets: C}\n  C: c\n  D: d", (("B", "C"),)),
        ("  A: a\n  B: {meets: C}\n  C: {label: c, meets: B}\n  D:", (("B", "C"),)),
        ("  A: {label: a, meets: D}\n  B: {meets: C}\n  C: c\n  D: d", (("A", "D"), ("B", "C"))),
        ("  A: a\n  B: {label: b}\n  C: c\n  D: d", ()),
    ],
    ids=["one side", "both sides agree", "two pairs", "mapping without meets"],
)
def test_position_entries_are_labels_or_mappings_with_meets(entries: str, pairs: tuple) -> None:
    cell = parse_cell(POSITIONS % entries, "meet.yaml")
    assert cell.meeting_points == pairs
    assert cell.position_names == ("A", "B", "C", "D")


@pytest.mark.parametrize(
    ("entries", "message"),
    [
        ("  A: a\n  B: {meets: Q}\n  C: c\n  D: d", "position 'B' meets 'Q', which is not a robot position"),
        ("  A: a\n  B: {meets: W}\n  C: c\n  D: d", "position 'B' meets 'W', which is not a robot position"),
        ("  A: a\n  B: {meets: B}\n  C: c\n  D: d", "position 'B' meets itself"),
        ("  A: a\n  B: {meets: C}\n  C: {meets: D}\n  D: d", "position 'B' meets 'C', but 'C' meets 'D'"),
        ("  A: {meets: C}\n  B: {meets: C}\n  C: c\n  D: d",
         "position 'B' meets 'C', but 'C' already meets 'A'"),
        ("  A: a\n  B: {label: b, meet: C}\n  C: c\n  D: d", "unknown key 'meet'"),
    ],
    ids=["unknown", "a workplace", "itself", "not symmetric", "two partners", "typo"],
)
def test_a_bad_meeting_point_is_a_one_line_error_at_its_line(entries: str, message: str) -> None:
    text = POSITIONS % entries
    with pytest.raises(InputError) as caught:
        parse_cell(text, "meet.yaml")
    error = str(caught.value)
    assert "\n" not in error and error.startswith("meet.yaml:") and message in error, error
    line = int(error.split(":")[1])
    assert "B:" in text.splitlines()[line - 1]


# --- the handover, step by step --------------------------------------------------------------

def test_one_workpiece_is_handed_over_in_mid_air_and_leaves_on_cv2(rig2: Rig) -> None:
    driver, plant, cell = rig2.driver, rig2.plant, rig2.cell
    _done(rig2, TO_R1)
    assert plant.where() == {1: "R1"} and plant.parts[1].processed and plant.parts[1].program == 7

    _done(rig2, MEET)
    r1 = status_signals(cell.machine("R1"), driver.status["R1"], cell)
    r2 = status_signals(cell.machine("R2"), driver.status["R2"], cell)
    assert r1["R1.at_H1"] and r1["R1.holding"] and r1["R1.gripper_closed"]
    assert r2["R2.at_H2"] and not r2["R2.holding"] and not r2["R2.gripper_closed"]

    grip = driver.do("R2", "grip")
    assert (grip["State"], grip["Error"], grip["Holding"], grip["GripperClosed"]) == ("done", "none", 1, 1)
    assert _holding(rig2) == (1, 1)
    assert driver.status["R1"]["GripperClosed"] == 1
    assert plant.parts[1].holders == ["R1", "R2"] and plant.where() == {1: "R1"}
    assert plant.check_conservation() and plant.created == 1

    release = driver.do("R1", "release")
    assert (release["State"], release["Error"], release["Holding"], release["GripperClosed"]) == (
        "done", "none", 0, 0,
    )
    assert _holding(rig2) == (0, 1)
    assert plant.parts[1].holders == ["R2"] and plant.where() == {1: "R2"}
    assert plant.check_conservation()

    _done(rig2, TO_CV2[:4])
    assert plant.where() == {1: "S41"} and driver.status["CV2"]["PartPresent"] == 1
    _done(rig2, TO_CV2[4:])
    assert plant.out_count("CV2") == 1 and plant.where() == {} and plant.check_conservation()
    assert workpiece_paths(plant) == {1: ("S12", "R1", "S32", "R1", "R2", "S41", cell.exit)}
    assert driver.status["R1"]["Position"] == "S11" and driver.status["R2"]["Position"] == "S51"
    assert all(rig2.emulator.firmware(m).refused == 0 for m in cell.machine_names)


def test_three_workpieces_one_after_the_other(rig2: Rig) -> None:
    for _ in range(3):
        _done(rig2, WHOLE)
    assert rig2.plant.out_count("CV2") == 3 and [i for i, _, _ in rig2.plant.exited] == [1, 2, 3]
    assert rig2.plant.check_conservation()


def test_meeting_at_h1_and_h2_at_once_is_not_a_collision(rig2: Rig) -> None:
    driver = rig2.driver
    first, second = driver.send("R1", "move", Target="H1"), driver.send("R2", "move", Target="H2")
    driver.settle(0.1)
    assert driver.status["R1"]["Moving"] == 1 and driver.status["R2"]["Moving"] == 1
    assert (driver.wait("R1", first)["State"], driver.wait("R2", second)["State"]) == ("done", "done")
    assert (driver.status["R1"]["Position"], driver.status["R2"]["Position"]) == ("H1", "H2")


def test_a_move_to_where_the_robot_is_is_a_normal_move(rig2: Rig) -> None:
    for robot, home in (("R1", "S11"), ("R2", "S51")):
        status = rig2.driver.do(robot, "move", Target=home)
        assert (status["State"], status["Code"], status["Error"], status["Position"]) == (
            "done", "move", "none", home,
        )


@pytest.mark.parametrize(
    ("robot", "positions"), [("R1", ["S31", "H1", "S11"]), ("R2", ["H2", "S42", "S51"])]
)
def test_each_robot_goes_to_each_of_its_own_positions(rig2: Rig, robot: str, positions: list[str]) -> None:
    for position in positions:
        status = rig2.driver.do(robot, "move", Target=position)
        assert (status["State"], status["Position"]) == ("done", position)


def test_the_taker_may_give_the_part_back(rig2: Rig) -> None:
    _done(rig2, TO_R1 + MEET + HAND_OVER[:1])
    status = rig2.driver.do("R2", "release")
    assert (status["State"], status["Error"]) == ("done", "none")
    assert _holding(rig2) == (1, 0) and rig2.plant.where() == {1: "R1"}
    assert rig2.plant.parts[1].holders == ["R1"] and rig2.plant.check_conservation()


# --- refusals and faults around the handover -------------------------------------------------

def test_releasing_at_h1_with_nobody_holding_is_still_a_mid_air_release(rig2: Rig) -> None:
    _done(rig2, TO_R1 + MEET)
    status = rig2.driver.do("R1", "release")
    assert (status["State"], status["Error"]) == ("fault", "mid_air_release")
    assert _holding(rig2) == (1, 0) and rig2.plant.where() == {1: "R1"}
    rig2.driver.settle(0.5)
    assert rig2.driver.status["R1"]["State"] == "fault"  # latched
    assert rig2.plant.check_conservation()


@pytest.mark.parametrize(
    ("prefix", "error"),
    [
        ([("R2", "move", {"Target": "H2"})], "no_part"),  # nobody at H1
        ([("R1", "move", {"Target": "H1"}), ("R2", "move", {"Target": "H2"})], "no_part"),  # R1 empty
        ([*TO_R1, ("R2", "move", {"Target": "H2"})], "no_part"),  # R1 holds it, but at S31
        ([*TO_R1, ("R2", "move", {"Target": "S42"}), ("R1", "move", {"Target": "H1"})], "wrong_position"),
        (TO_R1 + MEET + HAND_OVER[:1], "gripper_full"),
    ],
    ids=["nobody at H1", "R1 at H1 empty-handed", "R1 holding elsewhere", "R2 not at a meeting pose",
         "R2 already holds it"],
)
def test_a_grip_at_the_meeting_point_needs_a_part_held_out(rig2: Rig, prefix: list[Step], error: str) -> None:
    _done(rig2, prefix)
    before = rig2.plant.snapshot()
    status = rig2.driver.do("R2", "grip")
    assert (status["State"], status["Code"], status["Error"]) == ("error", "grip", error)
    rig2.driver.settle(0.3)
    assert rig2.plant.snapshot() == before


@pytest.mark.parametrize(
    "pull",
    [("R2", "move", {"Target": "S42"}), ("R2", "home", {}), ("R1", "move", {"Target": "S31"}),
     ("R1", "home", {})],
    ids=["R2 moves on", "R2 goes home", "R1 moves back", "R1 goes home"],
)
def test_moving_away_while_both_hold_tears_at_the_part_and_latches(rig2: Rig, pull: Step) -> None:
    _done(rig2, TO_R1 + MEET + HAND_OVER[:1])
    before = rig2.plant.snapshot()
    machine, code, params = pull
    status = rig2.driver.do(machine, code, **params)
    assert (status["State"], status["Error"]) == ("fault", "part_clamped")
    assert rig2.plant.snapshot() == before and _holding(rig2) == (1, 1)
    assert rig2.driver.do(machine, "reset")["State"] == "done"
    _done(rig2, HAND_OVER[1:] + TO_CV2)  # after the reset the handover carries on
    assert rig2.plant.out_count("CV2") == 1


def test_a_grip_closes_on_nothing_when_the_giver_leaves_meanwhile(rig2: Rig) -> None:
    driver = rig2.driver
    _done(rig2, TO_R1 + MEET)
    grip = driver.send("R2", "grip")
    driver.settle(0.05)  # grip_s 0.15: still closing
    away = driver.send("R1", "move", Target="S31")
    status = driver.wait("R2", grip)
    assert (status["State"], status["Holding"], status["GripperClosed"]) == ("done", 0, 1)
    assert driver.wait("R1", away)["State"] == "done"
    assert rig2.plant.where() == {1: "R1"} and rig2.plant.parts[1].holders == ["R1"]
    assert rig2.plant.check_conservation()


def test_both_letting_go_at_once_drops_nothing(rig2: Rig) -> None:
    driver = rig2.driver
    _done(rig2, TO_R1 + MEET + HAND_OVER[:1])
    first, second = driver.send("R1", "release"), driver.send("R2", "release")
    one, two = driver.wait("R1", first), driver.wait("R2", second)
    assert sorted([(one["State"], one["Error"]), (two["State"], two["Error"])]) == [
        ("done", "none"), ("fault", "mid_air_release"),
    ]
    assert sum(_holding(rig2)) == 1 and len(rig2.plant.parts[1].holders) == 1
    assert rig2.plant.check_conservation()


def test_bringing_a_part_to_an_occupied_cv2_is_a_collision_as_in_the_paper_cell(rig2: Rig) -> None:
    _done(rig2, WHOLE[:-1])  # the first part stays on S41
    _done(rig2, TO_R1 + MEET + HAND_OVER + TO_CV2[:2])
    status = rig2.driver.do("R2", "approach", Target="S41")
    assert (status["State"], status["Error"], status["Position"]) == ("fault", "collision", "S42")
    assert rig2.plant.where() == {1: "S41", 2: "R2"} and rig2.plant.check_conservation()


# --- conservation with two robots, whatever the commands ---------------------------------------

CELL = load_cell(TWO_ROBOT_CELL)
TARGETS = ("none", *CELL.position_names, *(w.name for w in CELL.workplaces))
ROBOT_CODES = ["move", "approach", "retreat", "grip", "release", "home", "reset"]
COMMANDS = st.one_of(
    st.tuples(st.sampled_from(["CV1", "CV2"]), st.sampled_from(["carry_in", "carry_out", "reset"]),
              st.just("none")),
    st.tuples(st.just("MC"), st.sampled_from(["clamp", "unclamp", "process", "reset"]), st.just("none")),
    st.tuples(st.sampled_from(["R1", "R2"]), st.sampled_from(ROBOT_CODES), st.sampled_from(TARGETS)),
)


def _scripted(steps: int) -> list:
    return [((m, c, p.get("Target", "none")), 3.1) for m, c, p in (WHOLE * 2)[:steps]]  # process_s 3


SHARED = len(TO_R1 + MEET) + 1  # steps of WHOLE after which both robots hold the part


@settings(max_examples=200, deadline=None)
@given(
    # often from the moment both hold the part, the situation the handover adds
    prefix=st.one_of(st.integers(0, 2 * len(WHOLE)), st.sampled_from([SHARED, len(WHOLE) + SHARED])),
    script=st.lists(st.tuples(COMMANDS, st.sampled_from([0.0, 0.05, 0.12, 1.0])), max_size=40),
)
def test_no_workpiece_is_made_or_lost_with_two_robots(prefix: int, script: list) -> None:
    """A stretch of the handover sequence (to reach every situation), then anything at all."""
    script = _scripted(prefix) + script
    scheduler = Scheduler(SimClock())
    plant = Plant(CELL)
    devices = {m.name: FIRMWARE[m.kind](CELL, m, plant, scheduler) for m in CELL.machines}
    for seq, ((machine, code, target), wait) in enumerate(script, start=1):
        devices[machine].command({"Code": code, "Seq": seq % 256, "Target": target, "Program": 7})
        scheduler.run(until=scheduler.now() + wait)
        assert plant.check_conservation()
        places = [p.location for p in plant.parts.values()]
        assert len(places) == len(set(places))  # one workpiece per place, a shared one counted once
        for name, body in plant.robots.items():
            if body.holding is not None:
                held = plant.parts[body.holding]
                assert name in held.holders and held.location in (body.inside, *held.holders)
        for part in plant.parts.values():
            assert len(part.holders) <= 2
            if len(part.holders) == 2:  # shared only at the meeting point, both standing there
                a, b = (plant.robots[h] for h in part.holders)
                assert CELL.meets(a.position) == b.position and a.inside is None is b.inside
            if part.location in ("R1", "R2"):
                assert part.held_by == part.location
    assert all(part.history[0][1] == "S12" for part in plant.parts.values())
    assert all(by == "CV2" for _, by, _ in plant.exited)
    if prefix >= len(WHOLE):
        assert plant.out_count("CV2") >= 1  # the first workpiece made it out before the noise
