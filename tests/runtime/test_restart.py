"""A controller that dies and is started again rejoins the cell from its retained state.

Why: a PLC in production survives the restart of one controller (a watchdog reset, a crash, an
update). In one process on the simulated clock a restart throws the controller object away, so
nothing of it survives but the document it retained (as JSON gives it back), and a new one is
built from the plan (`plcnet.testing.restart`). Seeded random moments: any controller, the
system too, killed mid-whatever; an operator resets once it is back. The cell must finish every
workpiece along its route, no global transition half-fired or fired twice, and a held cell must
be quiet: no Fire sent again more than REFIRE_LIMIT times.
"""

from __future__ import annotations

import random
from collections import Counter

import pytest
from runtime_cells import PAPER_PATH, ROBOT_CELL

from plcnet.control.system import REFIRE_LIMIT
from plcnet.testing.hil import global_firing_problems, path_problems, start_cell
from plcnet.testing.oracles import route_problems
from plcnet.testing.restart import MemoryRetain, kill, restart, retain_all

WORKPIECES = 4
CONTROLLERS = ("system", "CV1", "R", "MC", "CV2")


def refires_per_fire(cell) -> Counter[str]:
    """How often each Fire went out again, per node it was meant for."""
    return Counter(e.text for e in cell.log.events_of("refire"))


@pytest.mark.parametrize("seed", range(20))
def test_a_controller_killed_at_a_random_moment_rejoins_and_the_cell_finishes(seed: int) -> None:
    rng = random.Random(seed)
    victim = CONTROLLERS[seed % len(CONTROLLERS)]
    kill_at, down = rng.uniform(1.0, 30.0), rng.uniform(0.1, 3.0)
    with start_cell(ROBOT_CELL) as cell:
        sinks = retain_all(cell.run)
        assert cell.run_until(lambda: cell.now >= kill_at, timeout=kill_at + 1)
        before = cell.run.controllers[victim].snapshot()
        kill(cell.run, victim)
        cell.run_for(down)
        node = restart(cell.run, victim, sinks[victim])
        assert node.restored and node.starts == 1
        assert node.engine.marking == before.marking  # it goes on from where it was
        # The operator resets once the node is back (the hold of its silence needs a reset).
        cell.run_for(1.0)
        if cell.holding():
            cell.reset()
            assert cell.run_until(lambda: not cell.holding(), timeout=5.0), cell.holds()
        assert cell.run_workpieces(WORKPIECES, timeout=400.0), (victim, kill_at, cell.where())
        assert not cell.holding(), cell.holds()
        assert cell.faults() == []
        assert route_problems(cell.plant) == []
        assert path_problems(cell.plant, PAPER_PATH) == []
        assert global_firing_problems(cell.log, cell.plan, allow_in_flight=True, timed=False) == []
        assert all(n <= REFIRE_LIMIT for n in refires_per_fire(cell).values())
        assert any(e.node == victim for e in cell.log.events_of("rejoin")) or victim == "system"


def test_every_controller_killed_at_once_comes_back_from_its_retained_state() -> None:
    """A power cut of the controllers (the machines keep their state): all restart, no reset."""
    with start_cell(ROBOT_CELL) as cell:
        sinks = retain_all(cell.run)
        assert cell.run_until(lambda: cell.now >= 17.3, timeout=20)
        for name in CONTROLLERS:
            kill(cell.run, name)
        cell.run_for(2.0)
        for name in CONTROLLERS:
            restart(cell.run, name, sinks[name])
        assert cell.run_workpieces(WORKPIECES, timeout=400.0), cell.where()
        assert cell.faults() == []
        assert route_problems(cell.plant) == [] and path_problems(cell.plant, PAPER_PATH) == []
        assert global_firing_problems(cell.log, cell.plan, allow_in_flight=True, timed=False) == []


def test_a_controller_restarted_without_its_state_holds_the_cell_until_it_is_homed() -> None:
    """R loses its state file mid-run: its robot is away from rest, so R faults (not_at_rest) and
    says what to do; no reset clears it."""
    with start_cell(ROBOT_CELL) as cell:
        retain_all(cell.run)
        robot = cell.run.emulator.firmware("R")  # type: ignore[union-attr]
        assert cell.run_until(lambda: robot.flags().get("Holding") == 1, timeout=60)
        kill(cell.run, "R")
        cell.run_for(0.5)
        node = restart(cell.run, "R", MemoryRetain())
        cell.run_for(1.0)
        assert node.faults, node.snapshot()
        assert "plcnet home" in node.faults[0] and "R" in node.faults[0]
        cell.reset()
        cell.run_for(2.0)
        assert cell.holding()


