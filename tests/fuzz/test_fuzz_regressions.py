"""Bugs the fuzzer found, each run again from its shrunk seed.

- `plcnet.testing.restart.restart` opened the restarted controller's bus from the bus name
  alone: on the simulated wire (`plcnet-sim`, each run its own wire) that is a bus of its own,
  so the restarted controller heard nobody and the cell held for good after any restart
  (`plcnet fuzz cells/robot_cell.yaml --seed 0 --faults mixed`: one fault, R killed and
  restarted from its retained state).
- The hold oracle took a machine controller killed while the system controller was itself down
  for a hold the cell never made; the restarted system waits for a node it has not heard from
  since it started, as the design says, and fires nothing of it meanwhile (`plcnet fuzz
  cells/robot_cell.yaml --seed 23 --workpieces 1 --keep 0@0-0.5,2@0.4375-0.5`: CV1 killed 6 ms
  into the system's 71 ms restart).
- A device's fault plan has one window for its frame faults, and a burst on a device that also
  had a steady rate was given as a steady rate of the burst's (91 % of its frames corrupt for the
  whole run: a generated cell held for good, `plcnet fuzz --generated --seed 95 --workpieces 1
  --keep 0,3`); a device's frame faults now all take the regime of its first.
- Four, on the two-step line with node faults (`plcnet fuzz cells/two_step_line.yaml --faults
  nodes`, seeds 6, 63, 68 and 87; each passes now):
  - the hold oracle held a machine's fault against the cell while the system was down; the
    restarted system holds on it from its restart, as for a silence (seed 6);
  - two restart windows of one controller overlapped, and the second restarted a running
    controller with no kill before it (the replay refused it); a restart now kills what runs
    (seed 63);
  - a restarted controller's scan grid began, in the replay, at its start rounded to the
    nanosecond; a silence of exactly 3 heartbeats then held in the run and not in the replay.
    The restart's `/snapshot` now has the start as the run's float (seed 68);
  - on the timed wire, a frame sent just before a restart reached the new process, which the
    replay's input view took for a frame never sent (seed 87).
- The hold oracle held R's silence against the cell when the system controller died 0.15 s into
  it, before it had to hold, and came back 30 ms later: the restarted system cannot have seen the
  silence begin either (`plcnet fuzz cells/robot_cell.yaml --seed 196 --faults nodes --keep
  1@0-0.0625,2@0-0.5`).
- A machine controller restarted from its retained state dropped the system's Resync (send your
  reports again) that came while it rejoined, and the round it had reported before its death
  never fired: the cell stopped, not holding (`plcnet fuzz --generated --seed 34 --faults nodes
  --keep 0@0.75-1,1`: the system, then the robot Arm_20, killed and restarted). The ask is kept
  until served, and in the live state of a rotated recording's snapshot.
- Three the replay's new comparisons of a controller's events and of the wire's timing showed,
  each a replay that did otherwise than the run (`plcnet fuzz CELL --faults nodes`):
  - a controller restarted holding logs its retained hold as it starts; the replay scanned there
    first and took the logged event for one the record lacks (two_step_line seed 20);
  - the device replay put a controller's frames on its wire at the recorded nanosecond, not at
    the float the run sent them at: after a late scan (two_step_line seed 52) or a restart (a new
    scan grid), such a frame arbitrated with frames the run's never met. The device replay now
    takes the float the re-executed controller sent at;
  - a frame held back by the injector went on the replay's wire at its nanosecond too, an ulp
    before the devices' statuses of that instant (`tests/fuzz/test_fuzz_wire_fates.py`).
- A Resync (send your reports again) the system sent while its own frames were lost (bus-off)
  was never sent again: it had taken the node's count as the new one, the node never heard the
  ask, and the round waited for good, the cell stopped, not holding (`plcnet fuzz --generated
  --seed 185 --faults nodes --keep 1@0.6875-0.75,3@0.75-1`, `--seed 203 --keep
  0@0.5625-0.625,1@0.5-0.5625,2@0.25-0.3125`). An ask no report answers within two of the
  node's heartbeats is sent again, three times at most.
- The fuzzer's operator reset a node's fault the moment it latched, before the system held on
  it; the hold that followed needed a reset of its own, and three device faults spent the four
  resets a run has (`plcnet fuzz --generated --seed 729 --faults devices --keep 0,1,2`: 0 of 3
  workpieces out, holding). The operator now resets once the cell holds, as the screen shows it.
"""

