"""Benchmark: the promise "a cell that passes `plcnet check` runs", swept over generated cells.

Run: `python benchmarks/cells.py [--cells N] [--start SEED] [--small] [--workpieces W]`. Each seed
from SEED on gives a cell (`plcnet.testing.cells`, 1-4 robots, 0-4 machining centers; `--small`:
the test suite's 1-2 and 0-2), which goes through `plcnet.testing.cellcheck.try_cell`: the rule
book, refinement and every level's check, then W workpieces on the simulated clock recorded to
MCAP, routes, faults, holds, the coordination protocols from the recorded frames, and `replay
--verify`. It prints, in one process:

- the baseline: the paper's cell (cells/robot_cell.yaml) through the same harness;
- designed (accepted by check) / ran clean / refused, by reason / failed, by reason, with seeds
  (the goal: 0 failed among the accepted);
- the largest detailed net (reachable markings) and its seed;
- design + check time per cell against the number of machines, as a ratio to the baseline's.

`--jsonl FILE` also writes one JSON line per cell; `--keep DIR` keeps every cell's folder (cell
file and recording) there, otherwise only the failed ones are kept, in a temporary folder.
"""

from __future__ import annotations

import argparse
import json
import shutil
import statistics
import sys
import tempfile
import time
from collections import Counter, defaultdict
from pathlib import Path

from plcnet.testing.cellcheck import FAILED, RAN, REFUSED, Outcome, try_cell
from plcnet.testing.cells import Limits, generate_cell, write_cell

ROOT = Path(__file__).resolve().parents[1]
PAPER_CELL = ROOT / "cells" / "robot_cell.yaml"


def baseline(folder: Path, workpieces: int) -> Outcome:
    """The paper's cell through the harness, once to warm up (imports, first analysis), once timed."""
    try_cell(PAPER_CELL, workpieces=1, record=folder / "warm-up.mcap", verify=False)
    outcome = try_cell(PAPER_CELL, workpieces=workpieces, record=folder / "robot_cell.mcap")
    print(f"baseline: the paper's cell: {outcome.line()}, {outcome.states} states, "
          f"design {outcome.design_s * 1e3:.0f} ms + check {outcome.check_s * 1e3:.0f} ms, "
          f"run {outcome.run_s:.2f} s wall for {outcome.simulated_s:.1f} s simulated")
    return outcome


def sweep(start: int, cells: int, limits: Limits, workpieces: int, folder: Path, keep: bool,
          jsonl: Path | None) -> list[tuple[int, str, Outcome]]:
    results: list[tuple[int, str, Outcome]] = []
    out = jsonl.open("w", encoding="utf-8") if jsonl else None
    try:
        for seed in range(start, start + cells):
            cell = generate_cell(seed, limits)
            path = write_cell(cell, folder / str(seed))
            outcome = try_cell(path, workpieces=workpieces)
            results.append((seed, cell.shape.summary(), outcome))
            mark = {RAN: ".", REFUSED: "r", FAILED: "F"}[outcome.verdict]
            print(mark, end="\n" if len(results) % 50 == 0 else "", flush=True)
            if out is not None:
                out.write(json.dumps({
                    "seed": seed, "verdict": outcome.verdict, "stage": outcome.stage,
                    "reason": outcome.reason, "detail": outcome.detail.splitlines()[:3],
                    "machines": outcome.machines, "states": outcome.states,
                    "design_s": outcome.design_s, "check_s": outcome.check_s, "run_s": outcome.run_s,
                    "simulated_s": outcome.simulated_s, "shape": cell.shape.summary(),
                }) + "\n")
                out.flush()
            if not keep and outcome.verdict != FAILED:
                shutil.rmtree(path.parent, ignore_errors=True)
    finally:
        if out is not None:
            out.close()
    print()
    return results


def by_reason(results: list[tuple[int, str, Outcome]], verdict: str) -> None:
    groups: dict[str, list[int]] = defaultdict(list)
    for seed, _, outcome in results:
        if outcome.verdict == verdict:
            groups[outcome.reason].append(seed)
    for reason, seeds in sorted(groups.items(), key=lambda item: -len(item[1])):
        shown = ", ".join(map(str, seeds[:8])) + (", ..." if len(seeds) > 8 else "")
        print(f"    {len(seeds):4d}  {reason}  (seeds {shown})")


def report(results: list[tuple[int, str, Outcome]], base: Outcome, folder: Path, wall_s: float) -> int:
    counts = Counter(outcome.verdict for _, _, outcome in results)
    accepted = counts[RAN] + counts[FAILED]
    print(f"{len(results)} cells in {wall_s:.0f} s: designed {accepted}, ran clean {counts[RAN]}, "
          f"refused {counts[REFUSED]}, failed {counts[FAILED]}")
    if counts[REFUSED]:
        print("  refused, by reason:")
        by_reason(results, REFUSED)
    if counts[FAILED]:
        print(f"  failed, by reason (cells kept in {folder}):")
        by_reason(results, FAILED)
    print(f"  goal: 0 failed among the accepted: {counts[FAILED]} of {accepted}"
          + ("" if counts[FAILED] else " - met"))
    sized = [(o.states, seed, shape) for seed, shape, o in results if o.states is not None]
    if sized:
        states, seed, shape = max(sized)
        print(f"largest detailed net: {states} states, seed {seed} ({shape})")
    base_ms = (base.design_s + base.check_s) * 1e3
    print(f"design + check time per cell by machines (baseline: the paper's cell, 4 machines, "
          f"{base_ms:.0f} ms); run: wall s of the recorded run, accepted cells")
    print("  machines  cells  mean ms  max ms  mean/baseline  mean states  mean run s")
    table: dict[int, list[Outcome]] = defaultdict(list)
    for _, _, outcome in results:
        if outcome.states is not None:
            table[outcome.machines].append(outcome)
    for machines in sorted(table):
        rows = table[machines]
        times = [(o.design_s + o.check_s) * 1e3 for o in rows]
        runs = [o.run_s for o in rows if o.run_s]
        states = statistics.mean(o.states or 0 for o in rows)
        print(f"  {machines:8d}  {len(rows):5d}  {statistics.mean(times):7.0f}  {max(times):6.0f}  "
              f"{statistics.mean(times) / base_ms:12.2f}x  {states:11.0f}"
              f"  {statistics.mean(runs) if runs else 0:10.2f}")
    return 1 if counts[FAILED] else 0


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cells", type=int, default=300, metavar="N")
    parser.add_argument("--start", type=int, default=0, metavar="SEED")
    parser.add_argument("--small", action="store_true", help="the test suite's limits (1-2 robots, 0-2 MCs)")
    parser.add_argument("--no-faults", action="store_true", help="no frame faults on the devices")
    parser.add_argument("--workpieces", type=int, default=5, metavar="W")
    parser.add_argument("--keep", metavar="DIR", help="keep every cell's folder here")
    parser.add_argument("--jsonl", metavar="FILE", help="one JSON line per cell")
    args = parser.parse_args()
    limits = Limits.small() if args.small else Limits()
    if args.no_faults:
        limits = limits.but(faults=False)
    folder = Path(args.keep) if args.keep else Path(tempfile.mkdtemp(prefix="plcnet-cells-"))
    folder.mkdir(parents=True, exist_ok=True)
    base = baseline(folder, args.workpieces)
    started = time.perf_counter()
    results = sweep(args.start, args.cells, limits, args.workpieces, folder, bool(args.keep),
                    Path(args.jsonl) if args.jsonl else None)
    return report(results, base, folder, time.perf_counter() - started)


if __name__ == "__main__":
    sys.exit(main())
