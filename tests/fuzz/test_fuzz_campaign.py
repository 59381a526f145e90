"""Which cell each seed runs on, and the command a failure prints: run alone, it draws the same
schedule for the same cell (so a seed of a campaign over many cells reproduces by itself)."""

from __future__ import annotations

import gc
import weakref
from pathlib import Path

from fuzz_cells import PAPER_CELL, TWO_ROBOT_CELL

from plcnet.fuzz.campaign import Campaign


def test_each_seed_is_reproduced_by_the_command_it_prints(tmp_path: Path) -> None:
    both = Campaign([PAPER_CELL, TWO_ROBOT_CELL], profile="nodes", out=tmp_path)
    assert [both.target(k).cell.name for k in range(4)] == ["robot_cell", "two_robot_cell"] * 2
    alone = {cell: Campaign([cell], profile="nodes", out=tmp_path) for cell in (PAPER_CELL, TWO_ROBOT_CELL)}
    for seed in range(4):
        target = both.target(seed)
        words = both.command(target, seed, keep=[0]).split()
        assert words[:2] == ["plcnet", "fuzz"] and words[2] == str(target.path)
        assert words[3:] == ["--seed", str(seed), "--faults", "nodes", "--keep", "0"]
        again = alone[target.path].target(seed)
        assert again.schedule(seed, "nodes") == target.schedule(seed, "nodes")


def test_with_generated_cells_every_other_seed_is_a_generated_cell(tmp_path: Path) -> None:
    campaign = Campaign([PAPER_CELL], generated=True, out=tmp_path)
    assert campaign.target(0).generated is None and campaign.target(2).generated is None
    generated = campaign.target(1)
    assert generated is not None and generated.generated == 1
    assert campaign.command(generated, 1).startswith("plcnet fuzz --generated --seed 1 ")
    assert (tmp_path / "cells" / "generated-1" / "cell.yaml").exists()


def test_a_sweep_keeps_only_the_generated_cell_of_the_seed_it_runs(tmp_path: Path) -> None:
    """Each seed of a `--generated` sweep has a cell of its own: the campaign keeps the one it is
    running (and shrinking), not every one it made (a sweep of thousands grew by about 1.3 MB a
    seed)."""
    campaign = Campaign([], generated=True, workpieces=1, out=tmp_path, verify=False)
    seeds = [seed for seed in range(40) if campaign.target(seed) is not None][:2]
    assert len(seeds) == 2
    first = campaign.target(seeds[0])
    assert campaign.target(seeds[0]) is first  # the seed being run: made once
    gone = weakref.ref(first)
    del first
    campaign.target(seeds[1])
    gc.collect()
    assert gone() is None
    again = campaign.target(seeds[0])
    assert again is not None and again.cell.name == f"gen{seeds[0]}"
