"""Device test rig: a test's controller side of the bus (commands out, Status back).

The devices are driven only through the cell DBC's frames, on a private virtual channel and the
simulated clock, so these are black-box tests of the firmware as a controller sees it.
"""

from __future__ import annotations

import uuid
from collections.abc import Callable
from pathlib import Path
from typing import Any

import can

from plcnet.cell import Cell
from plcnet.cell.load import load_cell, parse_cell
from plcnet.clock import Scheduler, SimClock
from plcnet.devices import Emulator
from plcnet.fieldbus import BusPort, Endpoint, Frame, cell_database

CELL_FILE = Path(__file__).resolve().parents[2] / "cells" / "robot_cell.yaml"
FINAL = ("done", "error", "fault")

# The paper's walk-through for one workpiece (§3), as (machine, code, parameters). The cell's
# process operation has no params.program, so the route expects program 0.
PAPER_SEQUENCE: list[tuple[str, str, dict[str, Any]]] = [
    ("CV1", "carry_in", {}),
    ("R", "move", {"Target": "S11"}),
    ("R", "approach", {"Target": "S12"}),
    ("R", "grip", {}),
    ("R", "retreat", {}),
    ("R", "move", {"Target": "S31"}),
    ("R", "approach", {"Target": "S32"}),
    ("R", "release", {}),
    ("MC", "clamp", {}),
    ("R", "retreat", {}),
    ("MC", "process", {"Program": 0}),
    ("R", "approach", {"Target": "S32"}),
    ("R", "grip", {}),
    ("MC", "unclamp", {}),
    ("R", "retreat", {}),
    ("R", "move", {"Target": "S42"}),
    ("R", "approach", {"Target": "S41"}),
    ("R", "release", {}),
    ("R", "retreat", {}),
    ("CV2", "carry_out", {}),
]


class Driver:
    """Sends `<M>_Command` frames and keeps the latest `<M>_Status` of every machine."""

    def __init__(self, cell: Cell, scheduler: Scheduler, channel: str = "", bus: can.BusABC | None = None):
        self.cell = cell
        self.scheduler = scheduler
        self.database = cell_database(cell)
        bus = bus if bus is not None else can.Bus(interface="virtual", channel=channel)
        self.port = BusPort(bus, Endpoint(self.database))
        self.seq: dict[str, int] = {}
        self.status: dict[str, dict[str, Any]] = {}
        self.statuses: list[tuple[float, str, dict[str, Any]]] = []
        self.rejected: list[Any] = []
        self._task = scheduler.every(0.001, self.pump, "driver")

    def pump(self) -> None:
        for item in self.port.receive():
            if isinstance(item, Frame):
                if item.name.endswith("_Status"):
                    machine = item.name.removesuffix("_Status")
                    self.status[machine] = item.signals
                    self.statuses.append((self.scheduler.now(), machine, item.signals))
            else:
                self.rejected.append(item)

    def send(self, machine: str, code: str, seq: int | None = None, **params: Any) -> int:
        if seq is None:
            seq = self.seq.get(machine, 0) % 255 + 1
        self.seq[machine] = seq
        self.port.send(f"{machine}_Command", {"Code": code, "Seq": seq, **params})
        return seq

    def wait(self, machine: str, seq: int, timeout: float = 10.0) -> dict[str, Any]:
        """Run the clock until the machine's Status reports the command `seq` finished."""

        def finished() -> bool:
            status = self.status.get(machine)
            return status is not None and status["Seq"] == seq and status["State"] in FINAL

        self.run_until(finished, timeout)
        return self.status.get(machine, {})

    def run_until(self, condition: Callable[[], bool], timeout: float) -> bool:
        self.scheduler.run(until=self.scheduler.now() + timeout, stop=condition)
        return condition()

    def do(self, machine: str, code: str, timeout: float = 10.0, **params: Any) -> dict[str, Any]:
        return self.wait(machine, self.send(machine, code, **params), timeout)

    def settle(self, seconds: float = 0.02) -> None:
        self.scheduler.run(until=self.scheduler.now() + seconds)

    def close(self) -> None:
        self._task.cancel()
        self.port.close()


class Rig:
    """A cell's emulated devices and a driver on one fresh virtual channel, simulated clock."""

    def __init__(self, cell: Cell, **emulator_options: Any) -> None:
        self.cell = cell
        self.channel = f"devtest-{uuid.uuid4().hex[:10]}"
        self.scheduler = Scheduler(SimClock())
        self.emulator = Emulator(cell, self.scheduler, bus=f"virtual:{self.channel}", **emulator_options)
        self.driver = Driver(cell, self.scheduler, self.channel)
        self.emulator.start()
        self.plant = self.emulator.plant
        self.driver.settle(0.06)  # every device has published its first Status

    def run_sequence(self, steps: list[tuple[str, str, dict[str, Any]]]) -> list[dict[str, Any]]:
        return [self.driver.do(machine, code, **params) for machine, code, params in steps]

    def close(self) -> None:
        self.emulator.close()
        self.driver.close()


def cell_with_faults(machine: str, faults_yaml: str, seed: int = 0, save_as: Path | None = None) -> Cell:
    """The paper's cell with a `faults:` block added to one machine (written to `save_as` if given)."""
    text = CELL_FILE.read_text(encoding="utf-8")
    lines = text.splitlines()
    out: list[str] = []
    for line in lines:
        out.append(line)
        if line.strip() == f"{machine}:" and line.startswith("  ") and not line.startswith("   "):
            out.append("    faults: " + faults_yaml)
    if seed:
        out.append(f"seed: {seed}")
    text = "\n".join(out) + "\n"
    if save_as is not None:
        save_as.write_text(text, encoding="utf-8")
        return load_cell(save_as)
    return parse_cell(text, str(CELL_FILE))
