"""Benchmark: a daemon's memory over a long run of the paper's cell (cells/robot_cell.yaml).

Run: `python benchmarks/daemon_memory.py [--minutes N] [--warmup M] [--clock real|sim] [--top K]`.
In one process it runs what `plcnet run CELL --workpieces 0 --no-record --quiet` runs (the cell
built by `build_run`, every controller and emulated machine on the in-process virtual bus, the
real clock by default) for N minutes (default 60) and samples the resident set size (VmRSS of
/proc/self/status) every minute of run time, from a task on the run's own scheduler. It prints:

- the RSS series, with workpieces out and scans so far;
- the growth after the warm-up (the first M minutes, default 10: rings and bounded logs fill),
  the least-squares slope in MB per hour and per 1,000 workpieces, against the target of
  1 MB per hour (the baseline measured in the same run is the RSS at the end of the warm-up: the
  RSS at the end is printed as a ratio of it);
- workpieces out and scans of every controller.

The bounded caches (each endpoint's codec caches, `CODEC_KEPT` payloads per message; the simulated
wire's frame durations) take about an hour of the paper's cell to fill, so a 10-minute warm-up
still sees them grow: `--clock sim --minutes 600 --warmup 60` measured +0.71 MB/h after the
warm-up (110.6 MB at 1 h, 118.1 MB at 10 h, 6,080 workpieces), against +31.6 MB/h for
`--minutes 40 --warmup 10` (December 2026).

On the real clock a busy machine can make the cell hold (a node's heartbeat late: "silent");
the benchmark then does what the operator of a daemon does, a reset (SIGUSR1 for `plcnet run`),
and counts the holds, so the run goes on making workpieces.

`--clock sim` runs the same cell on the simulated clock (minutes of simulated time, as fast as
the CPU allows): a quick look, 60 simulated minutes in a couple of minutes. `--top K` also traces
allocations (tracemalloc, slow: use it with the simulated clock) and prints the K places whose
allocations still alive grew most after the warm-up, per 1,000 workpieces; the RSS then includes
tracemalloc's own memory (its snapshots), so read the growth from the growers, not the RSS.
SIGTERM or SIGINT ends the run early; what was sampled is printed.
"""

from __future__ import annotations

import argparse
import gc
import resource
import signal
import sys
import time
import tracemalloc
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from plcnet.runtime.cellrun import CellRun
from plcnet.runtime.launch import build_run

ROOT = Path(__file__).resolve().parents[1]
CELL = ROOT / "cells" / "robot_cell.yaml"
TARGET_MB_PER_H = 1.0
RESET_CHECK_S = 5.0  # how often (run time) the benchmark looks for a hold to reset
RETRY_RESET_S = 30.0  # a hold a reset did not clear is reset again after this long


def rss_mb() -> float:
    """The resident set size now (VmRSS); where there is no /proc, the peak (ru_maxrss)."""
    try:
        with open("/proc/self/status", encoding="ascii") as status:
            for line in status:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1]) / 1024
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


@dataclass(frozen=True)
class Sample:
    minute: float  # run time
    wall_s: float
    rss_mb: float
    workpieces: int
    scans: int


def slope(xs: list[float], ys: list[float]) -> float:
    """Least-squares slope of ys over xs (0 for fewer than two points)."""
    if len(xs) < 2 or max(xs) == min(xs):
        return 0.0
    return float(np.polyfit(np.asarray(xs), np.asarray(ys), 1)[0])


class Sampler:
    """Samples RSS every `every_s` of run time; with `trace`, tracemalloc snapshots at the warm-up
    end and at the last sample."""

    def __init__(self, run: CellRun, every_s: float, warmup_s: float, trace: bool) -> None:
        self.run = run
        self.every_s = every_s
        self.warmup_s = warmup_s
        self.trace = trace
        self.samples: list[Sample] = []
        self.started = time.monotonic()
        self.warm: tuple[int, tracemalloc.Snapshot] | None = None
        self.last: tuple[int, tracemalloc.Snapshot] | None = None

    def scans(self) -> int:
        return sum(node.stats.scans for node in self.run.controllers.values())

    def sample(self) -> None:
        now = self.run.scheduler.now()
        if self.trace:
            gc.collect()
        self.samples.append(Sample(now / 60, time.monotonic() - self.started, rss_mb(),
                                   self.run.workpieces_out, self.scans()))
        if self.trace:
            snapshot = (self.run.workpieces_out, tracemalloc.take_snapshot())
            if self.warm is None and now >= self.warmup_s:
                self.warm = snapshot
            else:
                self.last = snapshot


