"""Controllers killed with SIGKILL and started again, as separate processes on a shared bus.

Why: this is how a restart happens in production (a crash, a watchdog, an update, a power cut):
nothing of the process survives but its state file. The machines are emulated in the test's
process (they outlive the controllers, as real machines do); each controller is a `plcnet run
--node` over python-can-remote, retaining into one state directory. Every controller is killed
in turn at a seeded random moment, the system too, restarted after a random while, and the
operator resets once it is back. The cell must finish its workpieces along their route, with
every coordinated round fired once (the Fire sequence numbers on the bus go 1, 2, 3 per global
transition), every process's recordings must verify up to where they end, and a held cell must
be quiet: no more frames a second than heartbeats and machine status make.
"""

from __future__ import annotations

import random
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import pytest
from runtime_cells import PAPER_PATH, ROBOT_CELL, cell_copy

from plcnet.control.system import REFIRE_LIMIT, REFIRE_MARGIN
from plcnet.runtime.replay import verify_recording
from plcnet.testing.hil import BusMonitor, HilCell, path_problems
from plcnet.testing.oracles import route_problems
from plcnet.testing.processes import ControllerProcesses

SCALE = 0.15
CONTROLLERS = ("system", "CV1", "R", "MC", "CV2")
HOLD_ALLOWANCE = 1.25  # a held bus may carry this much over heartbeats and status (answers, and
# the machines finishing their local steps: a hold stops global transitions, not local ones)


@pytest.fixture
def fast_cell(tmp_path: Path) -> Path:
    """The paper's cell, quick, with 250 ms heartbeats: six busy Python processes on a loaded
    two-core host must not look silent (0.75 s) for the time the scheduler leaves one waiting."""
    path = cell_copy(ROBOT_CELL, tmp_path, scale=SCALE)
    text = path.read_text(encoding="utf-8")
    assert "heartbeat_ms: 100" in text
    path.write_text(text.replace("heartbeat_ms: 100", "heartbeat_ms: 250"), encoding="utf-8")
    return path


def last_state(monitor: BusMonitor, message: str) -> str | None:
    """The State of the last `message` heard (a heartbeat), or None."""
    for seen in reversed(monitor.seen):
        if seen.name == message:
            return str(seen.item.signals["State"])  # type: ignore[union-attr]
    return None


def heard_since(monitor: BusMonitor, message: str, since: float) -> bool:
    return any(s.name == message and s.time >= since for s in reversed(monitor.seen[-400:]))


def quiet_rate(cell: HilCell) -> float:
    """Frames a second of a bus where nothing happens: every heartbeat and every machine's Status."""
    database = cell.run.database
    per_second = len(CONTROLLERS) / cell.plan.heartbeat_s
    for machine in cell.plan.cell.machine_names:
        cycle_ms = database.get_message_by_name(f"{machine}_Status").cycle_time
        per_second += 1000.0 / cycle_ms
    return per_second


def hold_rates(monitor: BusMonitor) -> list[tuple[float, float, int]]:
    """(length, frames a second, Fire frames) of every stretch of at least 2 s the system's
    heartbeats said hold (a shorter one is mostly the machines finishing what they were doing)."""
    seen = monitor.seen
    spans: list[tuple[float, float]] = []
    start: float | None = None
    for s in seen:
        if s.name != "SYS_Heartbeat":
            continue
        holding = str(s.item.signals["State"]) == "hold"  # type: ignore[union-attr]
        if holding and start is None:
            start = s.time
        elif not holding and start is not None:
            spans.append((start, s.time))
            start = None
    rates = []
    for a, b in spans:
        if b - a >= 2.0:
            inside = [s for s in seen if a <= s.time < b]
            fires = sum(1 for s in inside if s.name == "SYS_Fire")
            rates.append((b - a, len(inside) / (b - a), fires))
    return rates


def fire_rounds_problems(monitor: BusMonitor) -> list[str]:
    """Per global transition, its Fire sequence numbers must go 1, 2, 3 (repeats allowed)."""
    problems = []
    by_gid: dict[int, list[int]] = {}
    for frame in monitor.fires():
        by_gid.setdefault(int(frame.signals["GlobalId"]), []).append(int(frame.signals["Sequence"]))
    for gid, seqs in by_gid.items():
        rounds = [s for k, s in enumerate(seqs) if k == 0 or s != seqs[k - 1]]
        if rounds != list(range(1, len(rounds) + 1)):
            # A Fire sent again may repeat an older round between newer ones: no round skipped
            # and none ahead of its time is what matters.
            distinct = list(dict.fromkeys(rounds))
            if distinct != list(range(1, len(distinct) + 1)):
                problems.append(f"G{gid}: {seqs}")
    return problems


