"""The paper's cell on the simulated clock: 100 workpieces, every global transition whole, the
conceptual net's firings a firing sequence of Table 1, every workpiece along the paper's path."""

from __future__ import annotations

import itertools
from collections import Counter
from collections.abc import Iterator

import pytest
from runtime_cells import PAPER_PATH, ROBOT_CELL, TABLE1

from plcnet.control.plan import SYSTEM, Via
from plcnet.net.formats import load_net
from plcnet.testing.hil import (
    HilCell,
    fire_times,
    firing_sequence_problem,
    global_firing_problems,
    in_flight,
    path_problems,
    start_cell,
)

WORKPIECES = 100


@pytest.fixture(scope="module")
def hundred() -> Iterator[HilCell]:
    with start_cell(ROBOT_CELL, clock="sim") as cell:
        assert cell.run_workpieces(WORKPIECES, timeout=WORKPIECES * 30.0), cell.plant.where()
        # The last workpiece is out when CV2 stops; G6 (end of carrying out) fires after that.
        assert cell.run_until(lambda: len(fire_times(cell.log).get("G6", ())) >= WORKPIECES, 5.0)
        assert cell.settle(), in_flight(cell.log, cell.plan)
        yield cell


def test_a_hundred_workpieces_come_out_without_a_fault(hundred: HilCell) -> None:
    assert hundred.plant.out_count() >= WORKPIECES
    assert hundred.faults() == []
    assert hundred.holds() == []
    assert hundred.run.system is not None and hundred.run.system.hold_reason is None


def test_every_workpiece_goes_cv1_robot_mc_robot_cv2(hundred: HilCell) -> None:
    paths = hundred.paths()
    assert len(paths) >= WORKPIECES
    assert path_problems(hundred.plant, PAPER_PATH) == []


def test_no_global_transition_fires_partially_or_twice(hundred: HilCell) -> None:
    # Every part once per firing: the responder then the initiator for the direct ones, every
    # machine participant within its own scan cycle of the Fire for the coordinated ones.
    cycle = max(c.cycle_s for c in hundred.plan.controllers)
    assert global_firing_problems(hundred.log, hundred.plan, within=cycle) == []
    fires = fire_times(hundred.log)
    for spec in hundred.plan.globals:
        if spec.via is Via.COORDINATOR:
            assert len(fires[spec.gid]) >= WORKPIECES, spec.gid
        else:
            parts = [f for f in hundred.log.firings if f.gid == spec.gid]
            assert Counter(f.node for f in parts) == {m: len(parts) // 2 for m in spec.machines}
            assert len(parts) // 2 >= WORKPIECES


def test_coordinated_parts_fire_in_the_scan_of_the_fire(hundred: HilCell) -> None:
    """The paper: the transitions of a global transition fire simultaneously. On the simulated
    clock every participant's part has the very time of the Fire."""
    assert global_firing_problems(hundred.log, hundred.plan, within=0.0) == []


def test_the_conceptual_firings_are_a_firing_sequence_of_table_1(hundred: HilCell) -> None:
    sequence = hundred.conceptual_sequence()
    assert set(sequence) == {"1", "2", "3", "4", "5", "6"}
    assert Counter(sequence)["6"] >= WORKPIECES
    assert firing_sequence_problem(sequence, load_net(TABLE1)) is None
    # Each system firing is the system's part of the global transition it is logged with.
    parts = {g.gid: g.part(SYSTEM) for g in hundred.plan.globals if SYSTEM in g.participants}
    assert all(parts[f.gid] == f.transition for f in hundred.log.firings_of(SYSTEM))


def test_the_robot_alternates_loading_and_unloading_once_the_line_is_full(hundred: HilCell) -> None:
    # Priority unload > load: after the first load, R never loads twice without unloading.
    robot = [f.gid for f in hundred.log.firings_of("R") if f.gid in ("G2", "G4")]
    assert robot[0] == "G2"
    assert all(a != b for a, b in itertools.pairwise(robot)), robot[:20]
