"""Benchmark: a generated C controller against the Python controller, on the same lockstep stream.

Run: `python benchmarks/codegen.py [CELL] [--workpieces N] [--node NAME ...]`. It generates and
builds the cell's C controllers (`plcnet codegen`, `make`), records a run on the simulated clock,
takes each controller's lockstep input from a replay of it (what `plcnet replay --external` sends),
and times both answering that stream: the Python controller behind the protocol in this process
(what `python -m plcnet.runtime.lockstep CELL NODE --lockstep` serves, without its start-up) and the
C program (a process of its own, start-up included). It prints input lines per second of each and
the ratio; it also checks that both wrote the same answers, line for line (a benchmark of two
programs that disagree would measure nothing).
"""

from __future__ import annotations

import argparse
import io
import shlex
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
    return 0


if __name__ == "__main__":
    sys.exit(main())
