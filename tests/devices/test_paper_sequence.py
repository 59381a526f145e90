"""The paper's walk-through for one workpiece, driven through the cell DBC's frames alone."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest
from devicerig import CELL_FILE, PAPER_SEQUENCE, Rig

from plcnet.cell import MachineKind
from plcnet.cell.load import load_cell
from plcnet.devices.vocabulary import DEFAULT_TIMINGS
from plcnet.errors import InputError


def test_one_workpiece_goes_through_the_cell_and_out_of_cv2(rig: Rig) -> None:
    results = rig.run_sequence(PAPER_SEQUENCE)
    for (machine, code, _), status in zip(PAPER_SEQUENCE, results, strict=True):
        assert (status["State"], status["Code"], status["Error"]) == ("done", code, "none"), (
            machine, code, status,
        )
    assert rig.plant.out_count("CV2") == 1
    assert rig.plant.out_count("CV1") == 0
    assert rig.plant.where() == {}
    assert rig.plant.check_conservation()
    part_id, by, _ = rig.plant.exited[0]
    assert (part_id, by) == (1, "CV2")


def test_the_workpiece_is_tracked_place_by_place(rig: Rig) -> None:
    seen: list[dict[int, str]] = []
    for machine, code, params in PAPER_SEQUENCE:
        rig.driver.do(machine, code, **params)
        seen.append(rig.plant.where())
    # after carry_in it is on CV1's workplace; the gripper carries it between workplaces
    assert seen[0] == {1: "S12"}
    assert seen[4] == {1: "R"}  # retreated from S12 holding it
    assert seen[7] == {1: "S32"}  # released into the vice
    assert seen[14] == {1: "R"}  # out of the MC
    assert seen[17] == {1: "S41"}
    assert seen[-1] == {}


def test_status_reports_what_a_controller_needs_along_the_way(rig: Rig) -> None:
    by_step = rig.run_sequence(PAPER_SEQUENCE[:11])
    driver = rig.driver
    assert by_step[3]["Holding"] == 1 and by_step[3]["GripperClosed"] == 1  # grip
    assert by_step[6]["Position"] == "S32"  # approach S32
    assert driver.status["MC"]["ProcessedPart"] == 1
    assert driver.status["MC"]["ViceClamped"] == 1
    assert driver.status["R"]["Position"] == "S31"
    assert driver.status["CV1"]["PartPresent"] == 0


def test_durations_come_from_the_cell_file(rig: Rig) -> None:
    driver = rig.driver
    start = rig.scheduler.now()
    driver.do("CV1", "carry_in")
    carry = rig.scheduler.now() - start
    assert 1.0 <= carry <= 1.0 + 0.005  # carry_s = 1.0, seen within a few firmware cycles
    driver.do("R", "approach", Target="S12")
    start = rig.scheduler.now()
    busy_seen = []
    seq = driver.send("R", "grip")
    driver.run_until(lambda: driver.status["R"]["Seq"] == seq and driver.status["R"]["State"] == "busy", 1)
    busy_seen.append(rig.scheduler.now() - start)
    driver.wait("R", seq)
    grip = rig.scheduler.now() - start
    assert busy_seen[0] < 0.01
    assert 0.1 <= grip <= 0.105  # grip_s = 0.1


def test_status_is_sent_at_its_cycle_time_when_nothing_changes(rig: Rig) -> None:
    rig.driver.statuses.clear()
    rig.driver.settle(1.0)
    per_machine = {m: sum(1 for _, who, _ in rig.driver.statuses if who == m) for m in rig.cell.machine_names}
    assert per_machine == {"CV1": 20, "R": 20, "MC": 20, "CV2": 20}  # GenMsgCycleTime 50 ms


def test_missing_timings_take_the_documented_defaults(rig_factory: Any, tmp_path: Path) -> None:
    text = CELL_FILE.read_text().replace(
        "timings: {move_s: 0.4, approach_s: 0.2, retreat_s: 0.2, grip_s: 0.1, release_s: 0.1}",
        "timings: {approach_s: 0.2}",
    )
    path = tmp_path / "cell.yaml"
    path.write_text(text)
    rig = rig_factory(load_cell(path))
    start = rig.scheduler.now()
    assert rig.driver.do("R", "move", Target="S31")["State"] == "done"
    assert DEFAULT_TIMINGS[MachineKind.ROBOT]["move_s"] <= rig.scheduler.now() - start <= 0.505


def test_an_unknown_timing_is_an_error_at_its_line(rig_factory: Any, tmp_path: Path) -> None:
    path = tmp_path / "cell.yaml"
    path.write_text(CELL_FILE.read_text().replace("{carry_s: 1.0}", "{carry_s: 1.0, cary_s: 2}", 1))
    with pytest.raises(InputError) as caught:
        rig_factory(load_cell(path))
    text = str(caught.value)
    assert "unknown timing 'cary_s' for a conveyor (expected carry_s)" in text
    line = int(text.split(":")[1])
    assert "cary_s" in path.read_text().splitlines()[line - 1]