from __future__ import annotations

from pathlib import Path

import pytest
from fuzz_cells import PAPER_CELL, TWO_STEP_LINE

from plcnet.fuzz import runner
from plcnet.fuzz.campaign import Campaign
from plcnet.fuzz.inject import device_faults
from plcnet.fuzz.invariants import hold_bound
from plcnet.fuzz.runner import prepare, run_schedule


@pytest.fixture(scope="module")
def target():
    return prepare(PAPER_CELL)


def test_a_controller_restarted_on_the_simulated_wire_rejoins_the_cell(target) -> None:
    schedule = target.schedule(0, "mixed")
    assert [f.kind for f in schedule.faults] == ["restart"]
    outcome = run_schedule(target, schedule)
    assert outcome.problems == ()
    assert dict(outcome.injected) == {"killed": 1, "restarted": 1}
    assert outcome.workpieces >= target.workpieces


def test_a_node_killed_while_the_system_restarts_holds_the_cell_from_the_restart(monkeypatch) -> None:
    """CV1 dies while the system is down. The restarted system knew CV1 was up, so it holds on its
    silence within the bound of its restart (it used to wait for CV1 as for a node not up yet)."""
    one = prepare(PAPER_CELL, workpieces=1)
    schedule = one.schedule(23, "mixed").only([0, 2], [(0, 0.0, 0.5), (2, 0.4375, 0.5)])
    assert [(f.kind, f.target) for f in schedule.faults] == [("restart", "CV1"), ("restart", "system")]
    cv1, system = schedule.faults
    assert system.at < cv1.at < system.end < cv1.end  # CV1 dies while the system is down
    seen = {}
    judge = runner.run_problems

    def spy(run, *args, **kwargs):
        waits = run.log.events_of("waiting")
        seen["waiting"] = [e.time for e in waits if e.text == "waiting for CV1 to come up"]
        seen["holds"] = [(e.time, e.text) for e in run.log.events_of("hold")]
        return judge(run, *args, **kwargs)

    monkeypatch.setattr(runner, "run_problems", spy)
    outcome = run_schedule(one, schedule)
    assert outcome.problems == ()
    assert seen["waiting"] == []
    first, text = seen["holds"][0]
    assert system.end <= first <= system.end + hold_bound(one.plan) and "CV1 silent" in text, seen


def test_a_device_burst_beside_a_steady_rate_stays_a_steady_rate(tmp_path: Path) -> None:
    campaign = Campaign([], generated=True, workpieces=1, out=tmp_path, verify=False)
    target = campaign.target(95)
    assert target is not None
    schedule = target.schedule(95, "mixed").only([0, 3])
    duplicate, corrupt = schedule.faults
    assert (duplicate.kind, corrupt.kind) == ("device_duplicate", "device_corrupt")
    assert duplicate.target == corrupt.target
    assert corrupt.duration == 0 and corrupt.rate <= 0.03  # the device's first fault is steady
    assert "burst" not in device_faults(schedule)[corrupt.target]
    assert run_schedule(target, schedule).problems == ()


@pytest.mark.parametrize(("seed", "keep", "windows", "injected"), [
    (6, [0, 1], [(0, 0.0, 0.25), (1, 0.0, 0.0625)], {"killed": 1, "restarted": 1}),
    (63, [0, 1], [], {"killed": 2, "restarted": 2}),
    (68, [0, 1, 2, 3], [], {"killed": 1, "restarted": 1, "silenced": 1}),
    (87, [0, 1, 2], [], {"killed": 2, "restarted": 2}),
])
def test_node_faults_on_the_two_step_line_pass(
    seed: int, keep: list[int], windows, injected, tmp_path: Path
) -> None:
    target = prepare(TWO_STEP_LINE)
    schedule = target.schedule(seed, "nodes").only(keep, windows)
    outcome = run_schedule(target, schedule, record=tmp_path / "run.mcap")
    assert outcome.problems == ()
    assert outcome.verified is True
    assert {k: v for k, v in dict(outcome.injected).items() if k in injected} == injected


