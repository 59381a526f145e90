"""Interlock violations are device faults, latched until a reset command."""

from __future__ import annotations

from typing import Any

import pytest
from devicerig import PAPER_SEQUENCE, Rig

Step = tuple[str, str, dict[str, Any]]
TAKE_FROM_S12 = PAPER_SEQUENCE[:5]  # carry_in, move S11, approach S12, grip, retreat


def _start(rig: Rig, prefix: list[Step], running: Step | None = None) -> None:
    for status in rig.run_sequence(prefix):
        assert status["State"] == "done", status
    if running is not None:
        machine, code, params = running
        seq = rig.driver.send(machine, code, **params)
        rig.driver.run_until(lambda: rig.driver.status[machine]["State"] == "busy"
                             and rig.driver.status[machine]["Seq"] == seq, 1)


CASES: list[tuple[str, list[Step], Step | None, Step, str]] = [
    ("entering S32 while MC processes", PAPER_SEQUENCE[:10], ("MC", "process", {}),
     ("R", "approach", {"Target": "S32"}), "interlock"),
    ("entering S32 while the vice closes", [*PAPER_SEQUENCE[:8], ("R", "retreat", {})],
     ("MC", "clamp", {}),
     ("R", "approach", {"Target": "S32"}), "interlock"),
    ("entering S12 while CV1 runs", [("R", "move", {"Target": "S11"})], ("CV1", "carry_in", {}),
     ("R", "approach", {"Target": "S12"}), "interlock"),
    ("releasing in mid-air", TAKE_FROM_S12, None, ("R", "release", {}), "mid_air_release"),
    ("entering with a part where a part is", [*TAKE_FROM_S12, ("CV1", "carry_in", {})], None,
     ("R", "approach", {"Target": "S12"}), "collision"),
    ("pulling a part out of the clamped vice", PAPER_SEQUENCE[:13], None, ("R", "retreat", {}),
     "part_clamped"),
]


@pytest.mark.parametrize(
    ("prefix", "running", "violation", "error"), [c[1:] for c in CASES], ids=[c[0] for c in CASES]
)
def test_interlock_violation_latches_a_fault_until_reset(
    rig: Rig, prefix: list[Step], running: Step | None, violation: Step, error: str
) -> None:
    _start(rig, prefix, running)
    driver = rig.driver
    machine, code, params = violation
    before = rig.plant.snapshot()["robots"]
    status = driver.do(machine, code, **params)
    assert (status["State"], status["Code"], status["Error"]) == ("fault", code, error)
    assert rig.plant.snapshot()["robots"] == before  # the arm did not move
    assert rig.plant.check_conservation()
    fault_seq = status["Seq"]

    # latched: a perfectly good command is not heard, the fault stays on the bus
    driver.send("R", "home")
    driver.settle(2.0)
    latched = driver.status["R"]
    assert (latched["State"], latched["Error"], latched["Seq"]) == ("fault", error, fault_seq)

    cleared = driver.do("R", "reset")
    assert (cleared["State"], cleared["Code"], cleared["Error"]) == ("done", "reset", "none")
    heard = driver.do("R", "home")  # heard again: the answer carries the new Seq
    assert heard["Seq"] == driver.seq["R"] != fault_seq and heard["Code"] == "home"


def test_after_reset_the_cell_can_carry_on(rig: Rig) -> None:
    """Mid-air release refused: the part stays in the gripper, and after reset it goes on to MC."""
    _start(rig, TAKE_FROM_S12)
    assert rig.driver.do("R", "release")["State"] == "fault"
    assert rig.plant.where() == {1: "R"}
    assert rig.driver.do("R", "reset")["State"] == "done"
    rest = rig.run_sequence(PAPER_SEQUENCE[5:])
    assert all(s["State"] == "done" for s in rest), rest
    assert rig.plant.out_count("CV2") == 1


def test_reset_aborts_a_running_command(rig: Rig) -> None:
    driver = rig.driver
    driver.send("CV1", "carry_in")
    driver.settle(0.5)
    assert driver.status["CV1"]["Running"] == 1
    status = driver.do("CV1", "reset")
    assert (status["State"], status["Running"]) == ("done", 0)
    driver.settle(1.0)
    assert rig.plant.created == 0 and driver.status["CV1"]["PartPresent"] == 0
