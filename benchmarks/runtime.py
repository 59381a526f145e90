"""Benchmark: the runtime on the paper's cell (cells/robot_cell.yaml).

Run: `python benchmarks/runtime.py [--workpieces N] [--real-s S] [--speed-workpieces M]`. In one
process it prints:

- the simulated clock as `plcnet run --clock sim` runs it (the whole run: build, run, recording
  finished), M workpieces (default 100) of the paper's cell on plcnet-sim (500 kbit/s, every frame
  timed) and on python-can's virtual bus, each with and without recording, and the two-robot cell
  with recording: simulated seconds per wall second (real time: a recording is written by a
  second process beside the run, so run it on an otherwise idle machine with two cores), targets
  >= 200x with recording, >= 400x without, >= 150x for the two-robot cell, each against the
  virtual bus without recording (the baseline, same run), and the CPU seconds of the run's process
  and of the recorder process, with simulated seconds per CPU second of both together;
- simulated seconds per wall second for N workpieces on the simulated clock, event-driven scans
  against scanning every cycle (the baseline, same run), target >= 1000x;
- scan lateness p50/p99/max per node in real time at 10 ms and at 1 ms cycles (a copy of the
  cell with scan_ms 1 for every node, timings x 0.15 so work happens in S seconds);
- CAN frames per global firing (Report + Fire + Sync frames, attributed to their global id)
  against the floor: one Report per machine participant and one Fire (coordinated), request and
  reply (direct);
- the workpiece cycle time in steady state against the one computed from the cell's timings
  along the critical loop (see `critical_cycle`).
"""

from __future__ import annotations

import argparse
import itertools
import re
import resource
import subprocess
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path

from plcnet.cell import load_cell
from plcnet.cell.model import Cell, MachineKind
from plcnet.control.plan import SYSTEM, Via
from plcnet.fieldbus import function_of, messages_by_id
from plcnet.runtime.cellrun import CellRun
from plcnet.runtime.launch import build_run, open_recording
from plcnet.runtime.plan import plan_for_cell
from plcnet.testing.hil import COORDINATION, coordination_floor, fire_times, private_bus

ROOT = Path(__file__).resolve().parents[1]
CELL = ROOT / "cells" / "robot_cell.yaml"
TWO_ROBOTS = ROOT / "cells" / "two_robot_cell.yaml"
SPEED_TARGET = 1000.0
TARGETS = {(True, CELL): 200.0, (False, CELL): 400.0, (True, TWO_ROBOTS): 150.0}  # (recorded, cell)


def cli_speed(
    cell: Path, workpieces: int, bus: str | None, folder: Path | None
) -> tuple[float, float, float, float]:
    """(simulated s, wall s, CPU s of this process, CPU s of its children) of a whole `plcnet run
    --clock sim` of the cell: built as the command builds it, recorded to `folder` (None: not
    recorded) and the recording finished (by the recorder process the command forks for it)."""
    wall, cpu = time.perf_counter(), time.process_time()
    children = _children_cpu()
    run, _plan = build_run(cell, bus=bus, clock="sim")
    path = None if folder is None else folder / f"{cell.stem}-{bus or 'sim'}.mcap".replace(":", "_")
    with run, open_recording(run, path, bus, "sim") as recording:
        run.start()
        run.run(stop=lambda: run.workpieces_out >= workpieces or run.holding)
        run.hold_and_stop()
        if recording is not None:
            recording.finish(run)
    return (run.scheduler.now(), time.perf_counter() - wall, time.process_time() - cpu,
            _children_cpu() - children)


def _children_cpu() -> float:
    """CPU seconds of this process's children that have ended (the recorder processes)."""
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def speeds(workpieces: int) -> None:
    """Real time (wall) is the figure against the targets: a recorded run's recording is
    written by a second process, on the second core, beside the run (`plcnet.runtime.
    recorder_process`); the CPU of both is printed too, and what the run's process alone took."""
    rows = [(CELL, None, False), (CELL, None, True), (CELL, "virtual:bench", False),
            (CELL, "virtual:bench", True), (TWO_ROBOTS, None, True)]
    results = {}
    with tempfile.TemporaryDirectory() as folder:
        for cell, bus, recorded in rows:
            into = Path(folder) if recorded else None
            results[cell, bus, recorded] = cli_speed(cell, workpieces, bus, into)
    base_sim, base_wall, _, _ = results[CELL, "virtual:bench", False]
    for (cell, bus, recorded), (sim, wall, cpu, children) in results.items():
        target = TARGETS.get((recorded, cell)) if bus is None else None
        goal = f", target {target:,.0f}x: {sim / wall / target:.2f} of it" if target else ""
        kept = "recorded" if recorded else "not recorded"
        print(f"  {cell.stem:<15} {bus or 'plcnet-sim 500k':<15} {kept:<12} "
              f"{sim:7.1f} s sim in {wall:6.2f} s wall ({sim / wall:5.0f}x; "
              f"{sim / wall / (base_sim / base_wall):.2f} of the virtual bus unrecorded), CPU "
              f"{cpu:6.2f} s run + {children:5.2f} s recorder ({sim / (cpu + children):5.0f}x)"
              f"{goal}")


