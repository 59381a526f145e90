"""Benchmark: what retaining the controllers' state (write, fsync, rename) costs the scans.

Run: `python benchmarks/retain.py [--seconds S] [--scan-ms MS]`. In one process it runs the
paper's cell (timings × 0.15, every node's scan cycle MS) in real time for S seconds twice: without
retained state (the baseline) and with every controller retaining into a state directory on the
same disk as the working directory. It prints per run the scan lateness p50/p99/max over all
nodes, the scan execution p99, overruns and workpieces out, the state writes (count, per second,
mean and max time) and the ratios with/without. The target: retaining does not make scans late
(p99 lateness within 1 ms of the baseline, no more overruns).
"""

from __future__ import annotations

import argparse
import re
import tempfile
from pathlib import Path

import numpy

from plcnet.cell import load_cell
from plcnet.runtime.cellrun import CellRun
from plcnet.runtime.plan import plan_for_cell
from plcnet.runtime.statefile import retain_in
from plcnet.testing.hil import private_bus

ROOT = Path(__file__).resolve().parents[1]
CELL = ROOT / "cells" / "robot_cell.yaml"


def fast_copy(folder: Path, scan_ms: float) -> Path:
    text = CELL.read_text(encoding="utf-8")
    text = re.sub(r"(\w+_s): ([0-9.]+)", lambda m: f"{m.group(1)}: {float(m.group(2)) * 0.15:g}", text)
    text = re.sub(r"scan_ms: [0-9.]+", f"scan_ms: {scan_ms:g}", text)
    text = re.sub(r"(\n    node: \d+)", rf"\1\n    scan_ms: {scan_ms:g}", text)
    text += f"\nlibrary: {(CELL.parent / 'library').as_posix()}\n"
    path = folder / "robot_cell.yaml"
    path.write_text(text, encoding="utf-8")
    return path


def run(cell: Path, seconds: float, state: Path | None, only: str | None = None) -> dict[str, float]:
    """One run; with `state`, every controller retains (or `only` that one); lateness of `only`'s
    scans (or of every node's)."""
    plan = plan_for_cell(load_cell(cell))
    cell_run = CellRun(plan, bus=private_bus(), clock="real")
    retaining = {n: c for n, c in cell_run.controllers.items() if only is None or n == only}
    files = retain_in(state, plan, retaining) if state is not None else {}
    # Lateness and execution of every scan, read from each node's task as it goes.
    late: list[float] = []
    spent: list[float] = []
    for name, node in cell_run.controllers.items():
        if only is not None and name != only:
            continue
        add = node.stats.add

        def measured(lateness: float, execution: float, skipped: int, add=add) -> None:
            late.append(lateness)
            spent.append(execution)
            add(lateness, execution, skipped)

        node.stats.add = measured  # type: ignore[method-assign]
    with cell_run:
        cell_run.run(until=seconds)
        overruns = sum(n.stats.overruns for n in cell_run.controllers.values())
        out = cell_run.workpieces_out
    writes = sum(f.writes for f in files.values())
    write_s = sum(f.write_s_total for f in files.values())
    lateness = numpy.array(late) * 1e3
    return {
        "scans": len(late), "p50": float(numpy.percentile(lateness, 50)),
        "p99": float(numpy.percentile(lateness, 99)), "max": float(lateness.max()),
        "exec_p99": float(numpy.percentile(numpy.array(spent) * 1e3, 99)), "overruns": overruns,
        "out": out, "writes": writes, "write_mean_ms": write_s / writes * 1e3 if writes else 0.0,
        "write_max_ms": max((f.write_s_max for f in files.values()), default=0.0) * 1e3,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=60.0)
    parser.add_argument("--scan-ms", type=float, default=10.0)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix="plcnet-retain-", dir=".") as folder:
        cell = fast_copy(Path(folder), args.scan_ms)
        base = run(cell, args.seconds, None)
        kept = run(cell, args.seconds, Path(folder) / "state")
        base_r = run(cell, args.seconds, None, only="R")
        kept_r = run(cell, args.seconds, Path(folder) / "state-r", only="R")
    print(f"paper's cell x0.15, scan {args.scan_ms:g} ms, {args.seconds:g} s real time per run")
    print("R alone retaining (one writer thread, as a `plcnet run --node R` process has), R's scans:")
    for name, r in (("without retained state", base_r), ("retaining (fsync)", kept_r)):
        print(f"  {name:24s} scans {r['scans']:6d}  lateness p50 {r['p50']:.2f} p99 {r['p99']:.2f} "
              f"max {r['max']:.2f} ms  exec p99 {r['exec_p99']:.2f} ms  overruns {r['overruns']}")
    print(f"  ratio: lateness p99 {kept_r['p99'] / max(base_r['p99'], 1e-9):.2f}x, state writes "
          f"{kept_r['writes']}, mean {kept_r['write_mean_ms']:.2f} ms, max {kept_r['write_max_ms']:.2f} ms")
    print("all five controllers retaining in one process (five writer threads), every node's scans:")
    for name, r in (("without retained state", base), ("retaining (fsync)", kept)):
        print(f"  {name:24s} scans {r['scans']:6d}  lateness p50 {r['p50']:.2f} p99 {r['p99']:.2f} "
              f"max {r['max']:.2f} ms  exec p99 {r['exec_p99']:.2f} ms  overruns {r['overruns']}  "
              f"workpieces {r['out']}")
    rate = kept["writes"] / args.seconds
    print(f"  state writes {kept['writes']} ({rate:.1f}/s), mean {kept['write_mean_ms']:.2f} ms, "
          f"max {kept['write_max_ms']:.2f} ms")
    print(f"  ratio retaining/baseline: lateness p99 {kept['p99'] / max(base['p99'], 1e-9):.2f}x, "
          f"max {kept['max'] / max(base['max'], 1e-9):.2f}x, exec p99 "
          f"{kept['exec_p99'] / max(base['exec_p99'], 1e-9):.2f}x (target: p99 within 1 ms: "
          f"{'met' if kept['p99'] - base['p99'] <= 1.0 else 'NOT met'})")


if __name__ == "__main__":
    main()
