"""Benchmark: the paper's cell on the kernel's CAN stack (vcan0) beside the in-process virtual bus.

Run: `python benchmarks/runtime_vcan.py [--real-s S] [--no-processes]`. Where there is no vcan0
it runs itself again through `scripts/vcan-run` (a user-mode Linux guest: one CPU, every system
call ~12 µs), so both buses are measured in the same guest, one after the other. It prints:

- scan lateness p50/p99/max per node, real clock, 10 ms scans, the whole cell in one process
  (controllers and emulated machines), on `socketcan:vcan0` and, the baseline, on `virtual:`;
- CAN frames per global firing on both: coordination frames (Report + Fire + Sync, attributed to
  their global id) against the floor (one Report per machine participant and one Fire; request
  and reply when direct), and all bus frames (heartbeats and Status included) per global firing;
- with processes (default): the daemons as in production, `plcnet emulate` and one
  `plcnet run --node` per controller on vcan0, their scan lateness from their recordings.

The cell is a copy of cells/robot_cell.yaml with timings x0.3, so work happens within S seconds.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import re
import signal
import subprocess
import sys
import tempfile
import time
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

import can

from plcnet.cell import load_cell
from plcnet.control.plan import SYSTEM, CellPlan, Via
from plcnet.control.stats import ScanSummary
from plcnet.fieldbus import cell_database, function_of, messages_by_id
from plcnet.runtime.cellrun import CellRun
from plcnet.runtime.plan import plan_for_cell
from plcnet.testing.hil import COORDINATION, coordination_floor, coordination_frames, fire_times, private_bus
from plcnet.testing.monitor import unheard
from plcnet.trace.reader import TraceReader
from plcnet.trace.summary import summarise

ROOT = Path(__file__).resolve().parents[1]
CELL = ROOT / "cells" / "robot_cell.yaml"
SCALE = 0.3
MACHINES = ("CV1", "R", "MC", "CV2")


def in_guest() -> bool:
    return os.environ.get("PLCNET_VCAN_GUEST") == "1" or Path("/sys/class/net/vcan0").exists()


def quick_copy(folder: Path) -> Path:
    text = CELL.read_text(encoding="utf-8")
    text = re.sub(r"(\w+_s): ([0-9.]+)", lambda m: f"{m.group(1)}: {float(m.group(2)) * SCALE:g}", text)
    text += f"\nlibrary: {(CELL.parent / 'library').as_posix()}\n"
    path = folder / CELL.name
    path.write_text(text, encoding="utf-8")
    return path


@dataclass(frozen=True)
class Figures:
    """What one run on one bus gave."""

    bus: str
    seconds: float
    workpieces: int
    scans: dict[str, ScanSummary]
    firings: int
    coordination_frames: int
    floor: int
    all_frames: int
    hold: str | None


def global_firings(run: CellRun, plan: CellPlan) -> Counter[str]:
    fires = Counter({gid: len(t) for gid, t in fire_times(run.log).items()})
    for spec in plan.globals:
        if spec.via is Via.DIRECT:
            responder = spec.machines[1]
            fires[spec.gid] = sum(1 for f in run.log.firings if f.gid == spec.gid and f.node == responder)
    return fires


def in_process(cell: Path, bus: str, seconds: float) -> Figures:
    plan = plan_for_cell(load_cell(cell))
    run = CellRun(plan, bus=bus, clock="real", keep_frames=True)
    try:
        run.run(until=seconds)
        run.hold_and_stop()
    finally:
        run.close()
    coordination = sum(coordination_frames(run.log, run.database).values())
    fires = global_firings(run, plan)
    return Figures(
        bus=bus, seconds=seconds, workpieces=run.workpieces_out,
        scans={name: node.stats.summary() for name, node in run.controllers.items()},
        firings=sum(fires.values()), coordination_frames=coordination,
        floor=coordination_floor(plan, fires), all_frames=len(run.log.frames),
        hold=run.system.hold_reason if run.system else None,
    )


def print_figures(figures: Figures) -> None:
    hold = f", HOLD ({figures.hold})" if figures.hold else ""
    print(f"  {figures.bus}: {figures.seconds:g} s, {figures.workpieces} workpieces out{hold}")
    for name, s in figures.scans.items():
        print(f"    {name:<7} scans {s.scans:>5}  lateness p50 {s.lateness_p50_s * 1e3:6.3f} ms  "
              f"p99 {s.lateness_p99_s * 1e3:7.3f} ms  max {s.lateness_max_s * 1e3:7.3f} ms  "
              f"overruns {s.overruns}")
    per = figures.coordination_frames / figures.firings if figures.firings else float("nan")
    floor = figures.floor / figures.firings if figures.firings else float("nan")
    every = figures.all_frames / figures.firings if figures.firings else float("nan")
    print(f"    {figures.firings} global firings: {per:.3f} coordination frames each "
          f"(floor {floor:.3f}, x{per / floor:.3f}); {every:.1f} bus frames of all kinds each")


def worst(figures: Figures) -> tuple[float, float, float]:
    values = figures.scans.values()
    return (max(s.lateness_p50_s for s in values), max(s.lateness_p99_s for s in values),
            max(s.lateness_max_s for s in values))


# -- the daemons, one process each -------------------------------------------------------------


def wait_heard(bus: can.BusABC, ids: set[int], timeout: float) -> None:
    if missing := unheard(bus, ids, timeout):
        raise SystemExit(f"runtime_vcan: never heard {sorted(hex(i) for i in missing)}")


def promote(pid: int) -> None:
    """Normal priority for every thread of a process that started at the lowest (root only)."""
    for task in Path(f"/proc/{pid}/task").glob("*"):
        with contextlib.suppress(OSError):
            os.setpriority(os.PRIO_PROCESS, int(task.name), 0)


def daemons(cell: Path, folder: Path, seconds: float) -> None:
    """Each starts at nice 19 and is raised once heard: a Python start-up (seconds of CPU on the
    guest's one CPU) must not starve the running nodes' scans into a silence fault."""
    plan = plan_for_cell(load_cell(cell))
    database = cell_database(plan.cell)
    ids = {m.name: m.frame_id for m in database.messages}
    common = ["--bus", "socketcan:vcan0", "--clock", "real", "--quiet"]
    procs: dict[str, subprocess.Popen[bytes]] = {}
    watch = can.Bus(interface="socketcan", channel="vcan0")

    def start(name: str, args: list[str]) -> None:
        procs[name] = subprocess.Popen([sys.executable, "-m", "plcnet", *args, *common,
                                        "--record", str(folder / f"{name}.mcap")],
                                       stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, cwd=folder,
                                       preexec_fn=lambda: os.nice(19))

    try:
        started = time.monotonic()
        start("emulate", ["emulate", str(cell)])
        wait_heard(watch, {ids[f"{m}_Status"] for m in MACHINES}, 120)
        promote(procs["emulate"].pid)
        for machine in MACHINES:
            start(machine, ["run", str(cell), "--node", machine, "--workpieces", "0"])
            wait_heard(watch, {ids[f"{machine}_Heartbeat"]}, 120)
            promote(procs[machine].pid)
        start(SYSTEM, ["run", str(cell), "--node", SYSTEM, "--workpieces", "0"])
        wait_heard(watch, {ids["SYS_Heartbeat"]}, 120)
        promote(procs[SYSTEM].pid)
        took = time.monotonic() - started
        print(f"  {len(procs)} processes started in {took:.1f} s; running {seconds:g} s")
        time.sleep(seconds)
    finally:
        watch.shutdown()
        for group in ([SYSTEM], list(MACHINES), ["emulate"]):
            for name in group:
                if name in procs:
                    procs[name].send_signal(signal.SIGTERM)
            for name in group:
                if name in procs:
                    procs[name].wait(timeout=60)
    codes = {name: p.returncode for name, p in procs.items()}
    summaries = {name: summarise(TraceReader(folder / f"{name}.mcap")) for name in (SYSTEM, *MACHINES)}
    # a global firing counts once: the most any participant recorded (as `plcnet trace` counts)
    fires: Counter[str] = Counter()
    for summary in summaries.values():
        for gid, count in summary.global_firings.items():
            fires[gid] = max(fires[gid], count)
    # each frame counted once: in the recording of the process that sent it ("tx")
    by_id = messages_by_id(database)
    coordination = sum(1 for name in (SYSTEM, *MACHINES)
                       for msg in TraceReader(folder / f"{name}.mcap").frames()
                       if not msg.is_rx and msg.arbitration_id in by_id
                       and function_of(by_id[msg.arbitration_id].name) in COORDINATION)
    total, floor = sum(fires.values()), coordination_floor(plan, fires)
    each = ", ".join(f"{g} {n}" for g, n in sorted(fires.items()))
    print(f"  exit codes {codes}; {total} global firings ({each})")
    if total:
        print(f"  {coordination / total:.3f} coordination frames each (floor {floor / total:.3f}, "
              f"x{coordination / floor:.3f})")
    for name, summary in summaries.items():
        for event in (*summary.faults, *summary.holds):
            print(f"    {name}: {event.kind} at {event.time_s:.3f} s: {event.text}")
    for name, summary in summaries.items():
        s = summary.scan[name]
        print(f"    {name:<7} scans {s['scans']:>5}  lateness p50 {s['lateness_p50_s'] * 1e3:6.3f} ms  "
              f"p99 {s['lateness_p99_s'] * 1e3:7.3f} ms  max {s['lateness_max_s'] * 1e3:7.3f} ms  "
              f"overruns {s['overruns']}")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--real-s", type=float, default=8.0, help="seconds of real time per run")
    parser.add_argument("--no-processes", action="store_true", help="skip the one-process-each run")
    args = parser.parse_args()
    if not in_guest():
        command = [sys.executable, str(Path(__file__).resolve()), *sys.argv[1:]]
        return subprocess.call([str(ROOT / "scripts" / "vcan-run"), *command])
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        cell = quick_copy(folder)
        print(f"scan lateness and frames per global firing, 10 ms scans, real clock, one process "
              f"(cell timings x{SCALE:g}):")
        vcan = in_process(cell, "socketcan:vcan0", args.real_s)
        print_figures(vcan)
        virtual = in_process(cell, private_bus(), args.real_s)
        print_figures(virtual)
        (v50, v99, vmax), (b50, b99, bmax) = worst(vcan), worst(virtual)
        print(f"  worst node, vcan0 against virtual: p50 {v50 * 1e3:.3f} / {b50 * 1e3:.3f} ms "
              f"(x{v50 / b50:.2f}), p99 {v99 * 1e3:.3f} / {b99 * 1e3:.3f} ms (x{v99 / b99:.2f}), "
              f"max {vmax * 1e3:.3f} / {bmax * 1e3:.3f} ms (x{vmax / bmax:.2f})")
        if not args.no_processes:
            print("the daemons on vcan0, one process each (emulate, 4 machine controllers, system):")
            daemons(cell, folder, args.real_s)
    return 0


if __name__ == "__main__":
    sys.exit(main())