def simulated_speed(workpieces: int, event_driven: bool) -> tuple[float, float, CellRun]:
    plan = plan_for_cell(load_cell(CELL))
    run = CellRun(plan, bus=private_bus(), clock="sim", event_driven=event_driven)
    started = time.perf_counter()
    run.run(workpieces=workpieces, until=workpieces * 30.0)
    wall = time.perf_counter() - started
    run.close()
    return run.scheduler.now(), wall, run


def scaled_copy(folder: Path, scale: float, scan_ms: float) -> Path:
    """The cell with timings x scale and every node's scan cycle scan_ms."""
    text = CELL.read_text(encoding="utf-8")
    text = re.sub(r"(\w+_s): ([0-9.]+)", lambda m: f"{m.group(1)}: {float(m.group(2)) * scale:g}", text)
    text = re.sub(r"scan_ms: [0-9.]+", f"scan_ms: {scan_ms:g}", text)
    text = re.sub(r"(\n    node: \d+)", rf"\1\n    scan_ms: {scan_ms:g}", text)
    text += f"\nlibrary: {(CELL.parent / 'library').as_posix()}\n"
    path = folder / f"robot_cell_{scan_ms:g}ms.yaml"
    path.write_text(text, encoding="utf-8")
    return path


def lateness(folder: Path, scan_ms: float, seconds: float) -> None:
    plan = plan_for_cell(load_cell(scaled_copy(folder, 0.15, scan_ms)))
    run = CellRun(plan, bus=private_bus(), clock="real")
    run.run(until=seconds)
    run.hold_and_stop()
    out = run.workpieces_out
    run.close()
    faults = [f"{name}: {fault}" for name, node in run.controllers.items() for fault in node.faults]
    hold = run.system.hold_reason if run.system else None
    print(f"  {scan_ms:g} ms cycle, {seconds:g} s real time, {out} workpieces out"
          + (f", HOLD ({hold}; faults: {'; '.join(faults)})" if hold or faults else "") + ":")
    for name, node in run.controllers.items():
        s = node.stats.summary()
        print(f"    {name:<7} scans {s.scans:>6}  lateness p50 {s.lateness_p50_s * 1e3:6.3f} ms  "
              f"p99 {s.lateness_p99_s * 1e3:6.3f} ms  max {s.lateness_max_s * 1e3:7.3f} ms  "
              f"overruns {s.overruns}  skipped {s.skipped}")


def frames_per_firing(workpieces: int) -> None:
    plan = plan_for_cell(load_cell(CELL))
    run = CellRun(plan, bus=private_bus(), clock="sim", keep_frames=True)
    run.run(workpieces=workpieces, until=workpieces * 30.0)
    run.close()
    by_id = messages_by_id(run.database)
    by_number = plan.by_number()
    frames: Counter[str] = Counter()
    for _, _, msg in run.log.frames:
        message = by_id.get(msg.arbitration_id)
        if message is None or function_of(message.name) not in COORDINATION:
            continue
        signals = message.decode(msg.data)
        number = signals.get("GlobalId", signals.get("SyncId"))
        frames[by_number[int(number)].gid] += 1
    fires = Counter({gid: len(t) for gid, t in fire_times(run.log).items()})
    for spec in plan.globals:
        if spec.via is Via.DIRECT:
            responder = spec.machines[1]
            fires[spec.gid] = sum(1 for f in run.log.firings if f.gid == spec.gid and f.node == responder)
    total_floor = coordination_floor(plan, fires)
    print(f"  {workpieces} workpieces, {sum(fires.values())} global firings, "
          f"{sum(frames.values())} coordination frames, floor {total_floor} "
          f"(x{sum(frames.values()) / total_floor:.3f})")
    for spec in plan.globals:
        count = fires[spec.gid]
        floor = len(spec.machines) + 1 if spec.via is Via.COORDINATOR else 2
        per = frames[spec.gid] / count if count else float("nan")
        who = "+".join(spec.participants)
        print(f"    {spec.gid:<3} {spec.via.value:<11} {who:<22} {count:>4} firings  "
              f"{per:5.2f} frames each (floor {floor}: participants {len(spec.participants)}"
              f"{', system fires' if SYSTEM in spec.participants else ''})")


