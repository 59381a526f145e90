"""Benchmark: how fast `plcnet` starts, against importing what every plcnet tool builds on.

Run: `python benchmarks/startup.py [--runs N]`. Prints the median (and min, max) wall time of N
runs each, interleaved so load on the machine hits all alike, of:

- the baseline `python -c "import can, cantools, yaml"`;
- `plcnet --help` and `plcnet check cells/paper/table1.yaml` (a plain net: no bus, no design);

and each median's ratio to the baseline's. Target: <= 1.5x for both (only the chosen subcommand
is imported, and a small net's analysis loads no scipy).
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TABLE1 = ROOT / "cells" / "paper" / "table1.yaml"


def plcnet_command() -> list[str]:
    """The installed `plcnet` script beside this Python, else `python -m plcnet`."""
    script = Path(sys.executable).with_name("plcnet")
    return [str(script)] if script.exists() else [sys.executable, "-m", "plcnet"]


def wall_time(command: list[str]) -> float:
    started = time.perf_counter()
    subprocess.run(command, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return time.perf_counter() - started


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=15)
    args = parser.parse_args()
    plcnet = plcnet_command()
    commands = {
        "import can, cantools, yaml (baseline)": [sys.executable, "-c", "import can, cantools, yaml"],
        "plcnet --help": [*plcnet, "--help"],
        "plcnet check cells/paper/table1.yaml": [*plcnet, "check", str(TABLE1)],
    }
    times: dict[str, list[float]] = {name: [] for name in commands}
    for command in commands.values():  # warm the file cache once
        wall_time(command)
    for _ in range(args.runs):
        for name, command in commands.items():
            times[name].append(wall_time(command))
    baseline = statistics.median(next(iter(times.values())))
    print(f"{'command':44} {'median':>8} {'min':>8} {'max':>8} {'ratio':>7}")
    for name, samples in times.items():
        median = statistics.median(samples)
        print(f"{name:44} {median * 1e3:6.0f}ms {min(samples) * 1e3:6.0f}ms {max(samples) * 1e3:6.0f}ms "
              f"{median / baseline:6.2f}x")


if __name__ == "__main__":
    main()
