"""The cell under test: a whole cell (or some of its nodes) on a bus with emulated machines.

`start_cell` builds it as `plcnet run` does, on a private bus channel and either clock, with
device faults injected; `HilCell.run_until` runs it until a condition holds, and answers what a
test asks: what fired and when, what went over the bus (`monitor`), each controller's marking,
where each workpiece is, the path and route of each finished one. The checks of what it did are
the oracles (`plcnet.testing.oracles`).
"""

from __future__ import annotations

import uuid
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path
from typing import Any

from plcnet.cell.model import Cell
from plcnet.clock import Scheduler
from plcnet.control.node import ControllerNode
from plcnet.control.plan import SYSTEM, CellPlan
from plcnet.devices.plant import Plant
from plcnet.devices.route import RouteStep
from plcnet.rulebook import checked, load
from plcnet.runtime.cellrun import CellRun
from plcnet.runtime.launch import open_recording
from plcnet.runtime.plan import plan_for_design
from plcnet.runtime.runlog import RunLog
from plcnet.testing.monitor import BusMonitor
from plcnet.testing.oracles import in_flight, interlock_problems, workpiece_paths


def private_bus() -> str:
    """A virtual bus channel of its own, so tests in one process never hear each other."""
    return f"virtual:hil-{uuid.uuid4().hex[:12]}"


def plan_of(cell: str | Path | Cell | CellPlan) -> CellPlan:
    """A plan as `plcnet run` makes it: a cell file or `Cell` goes through the rule book."""
    if isinstance(cell, CellPlan):
        return cell
    loaded = checked(cell) if isinstance(cell, Cell) else load(cell)
    return plan_for_design(loaded.design)


class HilCell:
    """A `CellRun` with the questions a test asks of it. Close it (or use `with`)."""

    def __init__(self, run: CellRun, bus: str, record: str | Path | None = None) -> None:
        self.run = run
        self.bus = bus
        self.monitors: list[BusMonitor] = []
        self._recording = open_recording(run, record, bus, run.clock_name) if record else None
        self.recording = self._recording.__enter__() if self._recording else None

    # -- shortcuts --
    @property
    def plan(self) -> CellPlan:
        return self.run.plan

    @property
    def log(self) -> RunLog:
        return self.run.log

    @property
    def scheduler(self) -> Scheduler:
        return self.run.scheduler

    @property
    def now(self) -> float:
        return self.run.scheduler.now()

    @property
    def plant(self) -> Plant:
        assert self.run.emulator is not None, "no machine is emulated in this run"
        return self.run.emulator.plant

    def controller(self, name: str) -> ControllerNode:
        return self.run.controllers[name]

    # -- running --
    def run_until(self, condition: Callable[[], bool] | None = None, timeout: float = 60.0) -> bool:
        """Run until `condition()` holds or `timeout` seconds of the run's clock passed; whether
        it holds (a cell without a condition just runs for `timeout`).

        The condition should read the run (its log, plant, controllers), not a monitor: a monitor
        hears the bus beside the run and is caught up when the run stops.
        """
        self.run.start()
        if condition is not None and condition():
            return True
        try:
            self.run.run(until=self.now + timeout, stop=condition)
        finally:
            for mon in self.monitors:
                mon.catch_up()
        return condition() if condition is not None else True

    def run_workpieces(self, count: int, timeout: float = 600.0) -> bool:
        """Run until `count` workpieces left the cell (in all, since the start)."""
        return self.run_until(lambda: self.run.workpieces_out >= count, timeout)

    def run_for(self, seconds: float) -> None:
        self.run_until(None, seconds)

    def settle(self, timeout: float = 5.0) -> bool:
        """Run on until no global transition is half way (a Fire sent, a part not yet fired)."""
        return self.run_until(lambda: not in_flight(self.log, self.plan), timeout)

    def holding(self) -> bool:
        system = self.run.system
        return system is not None and system.holding

    # -- faults --
    def crash(self, machine: str) -> float:
        """The machine's controller falls silent now; the time it did."""
        self.run.machine(machine).crash()
        return self.now

    def resume(self, machine: str) -> None:
        self.run.machine(machine).resume()

    def reset(self) -> None:
        self.run.reset()

    # -- what happened --
    def monitor(self) -> BusMonitor:
        """A listener on the bus that keeps every frame (decoded or rejected) from now on; it has
        heard everything up to the end of each run (`run_until` and the calls built on it)."""
        mon = BusMonitor(self.bus, self.run.database)
        self.monitors.append(mon)
        return mon

    def marking(self, node: str) -> frozenset[str]:
        return self.run.controllers[node].engine.marking

    def conceptual_sequence(self) -> list[str]:
        """The system controller's firings (the conceptual net's transitions), in order."""
        return [f.transition for f in self.log.firings_of(SYSTEM)]

    def paths(self) -> dict[int, tuple[str, ...]]:
        return workpiece_paths(self.plant)

    def routes(self) -> dict[int, tuple[RouteStep, ...]]:
        """Each finished workpiece's route: the operations done to it, in order."""
        return {wid: tuple(part.route) for wid, part in sorted(self.plant.retired.items())}

    def where(self) -> dict[int, str]:
        return self.plant.where()

    def holds(self) -> list[tuple[float, str]]:
        return [(e.time, e.text) for e in self.log.events_of("hold")]

    def faults(self) -> list[str]:
        """Every fault: controllers' latched faults, devices refusing or tripping, frames unsent."""
        return interlock_problems(self.run)

    # -- end --
    def close(self) -> None:
        for mon in self.monitors:
            mon.close()
        self.monitors.clear()
        if self._recording is not None:
            recording, self._recording = self._recording, None
            if self.recording is not None:
                self.recording.finish(self.run)
            recording.__exit__(None, None, None)
        self.run.close()

    def __enter__(self) -> HilCell:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def start_cell(
    cell: str | Path | Cell | CellPlan,
    *,
    clock: str = "sim",
    bus: str | None = None,
    nodes: Iterable[str] | None = None,
    emulate: Iterable[str] | None = None,
    faults: Mapping[str, Mapping[str, Any]] | None = None,
    keep_frames: bool = False,
    record: str | Path | None = None,
    retry_s: float = 1.0,
) -> HilCell:
    """The cell's controllers and emulated machines on `bus` (default: a private virtual channel).

    `nodes`/`emulate` as in `CellRun` (None: all); `faults` per machine in the cell file's syntax
    (`{"R": {"stall": ["grip"]}}`); `record` an MCAP file to record to.
    """
    bus = bus or private_bus()
    run = CellRun(plan_of(cell), bus=bus, clock=clock, nodes=nodes, emulate=emulate, faults=faults,
                  keep_frames=keep_frames, retry_s=retry_s)
    try:
        return HilCell(run, bus, record)
    except BaseException:
        run.close()
        raise
