"""A cell at work: controllers and emulated machines on one bus and one scheduler.

`CellRun` is what `plcnet run` and the hardware-in-the-loop test fixtures both use: build it from a
cell file, pick the bus and the clock, optionally only some nodes (the others run in other
processes or are real hardware), inject faults, record to MCAP, run until a condition.

A run may last weeks, so nothing it keeps grows with its length: its log holds the last
`log_keep` firings and `event_keep` events (and counts them all), the plant the last parts that left
(`plcnet.devices.plant.KEEP_LEFT`), each node's scan statistics a fixed ring. A recording, if
any, holds everything.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path
from typing import Any

import can
from cantools.database.can import Database

from plcnet.cell import library_folder
from plcnet.cell.model import Cell
from plcnet.clock import RealClock, Scheduler, SimClock
from plcnet.control.build import build_controller, controller_port
from plcnet.control.failure import MAX_TRACEBACK, detail, exception_text
from plcnet.control.machine import DEFAULT_RETRY_S, MachineController
from plcnet.control.node import ControllerNode
from plcnet.control.observer import FanOut, Observer
from plcnet.control.plan import SYSTEM, CellPlan
from plcnet.control.system import SystemController
from plcnet.devices.emulator import Emulator
from plcnet.devices.firmware import Firmware
from plcnet.errors import InputError
from plcnet.fieldbus import bus_node, cell_database, device_node, open_bus
from plcnet.fieldbus.bus import fd_options
from plcnet.fieldbus.secoc import Authenticator
from plcnet.fieldbus.simbus import SimWire
from plcnet.fieldbus.wire import Wire
from plcnet.runtime.runlog import RunLog

# Firings and events a run's log keeps: a test's run of 100 workpieces of the paper's cell (~3,900
# firings, ~100 events) is judged whole; a daemon's log stays the same size (~0.8 MB at most).
SIM_INTERFACE = "plcnet-sim"
SIM_BUS = f"{SIM_INTERFACE}:plcnet"  # the bus of `--clock sim` unless --bus names another
LOG_KEEP = 4096
EVENT_KEEP = 1024


class CellRun:
    """Builds every node of a cell and runs them on one scheduler.

    `nodes` names the controllers to run here ("system" and machine names; None: all);
    `emulate` the machines whose firmware is emulated here (None: all, () none).
    `event_driven=False` makes simulated nodes scan every cycle, as on the real clock (the same
    run, only slower: a test proves it). `log_keep` and `event_keep`: the firings and the
    events the log keeps (the last ones; None: all of them).
    """

    def __init__(
        self,
        plan: CellPlan,
        *,
        bus: str | None = "virtual:plcnet",
        clock: str = "sim",
        nodes: Iterable[str] | None = None,
        emulate: Iterable[str] | None = None,
        faults: Mapping[str, Mapping[str, Any]] | None = None,
        observers: Iterable[Observer] = (),
        keep_frames: bool = False,
        retry_s: float = DEFAULT_RETRY_S,
        event_driven: bool = True,
        log_keep: int | None = LOG_KEEP,
        event_keep: int | None = EVENT_KEEP,
        key: bytes | None = None,
        database: Database | None = None,
    ) -> None:
        self.plan = plan
        self.key = key  # the cell's SecOC key (`plcnet.fieldbus.secoc`): every node signs and checks
        self.cell: Cell = plan.cell
        if clock not in ("sim", "real"):
            raise InputError(f"--clock must be 'real' or 'sim', not {clock!r}")
        self.clock_name = clock
        self.scheduler = Scheduler(SimClock() if clock == "sim" else RealClock())
        # The cell's DBC, built from the cell unless given (many runs of one cell share one).
        self.database = database if database is not None else cell_database(self.cell)
        if bus is None and clock == "sim":
            bus = SIM_BUS  # the simulated clock's own wire, with the cell's bit rate
        self.bus_spec = bus
        # One simulated wire for every node of this run, on its scheduler (not shared by name).
        interface, _, channel = (bus or "").partition(":")
        self.sim_wire = (SimWire(self.cell.bus.bitrate, self.scheduler, name=channel or "plcnet",
                                 data_bitrate=self.cell.bus.data_bitrate)
                         if interface == SIM_INTERFACE else None)
        self.log = RunLog(keep_frames=keep_frames, keep=log_keep, keep_events=event_keep)
        self._fanout = FanOut(self.log, *observers)
        self.observer: Observer = self._fanout
        known = plan.names
        selected = tuple(known if nodes is None else nodes)
        for name in selected:
            if name not in known:
                raise InputError(f"--node: unknown node {name!r} (the cell has {', '.join(known)})",
                                 self.cell.file or None)
        self.controllers: dict[str, ControllerNode] = {}
        self.emulator: Emulator | None = None
        # On the simulated clock, nodes scan only when a frame for them arrived (same run, faster).
        self.wire = Wire(deferred=bool(self.sim_wire and self.sim_wire.bitrate)) if (
            clock == "sim" and event_driven) else None
        if self.wire is not None and self.sim_wire is not None and self.sim_wire.bitrate:
            self.sim_wire.on_arrival.append(self.wire.arrived)
        try:
            for name in selected:
                self.controllers[name] = self._controller(name, retry_s)
                if self.wire is not None:
                    self.controllers[name].attach(self.wire)
            machines = self.cell.machine_names if emulate is None else tuple(emulate)
            if machines:
                self.emulator = Emulator(self.cell, self.scheduler, bus=bus, only=machines,
                                         faults=faults, database=self.database, wire=self.wire,
                                         bus_factory=self.open_bus)
                self.emulator.secure(key)
                self.emulator.add_tap(self._device_tap)
                self.emulator.add_failure_listener(self._device_failure)
        except BaseException:
            self.close()
            raise
        self.started = False
        self.failure: str | None = None  # what failed in the run outside every node, if anything

    def open_bus(self, node: str | None = None) -> can.BusABC:
        """A new node's bus: on the run's simulated wire (as `node`, its frames' sender there), or as
        the spec says."""
        if self.sim_wire is not None:
            return open_bus(self.bus_spec, wire=self.sim_wire, node=node)
        return open_bus(self.bus_spec, **fd_options(self.bus_spec, self.cell.bus.data_bitrate))

    @property
    def bitrate_switch(self) -> bool:
        """Whether the nodes' CAN FD frames switch to the cell's data bit rate (`bus: {data_bitrate}`)."""
        return self.cell.bus.data_bitrate is not None

    def _authenticator(self) -> Authenticator | None:
        return Authenticator(self.key) if self.key is not None else None

    def _controller(self, name: str, retry_s: float) -> ControllerNode:
        port = controller_port(self.database, name, self.open_bus(bus_node(name)))
        port.endpoint.secure(self._authenticator(), bitrate_switch=self.bitrate_switch)
        return build_controller(self.plan, name, port, self.scheduler, self.observer, retry_s=retry_s)

    def _device_tap(self, machine: str, direction: str, msg: Any, time: float) -> None:
        if direction == "tx":
            self.observer.frame(time, device_node(machine), "tx", msg)

    def _device_failure(self, firmware: Firmware, text: str, trace: str) -> None:
        """An emulated firmware failed inside: on record as a fault of the device node."""
        self.observer.event(self.scheduler.now(), "fault", device_node(firmware.name),
                            f"{firmware.name} firmware failed: {text}", code="internal",
                            error=text, traceback=trace[-MAX_TRACEBACK:])

    def failed(self, exc: BaseException) -> None:
        """Something outside every node failed mid-run (the nodes catch their own): on record as a
        fault of the run, with the traceback, so the run can still stop cleanly and say so."""
        self.failure = exception_text(exc)
        self.observer.event(self.scheduler.now(), "fault", "run", f"run failed: {self.failure}",
                            code="internal", **detail(exc))

    # -- running -----------------------------------------------------------------------------

    @property
    def system(self) -> SystemController | None:
        node = self.controllers.get(SYSTEM)
        return node if isinstance(node, SystemController) else None

    def machine(self, name: str) -> MachineController:
        node = self.controllers[name]
        assert isinstance(node, MachineController)
        return node

    @property
    def holding(self) -> bool:
        """The system controller here holds the cell (without it here: a controller here faulted)."""
        system = self.system
        if system is not None:
            return system.holding
        return any(node.faults for node in self.controllers.values())

    @property
    def workpieces_out(self) -> int:
        return self.emulator.plant.out_count() if self.emulator else 0

    def start(self) -> CellRun:
        if not self.started:
            self.started = True
            if self.emulator is not None:
                self.emulator.start()
            for node in self.controllers.values():
                node.start()
        return self

    def run(
        self,
        workpieces: int | None = None,
        until: float | None = None,
        stop: Callable[[], bool] | None = None,
    ) -> None:
        """Run until `workpieces` came out, simulated/real time `until`, or `stop()` is true."""
        self.start()

        def done() -> bool:
            if workpieces is not None and self.workpieces_out >= workpieces:
                return True
            return stop is not None and stop()

        if done():
            return
        self.scheduler.run(until=until, stop=done)

    def add_observer(self, observer: Observer) -> None:
        self._fanout.observers.append(observer)

    def remove_observer(self, observer: Observer) -> None:
        self._fanout.observers.remove(observer)

    def hold_and_stop(self) -> None:
        """A clean stop: the controllers stop scanning (the last scan statistics go on record)."""
        self.observer.event(self.scheduler.now(), "stop", "run", "stopping")
        for node in self.controllers.values():
            node.stop()

    def request_stop(self) -> None:
        self.scheduler.stop()

    def reset(self) -> None:
        """The operator's reset: every faulted controller resets its device, the hold clears."""
        for node in self.controllers.values():
            if isinstance(node, MachineController):
                node.request_reset()
                node.wake()
        system = self.system
        if system is not None:
            self.scheduler.after(4 * self.plan.heartbeat_s, system.request_reset)

    def close(self) -> None:
        for node in self.controllers.values():
            with contextlib.suppress(Exception):
                node.stop()
            node.port.close()
        if self.emulator is not None:
            self.emulator.close()

    def __enter__(self) -> CellRun:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def cell_files(cell: Cell) -> list[Path]:
    """The files a recording attaches so that it is self-contained: cell, library, DBC."""
    files: list[Path] = []
    if cell.file:
        path = Path(cell.file)
        files.append(path)
        library = library_folder(cell)
        if library.is_dir():
            files.extend(sorted(library.glob("*.yaml")))
    return files