def events_of(paths: list[Path]) -> list[str]:
    """The events of every recording, for a failure's message."""
    from plcnet.trace.reader import TraceReader

    lines = []
    for path in paths:
        for message in TraceReader(path).messages(["/cell/events"]):
            body = message.data
            if body["kind"] not in ("info",):
                lines.append(f"{path.stem} {message.log_time / 1e9:.2f} {body['kind']} {body['text']}")
    return lines


class Scenario:
    """Drives the processes from inside the plant's run loop (its stop condition)."""

    def __init__(self, cell: HilCell, controllers: ControllerProcesses, monitor: BusMonitor,
                 rng: random.Random, victims: list[str]) -> None:
        self.cell, self.controllers, self.monitor, self.rng = cell, controllers, monitor, rng
        self.victims = victims
        self.step: Callable[[], bool] = self._wait_running
        self.due = cell.now + rng.uniform(1.0, 3.0)
        self.victim = ""
        self.done_at_out: int | None = None
        self.log: list[str] = []

    def __call__(self) -> bool:
        dead = {n: c for n, c in self.controllers.alive().items() if c is not None}
        assert not dead, (dead, {n: self.controllers.log(n)[-800:] for n in dead})
        return self.step()

    def _wait_running(self) -> bool:
        if self.cell.now < self.due:
            return False
        states = {last_state(self.monitor, f"{'SYS' if n == 'system' else n}_Heartbeat")
                  for n in CONTROLLERS}
        if states != {"run"}:
            return False  # every controller up and running before the next is killed
        if not self.victims:
            self.done_at_out = self.cell.run.workpieces_out
            self.step = self._finish
            return False
        self.victim = self.victims.pop(0)
        self.controllers.kill(self.victim)
        self.log.append(f"{self.cell.now:.2f} killed {self.victim}")
        self.due = self.cell.now + self.rng.uniform(0.3, 2.0)
        self.step = self._restart
        return False

    def _restart(self) -> bool:
        if self.cell.now < self.due:
            return False
        self.controllers.start(self.victim)
        self.log.append(f"{self.cell.now:.2f} started {self.victim}")
        self.started = self.monitor.seen[-1].time if self.monitor.seen else 0.0
        self.step = self._back
        return False

    def _back(self) -> bool:
        beat = f"{'SYS' if self.victim == 'system' else self.victim}_Heartbeat"
        if not heard_since(self.monitor, beat, self.started):
            return False
        states = {n: last_state(self.monitor, f"{'SYS' if n == 'system' else n}_Heartbeat")
                  for n in CONTROLLERS}
        if any(state != "run" for name, state in states.items() if name != "system"):
            return False  # still rejoining (its heartbeat says init until its machine's Status)
        if states["system"] == "hold":
            self.controllers.reset()
            self.log.append(f"{self.cell.now:.2f} reset")
        self.due = self.cell.now + self.rng.uniform(1.0, 3.0)
        self.step = self._wait_running
        return False

    def _finish(self) -> bool:
        assert self.done_at_out is not None
        return self.cell.run.workpieces_out >= self.done_at_out + 2


@pytest.mark.parametrize("seed", [2])  # one kill order in the suite; any seed reproduces its own
def test_every_controller_killed_in_turn_and_restarted_the_cell_finishes(
    remote_bus: str, hil_cell, fast_cell: Path, tmp_path: Path, seed: int
) -> None:
    rng = random.Random(seed)
    victims = list(CONTROLLERS)
    rng.shuffle(victims)
    cell: HilCell = hil_cell(fast_cell, clock="real", bus=remote_bus, nodes=())
    monitor = cell.monitor()
    with ControllerProcesses(fast_cell, remote_bus, tmp_path) as controllers:
        for name in ("CV1", "R", "MC", "CV2", "system"):
            controllers.start(name)
        scenario = Scenario(cell, controllers, monitor, rng, victims)
        finished = cell.run_until(scenario, timeout=120.0)
        states = {n: last_state(monitor, f"{'SYS' if n == 'system' else n}_Heartbeat") for n in CONTROLLERS}
        codes = controllers.stop()
    if not finished:
        diagnosis = tmp_path / "diagnosis.txt"
        diagnosis.write_text("\n".join([*scenario.log, str(states), str(cell.where()),
                                        *events_of(controllers.recordings)]))
    assert finished, f"stuck: see {tmp_path / 'diagnosis.txt'}"
    assert codes == dict.fromkeys(CONTROLLERS, 0), {n: controllers.log(n)[-600:] for n in codes}
    assert route_problems(cell.plant) == []
    assert path_problems(cell.plant, PAPER_PATH) == []
    assert cell.plant.check_conservation()
    assert fire_rounds_problems(monitor) == []
    assert sum(monitor.rejected.values()) <= 2 * len(CONTROLLERS), monitor.rejected
    quiet = quiet_rate(cell)
    for length, rate, fires in hold_rates(monitor):
        assert rate <= quiet * HOLD_ALLOWANCE, (length, rate, quiet)
        # No Fire storm: the recent Fires a node missed, each sent again at most REFIRE_LIMIT times.
        assert fires <= REFIRE_LIMIT * (REFIRE_MARGIN + 4), (length, fires)
    for path in controllers.recordings:
        report = verify_recording(path)
        assert report.divergence is None, (path.name, report.lines())
        assert (report.truncation is not None) == (path in controllers.killed), path.name


