"""The HIL checks find what they look for: partial, doubled and late global firings, firing
sequences that are not, workpieces off their path, and frames hurt by a faulty port."""

from __future__ import annotations

from collections import Counter

from runtime_cells import PAPER_PATH, ROBOT_CELL, TABLE1

from plcnet.devices.plant import Plant
from plcnet.net.formats import load_net
from plcnet.runtime.runlog import FiringRecord, RunLog
from plcnet.testing.hil import (
    HilCell,
    coordination_floor,
    firing_sequence_problem,
    global_firing_problems,
    inject_port_faults,
    path_problems,
    plan_of,
)

PLAN = plan_of(ROBOT_CELL)


def log_of(*firings: tuple[float, str, str, str | None]) -> RunLog:
    log = RunLog()
    log.firings.extend(FiringRecord(t, node, name, gid, frozenset()) for t, node, name, gid in firings)
    return log


def g1(t: float, cv1: float | None) -> list[tuple[float, str, str, str | None]]:
    parts = [(t, "system", "1", "G1")]
    return parts + ([(cv1, "CV1", "G1", "G1")] if cv1 is not None else [])


def test_whole_coordinated_firings_pass_and_partial_late_or_doubled_ones_do_not() -> None:
    assert global_firing_problems(log_of(*g1(1.0, 1.0), *g1(2.0, 2.0)), PLAN) == []
    partial = global_firing_problems(log_of(*g1(1.0, 1.0), *g1(2.0, None)), PLAN)
    assert partial == ["G1 CV1: 2 firings, 1 part firings"]
    assert global_firing_problems(log_of(*g1(1.0, 1.0), *g1(2.0, None)), PLAN, allow_in_flight=True) == []
    doubled = log_of(*g1(1.0, 1.0), (1.5, "CV1", "G1", "G1"))
    assert global_firing_problems(doubled, PLAN) == ["G1 CV1: 1 firings, 2 part firings"]
    late = log_of(*g1(1.0, 1.01))
    assert global_firing_problems(late, PLAN) == ["G1: firing 1 at 1.000, CV1's part at 1.010"]
    assert global_firing_problems(late, PLAN, within=0.01) == []
    assert global_firing_problems(late, PLAN, timed=False) == []
    wrong = log_of((1.0, "system", "1", "G1"), (1.0, "CV1", "G2", "G1"))
    assert global_firing_problems(wrong, PLAN) == ["G1: CV1 fired ['G2'] as its part"]


def test_direct_firings_must_alternate_responder_then_initiator() -> None:
    good = log_of((1.0, "MC", "G8", "G8"), (1.01, "R", "G8", "G8"))
    assert global_firing_problems(good, PLAN) == []
    initiator_first = log_of((1.0, "R", "G8", "G8"))
    assert global_firing_problems(initiator_first, PLAN) == [
        "G8 (direct) R after MC: 0 firings, 1 part firings"]
    twice = log_of((1.0, "MC", "G8", "G8"), (1.01, "R", "G8", "G8"), (1.02, "R", "G8", "G8"))
    assert global_firing_problems(twice, PLAN) != []


def test_firing_sequences_of_table_1() -> None:
    table1 = load_net(TABLE1)
    assert firing_sequence_problem(["1", "2", "3", "1", "4", "5", "2", "6"], table1) is None  # Table 2
    assert firing_sequence_problem(["1", "3"], table1) == "step 2: 3 not fireable in marking {1,8,9}"


def test_paths_and_conservation(hil_cell) -> None:
    cell: HilCell = hil_cell(ROBOT_CELL)
    assert cell.run_workpieces(1, timeout=30.0)
    plant: Plant = cell.plant
    assert path_problems(plant, PAPER_PATH) == []
    assert path_problems(plant, ("S12", "out")) == [f"workpiece 1: {' -> '.join(PAPER_PATH)}"]
    plant.created += 1  # a part made from nothing
    assert path_problems(plant, PAPER_PATH)[-1].startswith("conservation")


def test_a_faulty_port_drops_repeats_and_damages_what_it_sends(hil_cell) -> None:
    cell: HilCell = hil_cell(ROBOT_CELL)
    monitor = cell.monitor()
    system = cell.run.controllers["system"]
    port = inject_port_faults(system, drop=0.3, duplicate=0.3, corrupt=0.3, seed=2)
    cell.run_for(3.0)
    assert all(port.faults[k] > 0 for k in ("dropped", "duplicated", "corrupted"))
    beats = [s for s in monitor.seen if getattr(s.item, "name", None) == "SYS_Heartbeat"]
    assert 0 < len(beats) < 31  # lost ones are missing (3 s of heartbeats every 0.1 s: 31)
    assert monitor.rejected["bad_crc"] > 0 and monitor.rejected["repeated_counter"] > 0


def test_the_frame_floor_of_a_firing() -> None:
    # G2: CV1, R and MC report, the system fires: 4 frames; G8 (direct): request and reply.
    assert coordination_floor(PLAN, Counter({"G2": 1})) == 4
    assert coordination_floor(PLAN, Counter({"G8": 3})) == 6
