"""Strict firmware: a command in the wrong state is refused (State=error) and changes nothing."""

from __future__ import annotations

from typing import Any

import pytest
from devicerig import PAPER_SEQUENCE, Rig

Step = tuple[str, str, dict[str, Any]]


def steps(*items: tuple[Any, ...]) -> list[Step]:
    return [(m, c, p[0] if p else {}) for m, c, *p in items]


CASES: list[tuple[str, list[Step], Step, str]] = [
    ("carry_in with a part already at S12", steps(("CV1", "carry_in")), ("CV1", "carry_in", {}),
     "part_present"),
    ("carry_out with nothing on S41", [], ("CV2", "carry_out", {}), "no_part"),
    ("carry_in on the exit conveyor", [], ("CV2", "carry_in", {}), "no_part"),
    ("carry_out on the entry conveyor", steps(("CV1", "carry_in")), ("CV1", "carry_out", {}), "bad_target"),
    ("grip outside a workplace", [], ("R", "grip", {}), "wrong_position"),
    ("grip with nothing there", steps(("R", "approach", {"Target": "S12"})), ("R", "grip", {}), "no_part"),
    ("grip with a full gripper", PAPER_SEQUENCE[:4], ("R", "grip", {}), "gripper_full"),
    ("release with an empty gripper", [], ("R", "release", {}), "gripper_empty"),
    ("approach from the wrong position", [], ("R", "approach", {"Target": "S32"}), "wrong_position"),
    ("approach a robot position", [], ("R", "approach", {"Target": "S31"}), "bad_target"),
    ("move into a workplace", [], ("R", "move", {"Target": "S32"}), "bad_target"),
    ("move to no position", [], ("R", "move", {"Target": "none"}), "bad_target"),
    ("move while inside a workplace", steps(("R", "approach", {"Target": "S12"})),
     ("R", "move", {"Target": "S31"}), "wrong_position"),
    ("retreat from outside", [], ("R", "retreat", {}), "wrong_position"),
    ("clamp with no part", [], ("MC", "clamp", {}), "no_part"),
    ("clamp twice", PAPER_SEQUENCE[:9], ("MC", "clamp", {}), "vice_clamped"),
    ("process with the vice open", PAPER_SEQUENCE[:8], ("MC", "process", {}), "vice_open"),
    ("unclamp an open vice", [], ("MC", "unclamp", {}), "vice_open"),
    ("process with the robot inside", PAPER_SEQUENCE[:9], ("MC", "process", {}), "robot_in_workspace"),
    ("process a processed part", PAPER_SEQUENCE[:11], ("MC", "process", {}), "part_processed"),
    ("carry_in with the robot in S12", steps(("R", "approach", {"Target": "S12"})),
     ("CV1", "carry_in", {}), "robot_in_workspace"),
    ("carry_out with the robot in S41", PAPER_SEQUENCE[:18], ("CV2", "carry_out", {}), "robot_in_workspace"),
]


@pytest.mark.parametrize(("prefix", "command", "error"), [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_wrong_state_command_is_refused_and_changes_nothing(
    rig: Rig, prefix: list[Step], command: Step, error: str
) -> None:
    for status in rig.run_sequence(prefix):
        assert status["State"] == "done", status
    machine, code, params = command
    before_world = rig.plant.snapshot()
    common = ("State", "Code", "Seq", "Error")
    before_flags = {k: v for k, v in rig.driver.status[machine].items() if k not in common}
    status = rig.driver.do(machine, code, **params)
    assert (status["State"], status["Code"], status["Error"]) == ("error", code, error)
    assert status["Seq"] == rig.driver.seq[machine]
    rig.driver.settle(0.5)
    assert rig.plant.snapshot() == before_world
    assert {k: v for k, v in rig.driver.status[machine].items() if k in before_flags} == before_flags
    assert rig.emulator.firmware(machine).refused == 1


def test_an_error_is_not_latched_the_next_good_command_runs(rig: Rig) -> None:
    assert rig.driver.do("R", "grip")["State"] == "error"
    status = rig.driver.do("R", "approach", Target="S12")
    assert (status["State"], status["Error"], status["Position"]) == ("done", "none", "S12")


def test_a_new_command_while_busy_is_refused_and_the_running_one_finishes(rig: Rig) -> None:
    driver = rig.driver
    first = driver.send("R", "move", Target="S31")
    driver.settle(0.05)
    second = driver.send("R", "move", Target="S42")
    refused = driver.wait("R", second)
    assert (refused["State"], refused["Error"], refused["Moving"]) == ("error", "busy", 1)
    finished = driver.wait("R", first)
    assert (finished["State"], finished["Code"], finished["Position"]) == ("done", "move", "S31")


def test_an_unknown_code_is_refused(rig: Rig) -> None:
    status = rig.driver.do("MC", 9)  # no such code in the machining center's value table
    assert (status["State"], status["Error"]) == ("error", "unknown_code")


def test_a_repeated_command_frame_is_executed_once(rig: Rig) -> None:
    driver = rig.driver
    seq = driver.send("CV1", "carry_in")
    driver.send("CV1", "carry_in", seq=seq)  # a retransmission: same Seq, same command
    status = driver.wait("CV1", seq)
    driver.settle(1.5)
    assert status["State"] == "done" and driver.status["CV1"]["State"] == "done"
    assert rig.plant.created == 1
    assert rig.emulator.firmware("CV1").repeats == 1


def test_none_is_no_command(rig: Rig) -> None:
    rig.driver.send("R", "none")
    rig.driver.settle(0.1)
    assert rig.driver.status["R"]["State"] == "idle"
    assert rig.emulator.firmware("R").accepted == 0