def test_a_power_cut_of_every_controller_comes_back_and_a_reset_plant_needs_home(
    remote_bus: str, hil_cell, fast_cell: Path, tmp_path: Path
) -> None:
    """All controllers killed at once and started again: the cell goes on from their retained
    states, no reset needed. Then the plant is reset as well (machines back at rest, parts gone):
    the retained states contradict the machines, a controller says so and the cell holds;
    `plcnet home` (which clears the retained states) makes it startable from its initial marking."""
    cell: HilCell = hil_cell(fast_cell, clock="real", bus=remote_bus, nodes=())
    with ControllerProcesses(fast_cell, remote_bus, tmp_path) as controllers:
        for name in ("CV1", "R", "MC", "CV2", "system"):
            controllers.start(name)
        assert cell.run_until(lambda: cell.run.workpieces_out >= 1, timeout=60.0), cell.where()
        cell.run_for(0.7)  # mid-way through the next workpiece
        for name in CONTROLLERS:
            controllers.kill(name)
        cell.run_for(1.0)
        for name in CONTROLLERS:
            controllers.start(name)
        out = cell.run.workpieces_out
        assert cell.run_until(lambda: cell.run.workpieces_out >= out + 2, timeout=60.0), (
            cell.where(), cell.faults(), {n: controllers.log(n)[-600:] for n in CONTROLLERS})
        assert route_problems(cell.plant) == [] and path_problems(cell.plant, PAPER_PATH) == []

        # The plant loses power too: mid-task controllers meet machines at rest.
        cell.run_until(lambda: bool(cell.plant.where()), timeout=30.0)
        for name in CONTROLLERS:
            controllers.kill(name)
        cell.close()
        plant: HilCell = hil_cell(fast_cell, clock="real", bus=remote_bus, nodes=())
        monitor = plant.monitor()
        for name in CONTROLLERS:
            controllers.start(name)
        assert plant.run_until(lambda: last_state(monitor, "SYS_Heartbeat") == "hold", timeout=30.0)
        faults = [f for f in monitor.frames() if f.name.endswith("_Fault")]
        assert {str(f.signals["Code"]) for f in faults} <= {"mismatch"} and faults, faults
        controllers.stop()

        home = subprocess.Popen(
            [sys.executable, "-m", "plcnet", "home", str(fast_cell), "--bus", remote_bus,
             "--state-dir", str(controllers.state_dir)],
            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        plant.run_until(lambda: home.poll() is not None, timeout=60.0)
        output = home.communicate(timeout=30)[0]
        assert home.returncode == 0, output
        assert "retained states removed" in output
        assert not list(controllers.state_dir.glob("*.state.json"))

        for name in ("CV1", "R", "MC", "CV2", "system"):
            controllers.start(name)
        started = len(controllers.recordings) - len(CONTROLLERS)
        ran = plant.run_until(lambda: plant.run.workpieces_out >= 2, timeout=60.0)
        codes = controllers.stop()
        if not ran:
            (tmp_path / "diagnosis.txt").write_text(
                "\n".join([output, *events_of(controllers.recordings[started:])]))
        assert ran, f"stuck after home: see {tmp_path / 'diagnosis.txt'}"
    assert codes == dict.fromkeys(CONTROLLERS, 0), {n: controllers.log(n)[-600:] for n in codes}
    assert route_problems(plant.plant) == [] and path_problems(plant.plant, PAPER_PATH) == []
