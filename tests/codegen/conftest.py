"""The generated C controllers of a cell, built once per session and shared by the codegen tests."""

from __future__ import annotations

import subprocess
from collections.abc import Callable
from pathlib import Path

import pytest

from plcnet.cli import main


@pytest.fixture(scope="session")
def c_programs(tmp_path_factory: pytest.TempPathFactory) -> Callable[[Path], Path]:
    """`c_programs(CELL)`: the folder of `plcnet codegen CELL` after `make`, one program per
    controller, named as the controller (built the first time a cell is asked for)."""
    built: dict[Path, Path] = {}

    def build(cell: Path) -> Path:
        if cell not in built:
            out = tmp_path_factory.mktemp(f"c_{cell.stem}") / "c"
            assert main(["codegen", str(cell), "-o", str(out)]) == 0
            done = subprocess.run(["make", "-s", "-j2", "-C", str(out)], capture_output=True,
                                  text=True, check=False)
            assert done.returncode == 0, done.stderr
            built[cell] = out
        return built[cell]

    return build
