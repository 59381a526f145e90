"""Benchmark: what rotating the recording (`--record-rotate`) costs the scans, part after part.

Run: `python benchmarks/rotation.py [--rotations N] [--period S] [--cell CELL]`. In one process it
runs the paper's cell (cells/robot_cell.yaml: every controller and emulated machine on the
in-process virtual bus, the real clock, recorded as `plcnet run` records) twice for
(N + 1) x S seconds of run time:

- the baseline: one recording, no rotation, its scans cut into windows of S seconds;
- rotating: `--record-rotate S` (N rotations), its scans cut where each part begins.

For every window and every part it prints the worst and the p99 scan lateness over all
controllers (the lateness of each scan, read from each node's statistics ring in scan order), the
worst in the first ROTATION_SPAN_S after the part began (where a rotation's work would show) and
in the rest of the part, and what the part's file says: the scans on `/control/inputs` that set a
new worst lateness there (a controller records a scan's lateness only when it is a new maximum or
over the watchdog: a rotation that made scans later and later would set new maxima part after
part). Then the figures that say whether rotation stays off the scan path: the worst after the
first rotation against the worst before it, the slope of the worst per part, the worst of the last
five parts against the first five (flat: about 1), and the rotating run's worst against the
baseline's.

On the real clock a loaded host can make a node look silent and the cell hold; the benchmark
then resets it as an operator would, and counts the holds.
"""

from __future__ import annotations

import argparse
import itertools
import json
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from plcnet.control.stats import WINDOW
from plcnet.runtime.cellrun import CellRun
from plcnet.runtime.launch import build_run, open_recording
from plcnet.runtime.rotation import Rotation, parse_rotation
from plcnet.trace.reader import TraceReader
from plcnet.trace.records import ControlInputs, Snapshot

ROOT = Path(__file__).resolve().parents[1]
CELL = ROOT / "cells" / "robot_cell.yaml"
MARK_S = 0.01  # how often (run time) the baseline looks whether a window ended
RESET_CHECK_S = 2.0  # how often the benchmark looks for a hold to reset
ROTATION_SPAN_S = 0.5  # the scans right after a part began: where a rotation's own work would show


@dataclass(frozen=True)
class Window:
    """The scans of one part (or baseline window): worst and p99 lateness, in seconds; the worst
    of its first ROTATION_SPAN_S (where the rotation's work falls) and of as long a stretch from
    its middle on (the same run, the same host, no rotation); new maxima its file holds."""

    index: int
    scans: int
    worst_s: float
    p99_s: float
    worst_start_s: float
    worst_mid_s: float
    new_maxima: int = 0
    new_worst_s: float = 0.0
    rotate_s: float = 0.0  # the scheduler thread's time for the rotation that began the part
    snapshot_bytes: int = 0  # the part's /snapshot as JSON


def lateness_between(run: CellRun, start: dict[str, int], end: dict[str, int],
                     span: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The lateness of every scan of every controller from scan counts `start` to `end`; of the
    first `span` scans of each node; of `span` scans from the middle on."""
    every, first, middle = [], [], []
    for name, node in run.controllers.items():
        ring = np.asarray(node.stats.recent_lateness()[start[name]:end[name]])  # in scan order
        every.append(ring)
        first.append(ring[:span])
        middle.append(ring[ring.size // 2:ring.size // 2 + span])
    return np.concatenate(every), np.concatenate(first), np.concatenate(middle)


def windows(run: CellRun, marks: list[dict[str, int]]) -> list[Window]:
    cycle = min(node.me.cycle_s for node in run.controllers.values())
    span = max(1, round(ROTATION_SPAN_S / cycle))
    out = []
    for index, (a, b) in enumerate(itertools.pairwise(marks), start=1):
        late, first, middle = lateness_between(run, a, b, span)
        if late.size:
            out.append(Window(index, int(late.size), float(late.max()),
                              float(np.percentile(late, 99, method="nearest")),
                              float(first.max()) if first.size else 0.0,
                              float(middle.max()) if middle.size else 0.0))
    return out


def on_file(path: Path) -> dict[str, float]:
    """What a part's file says: its scans on `/control/inputs` with a lateness on record (a new
    worst of their controller, or over the watchdog), the largest of them, its snapshot's size."""
    late = [r.lateness for r in TraceReader(path).records(ControlInputs) if r.lateness]
    snapshot = next(iter(TraceReader(path).records(Snapshot)), None)
    size = len(json.dumps(snapshot.to_json())) if snapshot is not None else 0
    return {"new_maxima": len(late), "new_worst_s": max(late, default=0.0), "snapshot_bytes": size}


