"""The fixed fuzz budget of the test suite: every seed of it passes every invariant, with faults
that really happened, and the replayable runs' recordings verified by re-execution."""

from __future__ import annotations

from pathlib import Path

import pytest
from fuzz_cells import BUDGET, GENERATED_SEEDS, PAPER_CELL

from plcnet.fuzz.campaign import Campaign


@pytest.mark.parametrize(("cell", "profile", "seeds"), BUDGET,
                         ids=[f"{c.stem}-{p}-{n}" for c, p, n in BUDGET])
def test_every_seed_of_the_budget_passes(cell: Path, profile: str, seeds: int, tmp_path: Path) -> None:
    said: list[str] = []
    campaign = Campaign([cell], profile=profile, out=tmp_path, say=said.append)
    totals = campaign.run(range(seeds))
    assert totals.failed == 0, "\n".join(said)
    assert totals.runs == seeds
    assert sum(totals.injected.values()) > seeds  # faults were injected, not just drawn
    if profile == "mixed" and cell == PAPER_CELL:
        assert totals.verified > 0  # the replayable runs were recorded and verified
    assert list(tmp_path.glob("*.mcap")) == []  # a passing run's recording is not kept


def test_generated_cells_pass_their_seeds(tmp_path: Path) -> None:
    said: list[str] = []
    campaign = Campaign([], generated=True, out=tmp_path, say=said.append)
    totals = campaign.run(range(GENERATED_SEEDS))
    assert totals.failed == 0, "\n".join(said)
    assert totals.runs + totals.refused == GENERATED_SEEDS
    assert totals.runs >= GENERATED_SEEDS // 2, totals.refused
