"""The cells the fuzz tests run, prepared once per module that asks (a design and a clean run)."""

from __future__ import annotations

from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
PAPER_CELL = ROOT / "cells" / "robot_cell.yaml"  # the paper's cell (Fig. 1)
TWO_ROBOT_CELL = ROOT / "cells" / "two_robot_cell.yaml"

# The fixed, seeded budget of the test suite: (cell, fault profile, seeds 0..N-1). Chosen to
# keep the fuzz tests near a minute on a 2-CPU machine (~0.4 s a run, ~1.5 s recorded and
# verified); the broken-rule tests find their bugs within the paper cell's "rounds" seeds.
BUDGET = (
    (PAPER_CELL, "mixed", 8),
    (PAPER_CELL, "rounds", 6),
    (TWO_ROBOT_CELL, "mixed", 2),
)
GENERATED_SEEDS = 2  # generated cells (those the design accepts), one run each, "mixed"
