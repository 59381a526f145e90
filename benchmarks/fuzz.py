"""Benchmark: how fast `plcnet fuzz` runs, against the same cell run without faults.

Run: `python benchmarks/fuzz.py [--seeds N] [--profile P] [--workpieces W] [--exhaustive] [CELL]`
(default: the paper's cell, 40 seeds, "mixed", 3 workpieces; the test suite's budget runs most
seeds at 1). It prints, in one process:

- baseline: the cell run clean (no schedule, no injector, unrecorded) as many times as there are
  seeds: runs per second and simulated hours per wall minute;
- fuzz: the seeds' schedules run and judged (no recording): the same figures, the ratio of its
  runs per second to the baseline's (the price of the faults, the resets and the invariants),
  the faults injected and the runs that failed;
- fuzz, rounds: the "rounds" profile (every frame fault aimed at a coordination round), and how
  many of its runs the wire shows a Report of an earlier round reaching the coordinator in (a
  refire: harmless with the rule as it is, a bug if taken for the next round);
- fuzz, recorded: the replayable runs ("replayable" profile) recorded and `replay --verify`'d;
- with `--exhaustive`: every lost/duplicated frame pattern of every global transition's first
  round (164 for the paper's cell), how many per global transition, and its runs per second.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from collections import Counter
from pathlib import Path

from plcnet.fuzz.exhaustive import all_patterns, pattern_counts, run_pattern
from plcnet.fuzz.runner import WORKPIECES, Outcome, Target, prepare, run_schedule
from plcnet.runtime.cellrun import CellRun
from plcnet.testing.cellcheck import time_limit

PAPER_CELL = Path(__file__).resolve().parents[1] / "cells" / "robot_cell.yaml"


def line(name: str, runs: int, simulated_s: float, wall_s: float, base: float | None = None) -> float:
    rate = runs / wall_s
    hours_per_minute = simulated_s / 3600 / (wall_s / 60)
    ratio = f", {rate / base:.2f}x the baseline's runs/s" if base else ""
    print(f"{name:>16}: {runs} runs in {wall_s:.2f} s: {rate:.2f} runs/s, "
          f"{hours_per_minute:.3f} simulated h per wall minute{ratio}")
    return rate


def baseline(target: Target, runs: int) -> float:
    simulated = 0.0
    started = time.perf_counter()
    for _ in range(runs):
        with CellRun(target.plan, bus=None, clock="sim", database=target.database) as run:
            run.run(workpieces=target.workpieces, until=time_limit(target.cell, target.workpieces))
            simulated += run.scheduler.now()
    return line("baseline", runs, simulated, time.perf_counter() - started)


def fuzz(target: Target, seeds: int, profile: str, base: float, folder: Path | None) -> None:
    outcomes: list[Outcome] = []
    refired = 0
    started = time.perf_counter()
    for seed in range(seeds):
        schedule = target.schedule(seed, profile)
        record = folder / f"{seed}.mcap" if folder is not None else None
        refires = _Refires()
        outcomes.append(run_schedule(target, schedule, record, setup=refires.watch))
        refired += refires.seen > 0
    wall = time.perf_counter() - started
    name = "fuzz" if folder is None else "fuzz, recorded"
    if profile == "rounds":
        name = "fuzz, rounds"
    line(name, seeds, sum(o.simulated_s for o in outcomes), wall, base)
    injected: Counter[str] = Counter()
    for outcome in outcomes:
        injected.update(dict(outcome.injected))
    failed = sum(o.failed for o in outcomes)
    verified = sum(bool(o.verified) for o in outcomes)
    print(f"{'':>16}  profile {profile}: {sum(injected.values())} faults injected, {failed} failed"
          + (f", {verified} verified by replay" if folder is not None else "")
          + f"; an earlier round's Report reached the coordinator in {refired} run(s)")


class _Refires:
    """Counts the coordinator's refires answering a Report (one of an earlier round) in a run."""

    def __init__(self) -> None:
        self.seen = 0

    def watch(self, run: CellRun) -> None:
        system = run.system
        if system is None:
            return
        rule = system.coordinator.on_report

        def on_report(gid: str, participant: str, seq: int, enabled: bool) -> str:
            verdict = rule(gid, participant, seq, enabled)
            self.seen += verdict == "refire"
            return verdict

        system.coordinator.on_report = on_report  # type: ignore[method-assign]


def exhaustive(target: Target, base: float) -> None:
    counts = pattern_counts(target)
    print(f"{'':>16}  patterns per global transition: "
          + ", ".join(f"{gid} {n}" for gid, n in counts.items()) + f" ({sum(counts.values())} in all)")
    started = time.perf_counter()
    simulated, failed = 0.0, 0
    for spec, pattern in all_patterns(target):
        result = run_pattern(target, spec, pattern)
        simulated += result.outcome.simulated_s
        failed += result.outcome.failed
    line("exhaustive", sum(counts.values()), simulated, time.perf_counter() - started, base)
    print(f"{'':>16}  {failed} pattern(s) failed")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("cell", nargs="?", default=str(PAPER_CELL))
    parser.add_argument("--seeds", type=int, default=40)
    parser.add_argument("--profile", default="mixed")
    parser.add_argument("--workpieces", type=int, default=WORKPIECES)
    parser.add_argument("--exhaustive", action="store_true")
    args = parser.parse_args()
    target = prepare(args.cell, args.workpieces)
    print(f"{target.cell.name}: a clean run of {target.workpieces} workpieces takes "
          f"{target.clean_s:.1f} simulated s; faults drawn up to {target.horizon_s:.1f} s")
    base = baseline(target, args.seeds)
    fuzz(target, args.seeds, args.profile, base, None)
    if args.profile != "rounds":
        fuzz(target, args.seeds, "rounds", base, None)
    with tempfile.TemporaryDirectory() as folder:
        fuzz(target, max(1, args.seeds // 4), "replayable", base, Path(folder))
    if args.exhaustive:
        exhaustive(target, base)


if __name__ == "__main__":
    main()