def top_growers(warm: tuple[int, tracemalloc.Snapshot], last: tuple[int, tracemalloc.Snapshot],
                count: int) -> list[str]:
    out = last[0] - warm[0]
    per = 1000 / out if out else 0.0
    stats = last[1].compare_to(warm[1], "lineno")
    total = sum(stat.size_diff for stat in stats)
    lines = [f"    {total * per / 1e6:+.3f} MB per 1000 workpieces in all ({out} workpieces), of which:"]
    for stat in stats[:count]:
        frame = stat.traceback[0]
        path = Path(frame.filename)
        where = f"{path.relative_to(ROOT) if path.is_relative_to(ROOT) else path.name}:{frame.lineno}"
        lines.append(f"    {stat.size_diff * per / 1e3:9.1f} kB {stat.count_diff * per:9.0f} blocks  {where}")
    return lines


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--minutes", type=float, default=60.0, help="run time (default 60)")
    parser.add_argument("--warmup", type=float, default=10.0, metavar="M",
                        help="minutes not counted in the growth (default 10)")
    parser.add_argument("--clock", choices=("real", "sim"), default="real")
    parser.add_argument("--every", type=float, default=60.0, metavar="S",
                        help="seconds of run time between samples (default 60)")
    parser.add_argument("--top", type=int, default=0, metavar="K",
                        help="trace allocations and print the K top growers after the warm-up")
    parser.add_argument("--cell", default=str(CELL))
    args = parser.parse_args()
    if args.minutes <= args.warmup:
        parser.error("--minutes must be longer than --warmup")

    if args.top:
        tracemalloc.start()
    run, _ = build_run(args.cell, clock=args.clock)
    sampler = Sampler(run, args.every, args.warmup * 60, bool(args.top))
    stopped = {"by": None}

    def on_signal(signum: int, _frame: object) -> None:
        stopped["by"] = signal.Signals(signum).name
        run.request_stop()

    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, on_signal)
    print(f"{Path(args.cell).name} on the {args.clock} clock for {args.minutes:g} min "
          f"(warm-up {args.warmup:g} min), RSS every {args.every:g} s:", flush=True)
    print(f"  {'min':>6} {'wall s':>8} {'RSS MB':>8} {'out':>6} {'scans':>9}")
    with run:
        run.start()
        shown = 0

        def sample_and_show() -> None:
            nonlocal shown
            sampler.sample()
            for s in sampler.samples[shown:]:
                print(f"  {s.minute:6.1f} {s.wall_s:8.1f} {s.rss_mb:8.1f} {s.workpieces:6d} {s.scans:9d}",
                      flush=True)
            shown = len(sampler.samples)

        holds: list[str] = []  # the reason of every hold reset
        reset_at: list[float] = []  # when the hold that lasts now was last reset

        def reset_a_hold() -> None:
            if not run.holding:
                reset_at.clear()
                return
            now = run.scheduler.now()
            if not reset_at:
                holds.append(run.system.hold_reason or "hold" if run.system else "hold")
            elif now - reset_at[-1] < RETRY_RESET_S:
                return
            reset_at[:] = [now]
            run.reset()

        sample_and_show()
        run.scheduler.every(args.every, sample_and_show, "benchmark.rss", args.every)
        if args.clock == "real":
            run.scheduler.every(RESET_CHECK_S, reset_a_hold, "benchmark.reset", RESET_CHECK_S)
        try:
            # As `plcnet run`: a simulated cell's hold ends the run (nobody resets it).
            run.run(until=args.minutes * 60, stop=lambda: args.clock == "sim" and run.holding)
            if run.scheduler.now() - sampler.samples[-1].minute * 60 > 1.0:  # stopped between samples
                sample_and_show()
        finally:
            run.hold_and_stop()

    samples = sampler.samples
    after = [s for s in samples if s.minute >= args.warmup]
    print(f"  {run.workpieces_out} workpieces out, {sampler.scans()} scans "
          f"({', '.join(f'{name} {node.stats.scans}' for name, node in run.controllers.items())})"
          + (f"; stopped by {stopped['by']}" if stopped["by"] else "")
          + (f"; {len(holds)} holds reset (first: {holds[0]})" if holds else "")
          + (f"; HOLD: {run.system.hold_reason}" if run.system is not None and run.system.holding else ""))
    if len(after) < 2:
        print("  too short to measure growth after the warm-up")
        return 1
    hours = [s.minute / 60 for s in after]
    rate = slope(hours, [s.rss_mb for s in after])
    per_1000 = slope([float(s.workpieces) for s in after], [s.rss_mb for s in after]) * 1000
    first, last = after[0], after[-1]
    print(f"  RSS {samples[0].rss_mb:.1f} MB at the start, {first.rss_mb:.1f} MB at the warm-up end "
          f"(min {first.minute:.1f}), {last.rss_mb:.1f} MB at the end (min {last.minute:.1f}): "
          f"x{last.rss_mb / first.rss_mb:.3f} of the warm-up end, {last.rss_mb - first.rss_mb:+.1f} MB "
          f"over {last.workpieces - first.workpieces} workpieces")
    print(f"  growth after the warm-up (least squares): {rate:+.2f} MB/h, {per_1000:+.2f} MB per 1000 "
          f"workpieces; target <= {TARGET_MB_PER_H:g} MB/h: {rate / TARGET_MB_PER_H:.2f} of it "
          f"({'met' if rate <= TARGET_MB_PER_H else 'NOT met'})")
    if args.top and sampler.warm is not None and sampler.last is not None:
        print(f"  top {args.top} growers after the warm-up (tracemalloc, per 1000 workpieces; "
              "the RSS above includes tracemalloc's own memory):")
        for line in top_growers(sampler.warm, sampler.last, args.top):
            print(line)
    return 0


if __name__ == "__main__":
    sys.exit(main())
