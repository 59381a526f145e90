"""Which cell each seed runs on, and the command a failure prints: run alone, it draws the same
schedule for the same cell (so a seed of a campaign over many cells reproduces by itself)."""

from __future__ import annotations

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