def test_a_silence_the_system_died_in_before_it_had_to_hold_counts_from_its_restart(tmp_path: Path) -> None:
    target = prepare(PAPER_CELL)
    schedule = target.schedule(196, "nodes").only([1, 2], [(1, 0.0, 0.0625), (2, 0.0, 0.5)])
    silent, restart = sorted(schedule.faults, key=lambda f: f.kind)  # bus_off, restart
    assert (restart.kind, restart.target, silent.kind, silent.target) == ("restart", "system", "bus_off", "R")
    assert silent.at < restart.at < silent.at + hold_bound(target.plan)  # died before it had to hold
    outcome = run_schedule(target, schedule, record=tmp_path / "run.mcap")
    assert outcome.problems == ()
    assert outcome.verified is True


def test_a_resync_that_comes_while_a_restarted_controller_rejoins_is_served(tmp_path: Path) -> None:
    campaign = Campaign([], generated=True, workpieces=3, out=tmp_path, verify=False)
    target = campaign.target(34)
    assert target is not None
    schedule = target.schedule(34, "nodes").only([0, 1], [(0, 0.75, 1.0)])
    assert [(f.kind, f.target) for f in schedule.faults] == [("restart", "system"), ("restart", "Arm_20")]
    outcome = run_schedule(target, schedule, record=tmp_path / "run.mcap")
    assert outcome.problems == ()
    assert outcome.workpieces >= 3 and outcome.verified is True


@pytest.mark.parametrize(("cell", "seed", "keep"), [
    (TWO_STEP_LINE, 20, [0, 1]),  # system bus-off, then killed and restarted holding
    (TWO_STEP_LINE, 52, [0, 1, 2]),  # MC2's scans late, R1 restarted, system bus-off
    (PAPER_CELL, 78, [0, 1, 2]),  # CV2 bus-off, CV2's device babbling
])
def test_node_faults_whose_replay_did_otherwise_verify(cell: Path, seed: int, keep: list[int],
                                                      tmp_path: Path) -> None:
    target = prepare(cell)
    schedule = target.schedule(seed, "nodes").only(keep)
    outcome = run_schedule(target, schedule, record=tmp_path / "run.mcap")
    assert outcome.problems == ()
    assert outcome.verified is True


@pytest.mark.parametrize(("seed", "keep", "windows"), [
    (185, [1, 3], [(1, 0.6875, 0.75), (3, 0.75, 1.0)]),  # system restarted, then bus-off
    (203, [0, 1, 2], [(0, 0.5625, 0.625), (1, 0.5, 0.5625), (2, 0.25, 0.3125)]),  # three bus-offs
])
def test_a_resync_lost_on_the_bus_is_asked_again(seed: int, keep: list[int], windows, tmp_path: Path) -> None:
    campaign = Campaign([], generated=True, workpieces=3, out=tmp_path, verify=False)
    target = campaign.target(seed)
    assert target is not None
    schedule = target.schedule(seed, "nodes").only(keep, windows)
    assert ("bus_off", "system") in [(f.kind, f.target) for f in schedule.faults]
    outcome = run_schedule(target, schedule, record=tmp_path / "run.mcap")
    assert outcome.problems == ()
    assert outcome.workpieces >= 3 and outcome.verified is True


def test_a_device_fault_is_reset_once_the_cell_holds_on_it(tmp_path: Path) -> None:
    campaign = Campaign([], generated=True, workpieces=3, out=tmp_path, verify=False)
    target = campaign.target(729)
    assert target is not None
    schedule = target.schedule(729, "devices").only([0, 1, 2])
    assert [f.kind for f in schedule.faults] == ["fail"] * 3  # three commands fail
    outcome = run_schedule(target, schedule, record=tmp_path / "run.mcap")
    assert outcome.problems == ()
    assert outcome.resets == 3  # one for each fault: its hold
    assert outcome.workpieces >= 3 and outcome.verified is True
