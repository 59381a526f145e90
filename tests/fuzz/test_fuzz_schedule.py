"""Fault schedules: the same seed gives the same schedule, every window inside the fault phase,
a part of one keeps the drawn faults it names, and device faults are valid cell-file fault plans."""

from __future__ import annotations

import pytest
from fuzz_cells import PAPER_CELL

from plcnet.cell import load_cell
from plcnet.devices.faults import FaultPlan, parse_faults
from plcnet.fuzz.inject import device_faults
from plcnet.fuzz.schedule import (
    DEVICE_FRAMES,
    KINDS,
    MAX_FAULTS,
    NOT_REPLAYED,
    PROFILES,
    Fault,
    Schedule,
    draw_schedule,
    parse_keep,
)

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


def test_device_frame_faults_come_in_bursts_as_well_as_steady_rates(cell) -> None:
    schedules = [draw_schedule(cell, seed, "devices", 8.0, CONTROLLERS) for seed in range(60)]
    drawn = [f for s in schedules for f in s.faults if f.kind in DEVICE_FRAMES]
    bursts = [f for f in drawn if f.duration]
    assert bursts and len(bursts) < len(drawn)  # both kinds are drawn
    assert all(f.at > 0.0 and f.end <= 8.0 + 1e-9 for f in bursts)
    for schedule in schedules:  # one regime a device: its fault plan has one window
        for machine in cell.machine_names:
            mine = [f for f in schedule.faults if f.kind in DEVICE_FRAMES and f.target == machine]
            assert len({bool(f.duration) for f in mine}) <= 1, schedule.lines()
    burst = (Fault("device_drop", "R", 2.0, 0.5, 0.8), Fault("device_corrupt", "R", 3.0, 0.25, 0.5))
    plans = device_faults(Schedule(5, "devices", 10.0, burst))
    assert plans["R"]["burst"] == {"start_s": 2.0, "stop_s": 3.25}  # the span of its bursts
    machines = {m.name: m for m in cell.machines}
    plan = parse_faults(cell, machines["R"], plans["R"])
    assert (plan.drop, plan.corrupt, plan.burst_start_s, plan.burst_stop_s) == (0.8, 0.5, 2.0, 3.25)
    assert [plan.frames_at(t) for t in (1.99, 2.0, 3.2, 3.25)] == [False, True, True, False]
    steady = device_faults(Schedule(5, "devices", 10.0, (*burst, Fault("device_drop", "R", rate=0.01))))
    assert "burst" not in steady["R"]  # a steady rate on the device: its faults act throughout


def test_only_cuts_windows_and_keep_words_say_so(cell) -> None:
    schedule = Schedule(1, "rounds", 10.0, (Fault("delay", "R", 2.0, 0.4, 0.9, 0.1, "report"),
                                            Fault("stall", "R", code="grip", nth=1)))
    part = schedule.only([0], [(0, 0.5, 0.75)])
    assert part.faults == (Fault("delay", "R", 2.2, 0.1, 0.9, 0.1, "report"),)
    assert part.keep_text == "0@0.5-0.75"
    assert parse_keep("0@0.5-0.75,1") == ([0, 1], [(0, 0.5, 0.75)])
    assert parse_keep("none") == ([], [])
    with pytest.raises(ValueError, match="window"):
        parse_keep("0@0.8-0.2")
    with pytest.raises(ValueError, match="no window"):
        schedule.only([1], [(1, 0.0, 0.5)])
    assert "report frames delay" in part.lines()[0]
