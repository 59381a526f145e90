"""The cells of the runtime tests, and copies of them with other timings written for a test."""

from __future__ import annotations

from pathlib import Path

from plcnet.testing.cell_copy import cell_copy

ROOT = Path(__file__).resolve().parents[2]
ROBOT_CELL = ROOT / "cells" / "robot_cell.yaml"
TWO_ROBOT_CELL = ROOT / "cells" / "two_robot_cell.yaml"
TABLE1 = ROOT / "cells" / "paper" / "table1.yaml"

# S12 -> R -> S32 -> R -> S41 -> out: CV1 to the robot, into MC, back to the robot, onto CV2.
PAPER_PATH = ("S12", "R", "S32", "R", "S41", "out")

__all__ = ["PAPER_PATH", "ROBOT_CELL", "TABLE1", "TWO_ROBOT_CELL", "cell_copy"]
