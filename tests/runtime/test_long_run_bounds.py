"""A run that lasts weeks keeps bounded history: the log's last firings and events, a fixed ring
of scan lateness, and counts of everything.

Why: `plcnet run` as a daemon kept every firing, every event and a ring of Python floats that
grew for the first quarter hour; the summary, the status line and the tests must read the same
figures from the bounded history as they did from the whole one.
"""

from __future__ import annotations

import random
from collections.abc import Iterator

import numpy as np
import pytest
from runtime_cells import ROBOT_CELL

from plcnet.cell import load_cell
from plcnet.control.stats import ScanStats, percentiles
from plcnet.net.engine import Firing
from plcnet.runtime.cellrun import EVENT_KEEP, LOG_KEEP, CellRun
from plcnet.runtime.plan import plan_for_cell
from plcnet.runtime.runlog import Recent, RunLog
from plcnet.runtime.status import summary_lines
from plcnet.testing.hil import private_bus


def test_lateness_percentiles_are_over_the_last_window_scans() -> None:
    stats = ScanStats("R", 0.01, window=100)
    rng = random.Random(7)
    values = [rng.uniform(0.0, 0.002) for _ in range(1000)]
    for value in values:
        stats.add(value, 0.001)
    summary = stats.summary()
    assert summary.scans == 1000
    assert stats.recent_lateness().size == 100
    assert (summary.lateness_p50_s, summary.lateness_p99_s) == percentiles(values[-100:], (0.5, 0.99))
    assert summary.lateness_max_s == max(values)  # the maximum is of every scan


def test_the_ring_has_its_size_before_the_first_scan() -> None:
    stats = ScanStats("R", 0.01, window=1000)
    ring = stats.recent_lateness().base
    assert isinstance(ring, np.ndarray) and ring.nbytes == 1000 * 8
    assert stats.summary().lateness_p99_s == 0.0 and stats.recent_lateness().size == 0
    stats.add(0.003, 0.0)
    assert stats.summary().lateness_p50_s == 0.003
    with pytest.raises(ValueError):
        ScanStats("R", 0.01, window=0)


def test_a_recent_list_keeps_its_last_items_and_counts_the_rest() -> None:
    recent: Recent[int] = Recent(keep=8)
    for n in range(100):
        recent.append(n)
        assert 8 <= len(recent) <= 10 or len(recent) == n + 1
    assert recent[-1] == 99 and list(recent) == list(range(100 - len(recent), 100))
    assert recent.total == 100 and recent.dropped == 100 - len(recent)
    everything: Recent[int] = Recent()
    for n in range(100):
        everything.append(n)
    assert everything == list(range(100)) and everything.dropped == 0


PLACES = ("p0", "p1", "p2", "p3")


def _firing(n: int) -> Firing:
    """Transition t<n mod 4> marking place p<n mod 4> alone."""
    return Firing(f"t{n % 4}", (), (), (), 1 << (n % 4), PLACES)


def test_a_bounded_log_shares_markings_and_counts_every_firing() -> None:
    log = RunLog(keep=50, keep_events=20)
    for n in range(400):
        log.firing(float(n), "R", _firing(n), None)
        if n % 10 == 0:
            log.event(float(n), "global", "system", f"G{n % 3} fired", gid=f"G{n % 3}")
    assert 50 <= len(log.firings) <= 62 and log.firing_count == 400
    assert [f.time for f in log.firings] == [float(n) for n in range(400 - len(log.firings), 400)]
    assert 20 <= len(log.events) <= 25 and log.event_count == 40
    assert log.events[-1].time == 390.0 and log.events[-1].fields == (("gid", "G0"),)
    assert not log.complete
    assert {f.marking for f in log.firings} == {frozenset({p}) for p in PLACES}
    assert len({id(f.marking) for f in log.firings}) == 4  # one object per marking, however many records
    whole = RunLog()
    whole.firing(0.0, "R", _firing(0), None)
    assert whole.complete and whole.firing_count == 1


@pytest.fixture(scope="module")
def bounded_run() -> Iterator[CellRun]:
    plan = plan_for_cell(load_cell(ROBOT_CELL))
    with CellRun(plan, bus=private_bus(), clock="sim", log_keep=100, event_keep=2) as run:
        run.run(workpieces=6, until=6 * 30.0)
        run.hold_and_stop()
        yield run


def test_a_runs_log_keeps_its_last_firings_and_counts_them_all(bounded_run: CellRun) -> None:
    log = bounded_run.log
    assert bounded_run.workpieces_out >= 6
    assert 100 <= len(log.firings) <= 125
    assert log.firing_count == sum(node.firings for node in bounded_run.controllers.values())
    assert log.firing_count > 125 and not log.complete
    assert 2 <= len(log.events) <= 3 and log.events[-1].kind == "stop"
    assert log.event_count == len(log.events) + log.events.dropped > 6  # a start per node, globals
    times = [f.time for f in log.firings]
    assert times == sorted(times) and times[-1] <= bounded_run.scheduler.now()
    lines = summary_lines(bounded_run, 1.0)
    assert any(f"{bounded_run.workpieces_out} workpieces out" in line for line in lines)


def test_a_run_by_default_keeps_a_tests_whole_log() -> None:
    plan = plan_for_cell(load_cell(ROBOT_CELL))
    with CellRun(plan, bus=private_bus(), clock="sim") as run:
        assert (run.log.keep, run.log.keep_events) == (LOG_KEEP, EVENT_KEEP)
        run.run(workpieces=2, until=60.0)
        assert run.log.complete
        assert len(run.log.firings) == sum(node.firings for node in run.controllers.values())
