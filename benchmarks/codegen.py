"""Benchmark: a generated C controller against the Python controller, on the same lockstep stream.

Run: `python benchmarks/codegen.py [CELL] [--workpieces N] [--node NAME ...]`. It generates and
builds the cell's C controllers (`plcnet codegen`, `make`), records a run on the simulated clock,
takes each controller's lockstep input from a replay of it (what `plcnet replay --external` sends),
and times both answering that stream: the Python controller behind the protocol in this process
(what `python -m plcnet.runtime.lockstep CELL NODE --lockstep` serves, without its start-up) and the
C program (a process of its own, start-up included). It prints input lines per second of each and
the ratio; it also checks that both wrote the same answers, line for line (a benchmark of two
programs that disagree would measure nothing).

Then each scan on its own: median / p99 / max of a `scan` line's round trip in strict lockstep
(write the line, read the answer up to its `.`), for the C program and for the Python reference
program (`python -m plcnet.runtime.lockstep`), which pay the same pipe and text costs, and the
Python controller's scan alone, stepped in this process (`SteppedController.scan`, no text).
Real-time lateness at 1 ms cycles on vcan0 needs SocketCAN, which this host lacks: not measured.
"""

from __future__ import annotations

import argparse
import io
import shlex
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from plcnet.cli import main as plcnet_main
from plcnet.control.lockstep import serve
from plcnet.runtime.lockstep import _builder

ROOT = Path(__file__).resolve().parents[1]


def _timed(argv: list[str], text: str) -> tuple[float, list[str]]:
    started = time.perf_counter()
    done = subprocess.run(argv, input=text, capture_output=True, text=True, check=True)
    return time.perf_counter() - started, done.stdout.splitlines()


def _round_trips(argv: list[str], lines: list[str]) -> list[float]:
    """Seconds from writing each `scan` line to reading its answer's `.`, in strict lockstep."""
    child = subprocess.Popen([*argv, "--lockstep"], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True,
                             bufsize=1)
    assert child.stdin is not None and child.stdout is not None
    child.stdout.readline()  # the handshake
    spent: list[float] = []
    for line in lines:
        started = time.perf_counter()
        child.stdin.write(line)
        child.stdin.flush()
        while child.stdout.readline() not in (".\n", ""):
            pass
        if line.startswith("scan "):
            spent.append(time.perf_counter() - started)
    child.stdin.close()
    child.wait(timeout=30)
    return spent


def _scans_in_process(cell: str, node: str, lines: list[str]) -> list[float]:
    """Seconds of each scan of the Python controller stepped here from the same lines (no text)."""
    from plcnet.control.lockstep import Scan, Start, parse_event, step
    from plcnet.control.observer import NullObserver

    _places, build = _builder(cell, node)
    stepped = None
    spent: list[float] = []
    for line in lines:
        event = parse_event(line.rstrip("\n"))
        if isinstance(event, Start):
            stepped = build(event.at, NullObserver())
        elif stepped is not None:
            started = time.perf_counter()
            step(stepped, event)
            if isinstance(event, Scan):
                spent.append(time.perf_counter() - started)
    if stepped is not None:
        stepped.close()
    return spent


def _figures(samples: list[float]) -> str:
    ordered = sorted(samples)
    p99 = ordered[min(len(ordered) - 1, round(0.99 * (len(ordered) - 1)))]
    return f"{statistics.median(ordered) * 1e6:8.1f} {p99 * 1e6:8.1f} {ordered[-1] * 1e6:9.1f}"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("cell", nargs="?", default=str(ROOT / "cells" / "robot_cell.yaml"))
    parser.add_argument("--workpieces", type=int, default=5)
    parser.add_argument("--node", action="append", default=None)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as folder:
        out = Path(folder) / "c"
        assert plcnet_main(["codegen", args.cell, "-o", str(out)]) == 0
        subprocess.run(["make", "-s", "-j2", "-C", str(out)], check=True)
        recording = Path(folder) / "run.mcap"
        assert plcnet_main(["run", args.cell, "--clock", "sim", "--workpieces", str(args.workpieces),
                            "--record", str(recording), "--quiet"]) == 0
        nodes = args.node or sorted(p.name for p in (out / "src").iterdir())
        print(f"{'node':<10} {'lines':>7} {'python lines/s':>15} {'C lines/s':>12} {'ratio':>8}")
        for node in nodes:
            stream = Path(folder) / f"{node}.in"
            tee = f"tee {shlex.quote(str(stream))} | {shlex.quote(str(out / node))} --lockstep"
            code = plcnet_main(["replay", str(recording), "--verify", "--external",
                                f"{node}=sh -c {shlex.quote(tee)}"])
            if code != 0:
                print(f"{node}: the C program does not pass the replay", file=sys.stderr)
                return 1
            text = stream.read_text()
            lines = text.count("\n")
            places, stepped = _builder(args.cell, node)
            answer = io.StringIO()
            started = time.perf_counter()
            serve(node, places, stepped, text.splitlines(keepends=True), answer)
            python_s = time.perf_counter() - started
            expected = answer.getvalue().splitlines()
            c_s, got = _timed([str(out / node), "--lockstep"], text)
            if got != expected:
                print(f"{node}: the C program's answers differ from the Python controller's", file=sys.stderr)
                return 1
            python_rate = lines / python_s
            c_rate = lines / c_s
            print(f"{node:<10} {lines:>7} {python_rate:>15.0f} {c_rate:>12.0f} {c_rate / python_rate:>7.1f}x")
        print("\nper scan, us: median p99 max (round trip: the scan line and its answer over the pipes)")
        reference = [sys.executable, "-m", "plcnet.runtime.lockstep", args.cell]
        for node in nodes:
            lines = (Path(folder) / f"{node}.in").read_text().splitlines(keepends=True)
            c_trips = _round_trips([str(out / node)], lines)
            python_trips = _round_trips([*reference, node], lines)
            alone = _scans_in_process(args.cell, node, lines)
            ratio = statistics.median(python_trips) / statistics.median(c_trips)
            print(f"{node:<10} {len(c_trips):>6} scans  C round trip {_figures(c_trips)}  "
                  f"Python round trip {_figures(python_trips)} ({ratio:.1f}x C's median)  "
                  f"Python scan in process {_figures(alone)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