def test_a_restarted_system_without_its_state_holds_instead_of_firing_rounds_it_forgot() -> None:
    with start_cell(ROBOT_CELL) as cell:
        retain_all(cell.run)
        assert cell.run_until(lambda: cell.run.machine("R").fires_done >= 2, timeout=60)
        kill(cell.run, "system")
        cell.run_for(0.5)
        restart(cell.run, "system", MemoryRetain())
        cell.run_for(2.0)
        assert cell.holding()
        assert any("no longer match" in text for _, text in cell.holds()), cell.holds()
        cell.reset()
        cell.run_for(2.0)
        assert cell.holding()


def test_a_restarted_system_holds_on_a_machine_that_died_while_it_was_down() -> None:
    """The system and R die together; only the system comes back. R was up before, so the
    restarted system holds on its silence instead of waiting for it to come up; R back and a
    reset, the cell finishes."""
    with start_cell(ROBOT_CELL) as cell:
        sinks = retain_all(cell.run)
        assert cell.run_until(lambda: cell.run.machine("R").fires_done >= 2, timeout=60)
        kill(cell.run, "system")
        kill(cell.run, "R")
        cell.run_for(0.5)
        system = restart(cell.run, "system", sinks["system"])
        cell.run_for(4 * system.heartbeat_s)
        assert cell.holding()
        assert any("R silent" in text and "restarted" in text for _, text in cell.holds()), cell.holds()
        assert not any(e.node == "system" and "R" in e.text for e in cell.log.events_of("waiting"))
        restart(cell.run, "R", sinks["R"])
        cell.run_for(1.0)
        cell.reset()
        assert cell.run_until(lambda: not cell.holding(), timeout=5.0), cell.holds()
        assert cell.run_workpieces(WORKPIECES, timeout=400.0), cell.where()
        assert global_firing_problems(cell.log, cell.plan, allow_in_flight=True, timed=False) == []


def test_generated_cells_survive_a_controller_restart(tmp_path) -> None:
    """The same on cells nobody wrote by hand (seeded): every cell the design accepts finishes its
    workpieces along their route after any one of its controllers was killed and restarted."""
    from plcnet.design.refine import RefinementError
    from plcnet.errors import InputError
    from plcnet.testing.cells import Limits, generate_cell, write_cell

    tried = 0
    for seed in range(12):
        rng = random.Random(seed)
        path = write_cell(generate_cell(seed, Limits.small()), tmp_path / str(seed))
        try:
            cell = start_cell(path)
        except (InputError, RefinementError):
            continue  # refused by the design: nothing to run
        with cell:
            tried += 1
            victim = rng.choice(cell.plan.names)
            sinks = retain_all(cell.run)
            kill_at = rng.uniform(1.0, 20.0)
            cell.run_for(kill_at)
            kill(cell.run, victim)
            cell.run_for(rng.uniform(0.1, 2.0))
            restart(cell.run, victim, sinks[victim])
            cell.run_for(1.0)
            if cell.holding():
                cell.reset()
                cell.run_for(2.0)
            context = f"seed {seed}, {victim} killed at {kill_at:.2f} s"
            assert cell.run_workpieces(3, timeout=900.0), (context, cell.where(), cell.holds())
            assert cell.faults() == [], context
            assert route_problems(cell.plant) == [], context
            assert global_firing_problems(cell.log, cell.plan, allow_in_flight=True, timed=False) == []
    assert tried >= 6


def test_a_machine_that_contradicts_the_retained_state_is_a_fault_naming_both_sides() -> None:
    with start_cell(ROBOT_CELL) as cell:
        sinks = retain_all(cell.run)
        assert cell.run_until(lambda: cell.run.machine("R").completed_seq >= 1, timeout=60)
        assert cell.run_until(lambda: cell.run.machine("R").completed_seq
                              == cell.run.machine("R").command_seq, timeout=60)
        kill(cell.run, "R")
        state = sinks["R"].state
        assert state is not None
        where = state["actuated"]["Position"]
        elsewhere = next(p for p in ("S11", "S31", "S41") if p != where)
        state["actuated"]["Position"] = elsewhere  # what R believes; the robot is at `where`
        node = restart(cell.run, "R", sinks["R"])
        cell.run_for(0.5)
        assert node.faults, node.snapshot()
        text = node.faults[0]
        assert f"Position {elsewhere}" in text and f"Position {where}" in text, text
        (fault,) = [e for e in cell.log.events_of("fault") if e.node == "R"]
        assert dict(fault.fields)["code"] == "mismatch"
