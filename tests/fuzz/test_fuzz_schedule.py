"""Fault schedules: the same seed gives the same schedule, every window inside the fault phase,
a part of one keeps the drawn faults it names, and device faults are valid cell-file fault plans."""

from __future__ import annotations

import pytest
from fuzz_cells import PAPER_CELL

from plcnet.cell import load_cell
from plcnet.devices.faults import FaultPlan, parse_faults
from plcnet.fuzz.inject import device_faults
from plcnet.fuzz.schedule import KINDS, MAX_FAULTS, NOT_REPLAYED, PROFILES, Fault, Schedule, draw_schedule

CONTROLLERS = ("system", "CV1", "R", "MC", "CV2")


@pytest.fixture(scope="module")
def cell():
    return load_cell(PAPER_CELL)


def test_one_seed_gives_one_schedule_and_seeds_differ(cell) -> None:
    first = draw_schedule(cell, 7, "mixed", 10.0, CONTROLLERS)
    assert draw_schedule(cell, 7, "mixed", 10.0, CONTROLLERS) == first
    others = {draw_schedule(cell, s, "mixed", 10.0, CONTROLLERS).drawn for s in range(20)}
    assert len(others) == 20


@pytest.mark.parametrize("profile", sorted(PROFILES))
def test_every_fault_is_of_the_profile_and_ends_by_the_horizon(cell, profile: str) -> None:
    seen = set()
    for seed in range(60):
        schedule = draw_schedule(cell, seed, profile, 8.0, CONTROLLERS)
        assert 1 <= len(schedule.faults) <= MAX_FAULTS
        for fault in schedule.faults:
            seen.add(fault.kind)
            assert fault.kind in PROFILES[profile]
            assert fault.at >= 0.0 and fault.end <= 8.0 + 1e-9, fault
            assert fault.target in CONTROLLERS or fault.target in cell.machine_names
        assert schedule.replayable == (not any(f.kind in NOT_REPLAYED for f in schedule.faults))
    assert seen == set(PROFILES[profile])  # 60 seeds draw every kind of the profile
    assert set(PROFILES["mixed"]) == set(KINDS)


def test_only_keeps_the_drawn_faults_it_names(cell) -> None:
    schedule = next(s for s in (draw_schedule(cell, n, "mixed", 9.0, CONTROLLERS) for n in range(50))
                    if len(s.faults) >= 3)
    part = schedule.only([2, 0])
    assert part.indices == (0, 2)
    assert part.faults == (schedule.drawn[0], schedule.drawn[2])
    assert [line.split("]")[0] for line in part.lines()] == ["[0", "[2"]
    assert schedule.only([]).faults == ()
    with pytest.raises(ValueError, match="not in the schedule"):
        schedule.only([len(schedule.drawn)])


def test_device_faults_are_fault_plans_a_cell_file_could_give(cell) -> None:
    faults = (Fault("device_drop", "R", rate=0.02), Fault("device_drop", "R", rate=0.01),
              Fault("device_delay", "MC", rate=0.1, amount=0.03), Fault("stall", "R", code="grip", nth=2),
              Fault("fail", "MC", code="process", nth=1), Fault("babble", "CV1", 1.0, 0.5, amount=0.004),
              Fault("drop", "R", 1.0, 1.0, 0.5))  # a controller's: not the device's
    plans = device_faults(Schedule(5, "mixed", 10.0, faults))
    assert set(plans) == {"R", "MC", "CV1"}
    machines = {m.name: m for m in cell.machines}
    parsed = {name: parse_faults(cell, machines[name], raw) for name, raw in plans.items()}
    assert parsed["R"].drop == 0.02 and parsed["R"].stalls("grip", 2) and not parsed["R"].stalls("grip", 1)
    assert parsed["MC"].delay == 0.1 and parsed["MC"].delay_s == 0.03
    assert parsed["MC"].failure("process", 1) == "injected"
    assert (parsed["CV1"].babble_period_s, parsed["CV1"].babble_start_s, parsed["CV1"].babble_stop_s) == (
        0.004, 1.0, 1.5)
    assert all(isinstance(p, FaultPlan) and p.seed == 5 for p in parsed.values())
