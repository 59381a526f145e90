"""Benchmark: what re-executing the emulated devices adds to `plcnet replay --verify`.

Run: `python benchmarks/replay_devices.py [--workpieces N] [--rounds R]`. It records N workpieces
(default 100) of the paper's cell on the simulated clock, then, in one process, verifies that
recording R times each way, alternating: with the devices re-executed (what `replay --verify` does)
and with their frames taken as inputs only (the baseline: the device replayer left out). It
prints the median time of each, the ratio, both against the recording's simulated time (× real
time), and what the device replay compared. Both must verify.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path
from unittest import mock

from plcnet.cli import main
from plcnet.runtime import replay_devices
from plcnet.runtime.replay import VerifyReport, verify_recording

CELL = Path(__file__).resolve().parents[1] / "cells" / "robot_cell.yaml"


def timed(path: Path, devices: bool) -> tuple[float, VerifyReport]:
    started = time.perf_counter()
    if devices:
        report = verify_recording(path)
    else:
        with mock.patch.object(replay_devices, "replayers", lambda context: []):
            report = verify_recording(path)
    return time.perf_counter() - started, report


def main_(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--workpieces", type=int, default=100)
    parser.add_argument("--rounds", type=int, default=3)
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "run.mcap"
        code = main(["run", str(CELL), "--clock", "sim", "--workpieces", str(args.workpieces),
                     "--record", str(path), "--quiet"])
        assert code == 0, f"the run exited {code}"
        print(f"recorded {args.workpieces} workpieces: {path.stat().st_size / 1e6:.1f} MB")
        times: dict[bool, list[float]] = {True: [], False: []}
        reports: dict[bool, VerifyReport] = {}
        for _ in range(args.rounds):
            for devices in (False, True):
                spent, report = timed(path, devices)
                assert report.ok, report.lines()[0]
                times[devices].append(spent)
                reports[devices] = report
        simulated = reports[True].end_time
        base, full = statistics.median(times[False]), statistics.median(times[True])
        print(f"simulated time {simulated:.1f} s")
        print(f"devices as inputs (baseline): {base:.2f} s median of {args.rounds}, "
              f"{simulated / base:.0f}x real time")
        print(f"devices re-executed:          {full:.2f} s median of {args.rounds}, "
              f"{simulated / full:.0f}x real time")
        print(f"ratio: {full / base:.2f}x the baseline's time; rounds (inputs, re-executed): "
              + ", ".join(f"({a:.2f}, {b:.2f})" for a, b in zip(times[False], times[True], strict=True)))
        for line in reports[True].plugged:
            print(line)


if __name__ == "__main__":
    main_()
