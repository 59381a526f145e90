"""A recorded run as the oracles read it: the firings and events of MCAP recordings as a `RunLog`.

A cell run in several processes leaves one recording per process; `recorded_log` joins them so
`global_firing_problems(..., timed=False)` judges the run as a whole.
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

from plcnet.runtime.runlog import EventRecord, FiringRecord, RunLog
from plcnet.trace.reader import TraceReader
from plcnet.trace.records import NS_PER_S, CellEvent, NetFiring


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
