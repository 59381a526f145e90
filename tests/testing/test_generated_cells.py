"""The promise, on cells nobody wrote by hand: a cell that passes `plcnet check` runs.

Each example is a seed; the generated cell (small: 1-2 robots, 0-2 machining centers) goes
through `plcnet.testing.cellcheck.try_cell`: check every level, run 5 workpieces on the simulated
clock recorded to MCAP, judge routes, faults, holds and the coordination protocols from the
recorded frames; then `plcnet replay --verify` (the command, in this process) on the recording. A
refused cell must be refused as the command line refuses: exit 1 or 2, the file named on the first
line, one line for bad input, no traceback. Most cells must be accepted.
"""

from __future__ import annotations

import contextlib
import io
from pathlib import Path

from hypothesis import Phase, given, settings
from hypothesis import strategies as st

from plcnet.cli import main as plcnet
from plcnet.testing.cellcheck import FAILED, RAN, REFUSED, Outcome, try_cell
from plcnet.testing.cells import Limits, generate_cell, write_cell

EXAMPLES = 12  # longer sweeps: benchmarks/cells.py
LIMITS = Limits.small()


def reproduce(seed: int) -> str:
    folder = f"/tmp/cell{seed}"
    return (f"python -m plcnet.testing.cells {seed} --small -o {folder} && "
            f"plcnet check {folder}/cell.yaml && "
            f"plcnet run {folder}/cell.yaml --clock sim --workpieces 5 --record {folder}/run.mcap && "
            f"plcnet replay {folder}/run.mcap --verify")


def command(*argv: str) -> tuple[int, str]:
    """`plcnet ARGV...` in this process: the exit code and what it printed (stderr first)."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = plcnet(list(argv))
    return code, (err.getvalue() + out.getvalue()).strip()


def refused_as_the_command_line_does(path: Path) -> str | None:
    """Why `plcnet check` does not refuse the cell as it should (None when it does)."""
    code, text = command("check", str(path))
    if code not in (1, 2):
        return f"plcnet check exits {code}"
    if "Traceback" in text:
        return f"plcnet check prints a traceback:\n{text}"
    if code == 2 and len(text.splitlines()) != 1:
        return f"plcnet check exits 2 with {len(text.splitlines())} lines:\n{text}"
    if str(path) not in text.splitlines()[0]:
        return f"plcnet check's first line does not name the file:\n{text}"
    return None


def test_generated_cells_that_pass_check_run(tmp_path: Path) -> None:
    outcomes: list[tuple[int, Outcome]] = []

    @settings(max_examples=EXAMPLES, derandomize=True, deadline=None, database=None,
              phases=(Phase.explicit, Phase.generate))  # a smaller seed is not a simpler cell
    @given(seed=st.integers(min_value=0, max_value=2**31 - 1))
    def one_cell(seed: int) -> None:
        cell = generate_cell(seed, LIMITS)
        path = write_cell(cell, tmp_path / str(seed))
        record = path.with_name("run.mcap")
        outcome = try_cell(path, workpieces=5, record=record, verify=False)
        outcomes.append((seed, outcome))
        context = f"seed {seed} ({cell.shape.summary()})\nreproduce: {reproduce(seed)}"
        assert outcome.verdict != FAILED, f"{outcome.line()}\n{outcome.detail}\n{context}"
        if outcome.verdict == RAN:
            replayed = command("replay", str(record), "--verify")
            assert replayed[0] == 0, f"plcnet replay --verify: {replayed[1]}\n{context}"
        if outcome.verdict == REFUSED:
            wrong = refused_as_the_command_line_does(path)
            assert wrong is None, f"{wrong}\n{context}"

    one_cell()
    refused = [seed for seed, outcome in outcomes if outcome.verdict == REFUSED]
    assert len(outcomes) == EXAMPLES
    assert len(refused) * 2 < len(outcomes), (
        f"{len(refused)} of {len(outcomes)} generated cells refused: "
        + "; ".join(f"{seed}: {o.reason}" for seed, o in outcomes if o.verdict == REFUSED)
    )
