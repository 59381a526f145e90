"""A plant that runs for weeks stays the same size: it forgets parts that left, keeps the counts.

Why: an emulated cell that made every workpiece of a month still in memory (its history, its
route) grows without end; the out counts and the conservation check must stay right anyway.
"""

from __future__ import annotations

import pytest
from devicerig import CELL_FILE, PAPER_SEQUENCE

from plcnet.cell.load import load_cell
from plcnet.clock import Scheduler, SimClock
from plcnet.devices import FIRMWARE, Plant
from plcnet.devices.firmware import State
from plcnet.devices.plant import KEEP_LEFT, ExitLog
from plcnet.devices.takeout import OPERATOR, take_out
from plcnet.testing.hil import expected_route

CELL = load_cell(CELL_FILE)


class World:
    """The cell's firmware on one plant, commanded directly, as the paper's walk-through does."""

    def __init__(self, plant: Plant) -> None:
        self.plant = plant
        self.scheduler = Scheduler(SimClock())
        self.devices = {m.name: FIRMWARE[m.kind](CELL, m, plant, self.scheduler) for m in CELL.machines}
        self.seq = 0

    def do(self, machine: str, code: str, params: dict[str, object]) -> None:
        self.seq += 1
        self.devices[machine].command({"Code": code, "Seq": self.seq % 256, "Target": "none", **params})
        self.scheduler.run(until=self.scheduler.now() + 10.0)
        assert self.devices[machine].state is State.DONE, (machine, code)

    def workpieces(self, count: int) -> None:
        for _ in range(count):
            for machine, code, params in PAPER_SEQUENCE:
                self.do(machine, code, params)


def test_the_plant_remembers_the_last_parts_out_and_counts_every_one() -> None:
    world = World(Plant(CELL, keep_left=3))
    world.workpieces(7)
    plant = world.plant
    assert sorted(plant.retired) == [5, 6, 7]  # the last three, with their whole routes
    route = expected_route(CELL)
    for part in plant.retired.values():
        assert tuple((s.operation, s.machines, s.workplace, s.program) for s in part.route) == route
    assert [wid for wid, _, _ in plant.exited] == [5, 6, 7]
    assert plant.out_count() == 7 and plant.out_count("CV2") == 7 and plant.out_count("CV1") == 0
    assert plant.created == 7 and plant.parts == {} and plant.check_conservation()
    assert plant.snapshot()["out_count"] == 7


def test_without_a_bound_every_part_out_is_kept() -> None:
    world = World(Plant(CELL, keep_left=None))
    world.workpieces(4)
    assert sorted(world.plant.retired) == [1, 2, 3, 4]
    assert [wid for wid, _, _ in world.plant.exited] == [1, 2, 3, 4]


def test_the_default_bound_holds_a_tests_run_and_no_more() -> None:
    plant = Plant(CELL)
    for n in range(KEEP_LEFT + 20):
        part = plant.create_part("S12", float(n), "CV1")
        plant.remove_part(part, "CV2", float(n) + 0.5)
    assert len(plant.retired) == KEEP_LEFT and len(plant.exited) == KEEP_LEFT
    assert min(plant.retired) == 21 and plant.exited[0][0] == 21 and plant.exited[-1][0] == KEEP_LEFT + 20
    assert plant.out_count("CV2") == KEEP_LEFT + 20 and plant.check_conservation()


def test_a_part_the_operator_takes_out_is_counted_after_the_plant_forgot_others() -> None:
    world = World(Plant(CELL, keep_left=2))
    world.workpieces(3)
    world.do("CV1", "carry_in", {})
    plant = world.plant
    (taken,) = take_out(plant, "CV1", world.scheduler.now())
    assert taken.id == 4 and plant.parts == {}
    assert plant.out_count(OPERATOR) == 1 and plant.out_count("CV2") == 3 and plant.out_count() == 4
    assert [by for _, by, _ in plant.exited] == ["CV2", OPERATOR]
    assert sorted(plant.retired) == [2, 3]  # the operator's part is not a finished one
    assert plant.check_conservation()


def test_a_part_made_from_nothing_still_breaks_the_books_of_a_bounded_plant() -> None:
    plant = Plant(CELL, keep_left=1)
    for n in range(3):
        plant.remove_part(plant.create_part("S12", float(n), "CV1"), "CV2", float(n))
    assert plant.check_conservation()
    plant.created += 1
    assert not plant.check_conservation()


def test_an_exit_log_is_a_sequence_of_the_exits_it_holds() -> None:
    log = ExitLog(keep=2)
    for wid, by in ((1, "CV2"), (2, "CV2"), (3, OPERATOR)):
        log.append((wid, by, float(wid)))
    assert list(log) == [(2, "CV2", 2.0), (3, OPERATOR, 3.0)] and len(log) == 2
    assert log[0] == (2, "CV2", 2.0) and log[-1][0] == 3 and log[1:] == [(3, OPERATOR, 3.0)]
    assert (log.total, log.dropped, log.count_by("CV2"), log.count_by(OPERATOR)) == (3, 1, 2, 1)


@pytest.mark.parametrize("keep", [0, -1])
def test_a_bound_below_one_is_refused(keep: int) -> None:
    with pytest.raises(ValueError):
        Plant(CELL, keep_left=keep)
    with pytest.raises(ValueError):
        ExitLog(keep=keep)
