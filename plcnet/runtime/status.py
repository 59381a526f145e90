"""The live status line and the end-of-run summary of `plcnet run`."""

from __future__ import annotations

from typing import TYPE_CHECKING

from plcnet.control.machine import MachineController
from plcnet.control.stats import ScanSummary
from plcnet.runtime.wording import EVENT_DRIVEN_SCANS, EVERY_CYCLE_SCANS, plural

if TYPE_CHECKING:
    from plcnet.runtime.cellrun import CellRun

# Classic CAN data frame, 11-bit id, 8 bytes, worst-case stuffing, plus interframe space.
_BITS_PER_FULL_FRAME = 47 + 64 + 24 + 3


def status_line(run: CellRun, wall_s: float, bitrate: int = 500_000) -> str:
    now = run.scheduler.now()
    out = run.workpieces_out
    rate = out / now * 3600 if now > 0 else 0.0
    frames_per_s = run.log.frame_count / now if now > 0 else 0.0
    load = frames_per_s * _BITS_PER_FULL_FRAME / bitrate * 100
    late = []
    for name, node in run.controllers.items():
        summary = node.stats.summary()
        late.append(f"{name} {summary.lateness_p99_s * 1e3:.1f}")
    faults = sum(len(node.faults) for node in run.controllers.values())
    hold = " HOLD" if run.system is not None and run.system.holding else ""
    return (
        f"t={now:7.2f}s out={out} ({rate:.0f}/h) late p99 ms: {', '.join(late)} "
        f"bus {frames_per_s:.0f} fr/s ~{load:.1f}% @500k faults={faults}{hold}"
    )


def global_firings(run: CellRun) -> tuple[int, int]:
    """(coordinated, direct) global firings, each firing counted once, not once per participant.

    A coordinated firing is one Fire of the coordinator; a direct one is one round of a direct
    synchronisation (both peers fire it: the more of the two sides that run here counts).
    """
    system = run.system
    coordinated = system.global_firings if system is not None else 0
    machines = [n for n in run.controllers.values() if isinstance(n, MachineController)]
    gids = {gid for m in machines for gid in m.direct_firings}
    direct = sum(max(m.direct_firings[gid] for m in machines) for gid in gids)
    return coordinated, direct


def summary_lines(run: CellRun, wall_s: float) -> list[str]:
    now = run.scheduler.now()
    out = run.workpieces_out
    if run.emulator is None:  # the machines (and the workpieces) are another process's to count
        lines = [f"cell {run.cell.name}: ran {now:.2f} s of {run.clock_name} time ({wall_s:.2f} s wall); "
                 "workpieces are counted where the machines run (plcnet emulate)"]
    else:
        lines = [f"cell {run.cell.name}: {plural(out, 'workpiece')} out in {now:.2f} s of {run.clock_name} "
                 f"time ({wall_s:.2f} s wall)"]
    if out:
        lines.append(f"  cycle time {now / out:.2f} s per workpiece, throughput {out / now * 3600:.0f}/h")
    system = run.system
    if system is not None:
        coordinated, direct = global_firings(run)
        lines.append(f"  global firings {coordinated + direct} (coordinator {coordinated}, direct {direct})")
        if system.hold_reason:
            lines.append(f"  HOLD: {system.hold_reason}")
    frames = run.log.frame_count
    lines.append(f"  bus frames {frames} ({frames / now if now else 0:.0f}/s)")
    rejected = sum(run.log.rejections.values())
    if rejected:
        lines.append(f"  rejected frames {rejected}: " + ", ".join(
            f"{node}/{reason} {n}" for (node, reason), n in sorted(run.log.rejections.items())))
    if run.controllers:
        scans = EVENT_DRIVEN_SCANS if run.wire is not None else EVERY_CYCLE_SCANS
        lines.append(f"  {scans}, scan lateness and overruns per controller:")
    for node in run.controllers.values():
        s: ScanSummary = node.stats.summary()
        lines.append(
            f"    {s.node:<8} scans {s.scans:>7}  lateness p50 {s.lateness_p50_s * 1e3:6.2f} ms  "
            f"p99 {s.lateness_p99_s * 1e3:6.2f} ms  max {s.lateness_max_s * 1e3:6.2f} ms  "
            f"overruns {s.overruns}"
        )
        for fault in node.faults:
            lines.append(f"      fault: {fault}")
    if run.emulator is not None:
        for machine, failure in run.emulator.failures().items():
            lines.append(f"  {machine} device internal fault: {failure}")
    if run.failure:
        lines.append(f"  run failed: {run.failure} (the traceback is in the recording's fault event)")
    return lines
