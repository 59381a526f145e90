"""Recorded runs for tests: the firings and events of MCAP recordings as a `RunLog`, and a run with
faults, a hold and a reset recorded as a differential replay needs it.

A cell run in several processes leaves one recording per process; `recorded_log` joins them so
`global_firing_problems(..., timed=False)` judges the run as a whole. `record_faults_hold_and_reset`
makes the recording that takes a controller through every fault path a replay compares: frames
lost, doubled and corrupted by a machine's firmware, a controller that falls silent (the cell
holds), comes back, and the operator's reset.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

from plcnet.runtime.runlog import EventRecord, FiringRecord, RunLog
from plcnet.testing.hilcell import start_cell
from plcnet.trace.reader import TraceReader
from plcnet.trace.records import NS_PER_S, CellEvent, NetFiring

# A machine's firmware losing, doubling and corrupting 3 % of its frames each (the cell file's syntax).
LOSSY_FIRMWARE: Mapping[str, Any] = {"drop": 0.03, "corrupt": 0.03, "duplicate": 0.03, "seed": 5}


def recorded_log(paths: Iterable[str | Path]) -> RunLog:
    """The firings and events of one or more MCAP recordings (e.g. one per process) as a RunLog.

    Each process records on its own clock, so times of different files are not comparable. A
    damaged recording raises `plcnet.trace.CorruptRecording`.
    """
    log = RunLog()
    for path in paths:
        for record in TraceReader(path).records(NetFiring, CellEvent):
            time = record.time_ns / NS_PER_S
            if isinstance(record, NetFiring):
                log.firings.append(FiringRecord(time, record.controller, record.transition,
                                                record.global_id, frozenset(record.marking)))
            else:
                log.events.append(EventRecord(time, record.kind.value, record.node or "", record.text,
                                              tuple(sorted(record.fields.items()))))
    return log


def record_faults_hold_and_reset(
    cell: str | Path,
    path: Path,
    *,
    firmware_faults: Mapping[str, Mapping[str, Any]],
    silent: str,
    silent_s: tuple[float, float] = (3.0, 4.0),
    reset_s: float = 4.5,
    timeout_s: float = 60.0,
) -> Path:
    """Record `cell` on the simulated clock with `firmware_faults` (the cell file's syntax), the
    controller `silent` crashed at `silent_s[0]` and resumed at `silent_s[1]`, the operator's reset
    at `reset_s`, until the first workpiece is out. Raises AssertionError if none comes out."""
    hil = start_cell(cell, faults=firmware_faults, record=path)
    try:
        run = hil.run
        run.start()
        node = run.machine(silent)
        run.scheduler.after(silent_s[0], node.crash, "test.crash")
        run.scheduler.after(silent_s[1], node.resume, "test.resume")
        run.scheduler.after(reset_s, run.reset, "test.reset")
        if not hil.run_until(lambda: run.workpieces_out >= 1, timeout=timeout_s):
            raise AssertionError(f"{cell}: no workpiece out within {timeout_s} s")
    finally:
        hil.close()
    return path