def critical_cycle(cell: Cell) -> tuple[float, list[tuple[str, float]]]:
    """The steady-state time per workpiece of a one-robot cell like the paper's, from its timings.

    One robot serves loading (CV1 -> MC) and unloading (MC -> CV2), unloading first. The loop
    that repeats once a workpiece runs through the machining center and the robot in series:
    MC processes; the robot goes from home to the MC (while the vice opens), enters, grips,
    leaves, turns to CV2, enters, releases, leaves (end of unloading); goes home; then loads the
    next part already waiting on CV1: enters, grips, leaves, turns to the MC, enters, releases,
    the vice clamps, leaves (end of loading), and MC processes again. The robot's way home after
    loading, and both conveyors' carrying, overlap with that loop (checked: each conveyor's own
    loop is shorter). Every step is a firmware command of the cell's timings; a move to where the
    robot already is takes no time (the firmware's rule).
    """
    by_kind = {m.kind: m for m in cell.machines}
    robot, mc = by_kind[MachineKind.ROBOT], by_kind[MachineKind.MACHINING_CENTER]
    conveyors = [m for m in cell.machines if m.kind is MachineKind.CONVEYOR]
    r, c = robot.timing, mc.timing
    steps = [
        ("MC process", c("process_s")),
        ("R move home -> S31 (vice unclamps meanwhile)", max(r("move_s"), c("unclamp_s"))),
        ("R approach S32, grip, retreat", r("approach_s") + r("grip_s") + r("retreat_s")),
        ("R move S31 -> S42", r("move_s")),
        ("R approach S41, release, retreat", r("approach_s") + r("release_s") + r("retreat_s")),
        ("R home S42 -> S11", r("move_s")),
        ("R approach S12, grip, retreat (move S11: already there)",
         r("approach_s") + r("grip_s") + r("retreat_s")),
        ("R move S11 -> S31", r("move_s")),
        ("R approach S32, release", r("approach_s") + r("release_s")),
        ("MC clamp", c("clamp_s")),
        ("R retreat", r("retreat_s")),
    ]
    loop = sum(t for _, t in steps)
    # A conveyor's own loop: carrying plus the robot's time at it; it must not be the longer one.
    for conveyor in conveyors:
        own = conveyor.timing("carry_s") + r("approach_s") + r("grip_s") + r("retreat_s")
        loop = max(loop, own)
    return loop, steps


def cycle_time(run: CellRun) -> tuple[float, float]:
    """Steady-state time between consecutive workpieces: the median gap of G6 (end of carrying
    out), and the mean over the whole run."""
    g6 = fire_times(run.log).get("G6", [])
    gaps = sorted(b - a for a, b in itertools.pairwise(g6))
    return gaps[len(gaps) // 2], run.scheduler.now() / max(1, run.workpieces_out)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--workpieces", type=int, default=20)
    parser.add_argument("--real-s", type=float, default=4.0)
    parser.add_argument("--speed-workpieces", type=int, default=100)
    parser.add_argument("--no-vcan", action="store_true",
                        help="skip the same figures on vcan0 (runtime_vcan.py, in a user-mode Linux guest)")
    args = parser.parse_args()

    print(f"plcnet run --clock sim, {args.speed_workpieces} workpieces, the whole command in this process:")
    speeds(args.speed_workpieces)

    print(f"simulated clock, {args.workpieces} workpieces of {CELL.name}:")
    sim, wall, run = simulated_speed(args.workpieces, event_driven=True)
    base_sim, base_wall, _ = simulated_speed(max(2, args.workpieces // 4), event_driven=False)
    speed, base = sim / wall, base_sim / base_wall
    print(f"  event-driven scans: {sim:.1f} s simulated in {wall:.2f} s wall = {speed:,.0f}x real time "
          f"(target {SPEED_TARGET:,.0f}x: {speed / SPEED_TARGET:.2f} of it)")
    print(f"  baseline, every scan every cycle: {base_sim:.1f} s in {base_wall:.2f} s = {base:,.0f}x; "
          f"event-driven is {speed / base:.1f}x faster")

    print("scan lateness, real clock, in-process virtual bus:")
    with tempfile.TemporaryDirectory() as folder:
        for scan_ms in (10.0, 1.0):
            lateness(Path(folder), scan_ms, args.real_s)

    print("CAN frames per global firing (simulated clock):")
    frames_per_firing(min(args.workpieces, 10))

    print("workpiece cycle time:")
    computed, steps = critical_cycle(load_cell(CELL))
    steady, mean = cycle_time(run)
    for name, seconds in steps:
        print(f"    {seconds:5.2f} s  {name}")
    print(f"  computed critical loop {computed:.3f} s; measured steady state {steady:.3f} s "
          f"(x{steady / computed:.3f}: {steady - computed:+.3f} s of scans and handshakes per "
          f"workpiece), mean with start-up {mean:.3f} s")

    if not args.no_vcan:
        # Lateness and frames per global firing on a real kernel CAN stack, beside the virtual bus:
        # runtime_vcan.py boots the user-mode Linux guest with vcan0 itself when the host has none.
        print("on SocketCAN vcan0 (benchmarks/runtime_vcan.py):", flush=True)
        return subprocess.call([sys.executable, str(Path(__file__).with_name("runtime_vcan.py"))])
    return 0


if __name__ == "__main__":
    sys.exit(main())
