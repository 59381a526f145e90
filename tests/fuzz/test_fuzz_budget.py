"""The fixed fuzz budget of the test suite: every seed of it passes every invariant, with faults
that really happened, and the sampled runs' recordings verified by re-execution."""

from __future__ import annotations

from pathlib import Path

import pytest
from fuzz_cells import BUDGET, GENERATED_SEEDS, Budget

from plcnet.fuzz.campaign import Campaign


@pytest.mark.parametrize("budget", BUDGET, ids=[f"{b.cell.stem}-{b.profile}-{b.seeds}" for b in BUDGET])
def test_every_seed_of_the_budget_passes(budget: Budget, tmp_path: Path) -> None:
    said: list[str] = []
    campaign = Campaign([budget.cell], profile=budget.profile, workpieces=budget.workpieces, out=tmp_path,
                        verify_every=budget.verify_every, say=said.append)
    totals = campaign.run(range(budget.seeds))
    assert totals.failed == 0, "\n".join(said)
    assert totals.runs == budget.seeds
    assert sum(totals.injected.values()) > budget.seeds  # faults were injected, not just drawn
    # Every sampled run recorded and verified, whatever its faults (every kind replays).
    assert totals.verified == len(range(0, budget.seeds, budget.verify_every))
    assert list(tmp_path.glob("*.mcap")) == []  # a passing run's recording is not kept


def test_generated_cells_pass_their_seeds(tmp_path: Path) -> None:
    said: list[str] = []
    campaign = Campaign([], generated=True, workpieces=1, out=tmp_path, verify_every=4, say=said.append)
    totals = campaign.run(range(GENERATED_SEEDS))
    assert totals.failed == 0, "\n".join(said)
    assert totals.runs + totals.refused == GENERATED_SEEDS
    assert totals.runs >= GENERATED_SEEDS // 2, totals.refused