def scan_counts(run: CellRun) -> dict[str, int]:
    return {name: node.stats.scans for name, node in run.controllers.items()}


def measure(cell: str, folder: Path, seconds: float, period: float,
            rotation: Rotation | None) -> tuple[list[Window], int, int, float]:
    """One run; its windows (parts, or baseline slices of `period`), holds, files, wall time."""
    run, _ = build_run(cell, clock="real")
    marks: list[dict[str, int]] = []
    holds = [0]
    costs: list[float] = []  # scheduler-thread time of each rotation (state taken and serialized)
    with run, open_recording(run, folder / ("rot.mcap" if rotation else "base.mcap"), None, "real",
                             rotation) as recording:
        assert recording is not None
        run.start()
        marks.append(scan_counts(run))

        def mark() -> None:
            if run.scheduler.now() >= len(marks) * period:
                marks.append(scan_counts(run))

        def reset_a_hold() -> None:
            if run.holding:
                holds[0] += 1
                run.reset()

        if rotation is None:
            run.scheduler.every(MARK_S, mark, "benchmark.mark")
        else:
            rotate = recording.rotate_if_due

            def timed(run: CellRun) -> bool:
                """A rotation, timed; a part's scans begin where it happened (between scans, so the
                scans it delayed are the new part's)."""
                began = time.perf_counter()
                done = rotate(run)
                if done:
                    costs.append(time.perf_counter() - began)
                    marks.append(scan_counts(run))
                return done

            recording.rotate_if_due = timed  # type: ignore[method-assign]  # the check task calls it
        run.scheduler.every(RESET_CHECK_S, reset_a_hold, "benchmark.reset", RESET_CHECK_S)
        started = time.monotonic()
        run.run(until=seconds)
        run.hold_and_stop()
        recording.finish(run)
        marks.append(scan_counts(run))
        paths = list(recording.paths)
    wall = time.monotonic() - started
    if max(node.stats.scans for node in run.controllers.values()) > WINDOW:
        raise SystemExit(f"more than {WINDOW} scans per node: the ring no longer holds every scan")
    rows = windows(run, marks)
    if rotation is not None:  # what each part's own file says (the files are closed now)
        began = [0.0, *costs]
        rows = [Window(**{**vars(row), **on_file(path), "rotate_s": began[i] if i < len(began) else 0.0})
                for i, (row, path) in enumerate(zip(rows, paths, strict=False))]
    return rows, holds[0], len(paths), wall


def show(title: str, rows: list[Window], files: bool, say: Callable[[str], None] = print) -> None:
    say(f"  {title}")
    extra = f" {'new max on file':>17} {'rotation ms':>11} {'snapshot kB':>11}" if files else ""
    span = f"{ROTATION_SPAN_S:g} s"
    say(f"    {'part':>4} {'scans':>7} {'worst ms':>9} {'p99 ms':>7} {'first ' + span:>11} "
        f"{'mid ' + span:>9}{extra}")
    for row in rows:
        line = (f"    {row.index:4d} {row.scans:7d} {row.worst_s * 1e3:9.2f} {row.p99_s * 1e3:7.2f} "
                f"{row.worst_start_s * 1e3:11.2f} {row.worst_mid_s * 1e3:9.2f}")
        if files:
            worst = f"{row.new_worst_s * 1e3:8.2f} ms" if row.new_maxima else ""
            line += (f" {row.new_maxima:5d} {worst:>11} {row.rotate_s * 1e3:11.2f} "
                     f"{row.snapshot_bytes / 1e3:11.1f}")
        say(line)


def flatness(rows: list[Window]) -> float:
    """Worst lateness of the last five parts over that of the first five (the first part aside:
    it also holds the cell's start)."""
    body = rows[1:] if len(rows) > 6 else rows
    first = max(r.worst_s for r in body[:5])
    last = max(r.worst_s for r in body[-5:])
    return last / first if first else float("inf")


