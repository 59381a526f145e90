"""The paper's cell in real time: in one process, and as separate processes over python-can-remote
(the system controller and each machine controller a `plcnet run --node`, the machines a
`plcnet emulate`), stopped by SIGTERM. Timings are the cell's × 0.15 (process_s 0.3) so a
workpiece takes about a second."""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from runtime_cells import PAPER_PATH, ROBOT_CELL, cell_copy

from plcnet.cell import load_cell
from plcnet.fieldbus import cell_database
from plcnet.runtime.plan import plan_for_cell
from plcnet.testing.hil import (
    BusMonitor,
    HilCell,
    global_firing_problems,
    path_problems,
    recorded_log,
)

SCALE = 0.15
WORKPIECES = 3


@pytest.fixture
def fast_cell(tmp_path: Path) -> Path:
    return cell_copy(ROBOT_CELL, tmp_path, scale=SCALE)


def test_the_cell_in_real_time_in_one_process(hil_cell, fast_cell: Path) -> None:
    cell: HilCell = hil_cell(fast_cell, clock="real")
    started = time.monotonic()
    assert cell.run_workpieces(WORKPIECES, timeout=30.0), (cell.where(), cell.holds(), cell.faults())
    wall = time.monotonic() - started
    assert cell.run_until(lambda: not cell.holding() and cell.settle(timeout=0.5), 2.0)
    assert abs(cell.now - wall) < 0.5  # the clock is the wall clock
    assert cell.faults() == [] and cell.holds() == []
    assert path_problems(cell.plant, PAPER_PATH) == []
    # Each participant fires its part in its first scan after the Fire reached it.
    cycle = max(c.cycle_s for c in cell.plan.controllers)
    lateness = max(node.stats.summary().lateness_max_s for node in cell.run.controllers.values())
    assert global_firing_problems(cell.log, cell.plan, within=2 * cycle + lateness) == []
    assert all(node.stats.scans > 0.5 * cell.now / node.me.cycle_s
               for node in cell.run.controllers.values())  # it scanned every cycle, not on demand


def _spawn(args: list[str], log: Path) -> subprocess.Popen[bytes]:
    """A plcnet process working in the test's folder (default recordings land there)."""
    with log.open("wb") as out:
        return subprocess.Popen([sys.executable, "-m", "plcnet", *args], stdin=subprocess.DEVNULL,
                                stdout=out, stderr=subprocess.STDOUT, cwd=log.parent)


def test_the_cell_as_separate_processes_over_a_remote_bus(remote_bus: str, fast_cell: Path,
                                                          tmp_path: Path) -> None:
    cell = load_cell(fast_cell)
    nodes = ["system", *cell.machine_names]
    monitor = BusMonitor(remote_bus, cell_database(cell))
    processes: dict[str, subprocess.Popen[bytes]] = {}
    logs = {name: tmp_path / f"{name}.log" for name in [*nodes, "emulate"]}
    try:
        # Power-up order: the machines, then their controllers, then the coordinator (which
        # holds the cell if a node it knows of is silent for 3 heartbeats, even at start).
        processes["emulate"] = _spawn(["emulate", str(fast_cell), "--bus", remote_bus,
                                       "--clock", "real", "--quiet"], logs["emulate"])
        up = monitor.wait_until(lambda: {f.name for f in monitor.frames()} >= {
            f"{m}_Status" for m in cell.machine_names}, timeout=60.0)
        assert up, logs["emulate"].read_text(errors="replace")
        for name in [*cell.machine_names, "system"]:
            processes[name] = _spawn(
                ["run", str(fast_cell), "--node", name, "--bus", remote_bus, "--clock", "real",
                 "--quiet", "--record", str(tmp_path / f"{name}.mcap")], logs[name])
            if name != "system":
                beat = f"{name}_Heartbeat"
                assert monitor.wait_until(lambda beat=beat: bool(monitor.frames(beat)), 60.0), name
        # The last global transition of the conceptual net (G6, end of carrying out) once a
        # workpiece: count its Fire frames on the bus.
        last = max(g.number for g in plan_for_cell(cell).globals if "system" in g.participants)
        done = monitor.wait_until(lambda: len(monitor.fires(last)) >= WORKPIECES, timeout=60.0)
        exited = {name: p.poll() for name, p in processes.items()}
        assert done, (exited, len(monitor.fires()), monitor.rejected)
        for process in processes.values():
            process.send_signal(signal.SIGTERM)
        codes = {name: process.wait(timeout=20) for name, process in processes.items()}
    finally:
        for process in processes.values():
            if process.poll() is None:
                process.kill()
                process.wait(timeout=10)
        monitor.close()
    assert codes == dict.fromkeys(codes, 0), {n: logs[n].read_text(errors="replace")[-600:] for n in codes}
    summary = logs["system"].read_text()
    assert "stopped by SIGTERM" in summary and "HOLD" not in summary
    assert "plcnet emulate: stopped" in logs["emulate"].read_text()
    # Every coordinated Fire once per firing: sequence numbers go 1, 2, 3... per global, each new
    # one the next (a Fire sent again for a participant that missed it, or whose heartbeat left
    # before it read it on a busy host, repeats a number already sent, and changes nothing).
    for number in {f.signals["GlobalId"] for f in monitor.fires()}:
        seqs = [f.signals["Sequence"] for f in monitor.fires(number)]
        firsts = list(dict.fromkeys(seqs))
        assert firsts == list(range(1, len(firsts) + 1)), (number, seqs)
    assert sum(monitor.rejected.values()) == 0
    # Every part of every global transition fired once per firing, in whichever process; the last
    # may have been half way when SIGTERM came.
    log = recorded_log(tmp_path / f"{name}.mcap" for name in nodes)
    assert global_firing_problems(log, plan_for_cell(cell), allow_in_flight=True, timed=False) == []
    assert sum(1 for f in log.firings_of("system") if f.gid == "G6") >= WORKPIECES

