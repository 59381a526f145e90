"""Bugs the fuzzer found, each run again from its shrunk seed.

- `plcnet.testing.restart.restart` opened the restarted controller's bus from the bus name
  alone: on the simulated wire (`plcnet-sim`, each run its own wire) that is a bus of its own,
  so the restarted controller heard nobody and the cell held for good after any restart
  (`plcnet fuzz cells/robot_cell.yaml --seed 0 --faults mixed`: one fault, R killed and
  restarted from its retained state).
"""

from __future__ import annotations

import pytest
from fuzz_cells import PAPER_CELL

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