def slope_ms(rows: list[Window], field: str) -> float:
    """Least-squares growth of a figure per part (ms per part), the first part aside."""
    body = rows[1:]
    if len(body) < 2:
        return 0.0
    return float(np.polyfit([r.index for r in body], [getattr(r, field) * 1e3 for r in body], 1)[0])


def summary(name: str, rows: list[Window]) -> tuple[float, float]:
    """One line of the figures of a run; its worst and p99 after the first window."""
    first, after = rows[0], rows[1:]
    worst, p99 = max(r.worst_s for r in after), max(r.p99_s for r in after)
    print(f"  {name} 2..{len(rows)}: worst {worst * 1e3:.2f} ms (before: {first.worst_s * 1e3:.2f} ms, "
          f"ratio {worst / first.worst_s:.2f}), p99 at most {p99 * 1e3:.2f} ms (before: "
          f"{first.p99_s * 1e3:.2f} ms); growth per part: worst {slope_ms(rows, 'worst_s'):+.3f} ms, "
          f"p99 {slope_ms(rows, 'p99_s'):+.3f} ms; last five / first five: {flatness(rows):.2f}")
    return worst, p99


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rotations", type=int, default=20)
    parser.add_argument("--period", type=float, default=5.0, metavar="S",
                        help="seconds of run time per part (default 5)")
    parser.add_argument("--cell", default=str(CELL))
    parser.add_argument("--skip-baseline", action="store_true", help="only the rotating run")
    args = parser.parse_args()
    seconds = (args.rotations + 1) * args.period
    rotation = parse_rotation(f"{args.period:g}s")
    print(f"{Path(args.cell).name} on the real clock, {seconds:g} s per run, "
          f"--record-rotate {rotation.text} ({args.rotations} rotations) against one file:", flush=True)
    with tempfile.TemporaryDirectory(prefix="plcnet-rotation-") as tmp:
        folder = Path(tmp)
        base: list[Window] = []
        if not args.skip_baseline:
            base, holds, _, wall = measure(args.cell, folder, seconds, args.period, None)
            show(f"baseline: one file, windows of {args.period:g} s ({wall:.0f} s wall, {holds} holds reset)",
                 base, files=False)
        rotated, holds, files, wall = measure(args.cell, folder, seconds, args.period, rotation)
        show(f"rotating: {files} files ({wall:.0f} s wall, {holds} holds reset); new max on file: "
             f"scans on the part's /control/inputs with a new worst lateness of their controller",
             rotated, files=True)
    worst_rot, p99_rot = summary("rotating, parts", rotated)
    for name, rows in (("rotating, parts", rotated), ("baseline, windows", base)):
        if rows:
            near = float(np.median([r.worst_start_s for r in rows[1:]]))
            mid = float(np.median([r.worst_mid_s for r in rows[1:]]))
            print(f"  {name} 2..{len(rows)}: median worst of the first {ROTATION_SPAN_S:g} s "
                  f"{near * 1e3:.2f} ms, of {ROTATION_SPAN_S:g} s from the middle {mid * 1e3:.2f} ms "
                  f"(ratio {near / mid:.2f})")
    costs = [r.rotate_s for r in rotated[1:]]
    print(f"  rotating: scheduler-thread time of a rotation: median {np.median(costs) * 1e3:.2f} ms, "
          f"max {max(costs) * 1e3:.2f} ms; snapshot {rotated[1].snapshot_bytes / 1e3:.1f} kB in part 2, "
          f"{rotated[-1].snapshot_bytes / 1e3:.1f} kB in part {len(rotated)}; parts after the first with "
          f"a new worst on file: {sum(1 for r in rotated[1:] if r.new_maxima)}")
    if base:
        worst_base, p99_base = summary("baseline, windows", base)
        print(f"  rotating / baseline: worst {worst_rot / worst_base:.2f}x, p99 {p99_rot / p99_base:.2f}x")
        # Medians over the parts: a host's stray stall (another process) moves them little.
        for field, what in (("worst_start_s", f"worst in the first {ROTATION_SPAN_S:g} s"),
                            ("worst_s", "worst"), ("p99_s", "p99")):
            rot = float(np.median([getattr(r, field) for r in rotated[1:]]))
            bas = float(np.median([getattr(r, field) for r in base[1:]]))
            print(f"  median over parts 2..: {what}: rotating {rot * 1e3:.2f} ms, "
                  f"baseline {bas * 1e3:.2f} ms ({rot / bas:.2f}x)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
