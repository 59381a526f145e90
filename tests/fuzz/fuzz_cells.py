"""The cells the fuzz tests run, prepared once per module that asks (a design and a clean run)."""

from __future__ import annotations

from pathlib import Path
from typing import NamedTuple

ROOT = Path(__file__).resolve().parents[2]
PAPER_CELL = ROOT / "cells" / "robot_cell.yaml"  # the paper's cell (Fig. 1)
TWO_ROBOT_CELL = ROOT / "cells" / "two_robot_cell.yaml"
TWO_STEP_LINE = ROOT / "cells" / "two_step_line.yaml"


class Budget(NamedTuple):
    """Seeds 0..seeds-1 of one cell and profile, each run bringing out `workpieces`; every
    `verify_every`-th seed's run recorded and `replay --verify`'d where its faults replay."""

    cell: Path
    profile: str
    seeds: int
    workpieces: int
    verify_every: int


# The fixed, seeded budget of the test suite (81 seeds, were 18; the fuzz tests took 64 s of CPU
# against 59 s before, measured back to back on a quiet machine). Most seeds run one workpiece
# (faults for 60 % of its clean time, then liveness: ~0.24 s a run, where three took ~0.5 s) and a
# sample is recorded and verified (~1.5 s each); the "rounds" seeds run three workpieces, so that a
# round comes again after the one a fault crossed, and the broken-rule tests find their bugs
# within them (at seed 2). Every fault kind replays now, so every sampled run is verified: 5 runs
# (were 2 of a larger sample), the "rounds" sample one seed at three workpieces; with the wire-fate
# tests the fuzz tests took 21 s more CPU than before them, measured side by side on a loaded
# machine, before the paper cell's sample was halved.
BUDGET = (
    Budget(PAPER_CELL, "mixed", 64, 1, 32),
    Budget(PAPER_CELL, "rounds", 3, 3, 3),
    Budget(TWO_ROBOT_CELL, "mixed", 10, 1, 8),
)
GENERATED_SEEDS = 4  # generated cells (those the design accepts), one run each, "mixed", 1 workpiece
