"""The emulated machines of a cell in one process: one shared plant, one bus node per machine."""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Mapping
from typing import Any

import can
from cantools.database.can import Database

from plcnet.cell.model import Cell, Machine, MachineKind
from plcnet.clock import CyclicTask, Scheduler, Task
from plcnet.devices.conveyor import Conveyor
from plcnet.devices.faults import FaultPlan, device_random, machine_faults, parse_faults
from plcnet.devices.firmware import FailureListener, Firmware, Timer
from plcnet.devices.machining_center import MachiningCenter
from plcnet.devices.node import DEFAULT_CYCLE_S, DeviceNode, Tap
from plcnet.devices.plant import Plant
from plcnet.devices.robot import Robot
from plcnet.errors import InputError
from plcnet.fieldbus import cell_database, open_bus
from plcnet.fieldbus.bus import fd_options
from plcnet.fieldbus.secoc import Authenticator
from plcnet.fieldbus.wire import Wire

EMULATION = "emulation"  # run metadata: `Emulator.recipe()` as JSON, what a replay rebuilds it from

FIRMWARE: dict[MachineKind, type[Firmware]] = {
    MachineKind.CONVEYOR: Conveyor,
    MachineKind.ROBOT: Robot,
    MachineKind.MACHINING_CENTER: MachiningCenter,
}


def select_machines(cell: Cell, only: Iterable[str] | None) -> tuple[Machine, ...]:
    """The machines to emulate (all when `only` is None); an unknown name is an InputError."""
    if only is None:
        return cell.machines
    names = [name.strip() for name in only if name.strip()]
    if not names:
        raise InputError("--only names no machine", cell.file or None)
    for name in names:
        if name not in cell.machine_names:
            known = ", ".join(cell.machine_names)
            raise InputError(f"--only: unknown machine {name!r} (the cell has {known})", cell.file or None)
    return tuple(m for m in cell.machines if m.name in names)


class Emulator:
    """Builds, starts and closes the device nodes; `plant` is the world they share.

    `faults` overrides a machine's `faults:` from the cell file, as a mapping in the cell file's
    syntax or a ready `FaultPlan`. Each node gets its own bus from `bus_factory` (default:
    `open_bus(bus)`), because each device is its own node on the wire.
    """

    def __init__(
        self,
        cell: Cell,
        scheduler: Scheduler,
        bus: str | None = None,
        only: Iterable[str] | None = None,
        faults: Mapping[str, Mapping[str, Any] | FaultPlan] | None = None,
        cycle_s: float = DEFAULT_CYCLE_S,
        database: Database | None = None,
        plant: Plant | None = None,
        bus_factory: Callable[[], can.BusABC] | None = None,
        wire: Wire | None = None,
    ) -> None:
        self.cell = cell
        self.wire = wire  # in-process wake-ups: on the simulated clock, cycle only when there is work
        self.scheduler = scheduler
        self.database = database if database is not None else cell_database(cell)
        self.plant = plant if plant is not None else Plant(cell)
        machines = select_machines(cell, only)
        overrides = dict(faults or {})
        for name in overrides:
            if name not in cell.machine_names:
                raise InputError(f"faults for unknown machine {name!r}", cell.file or None)
        open_one = bus_factory or (lambda: open_bus(bus, **fd_options(bus, cell.bus.data_bitrate)))
        self.cycle_s = cycle_s
        self.nodes: dict[str, DeviceNode] = {}
        self._tasks: list[Task | CyclicTask] = []
        try:
            for machine in machines:
                plan = self._plan(machine, overrides.get(machine.name))
                firmware = FIRMWARE[machine.kind](cell, machine, self.plant, scheduler, plan)
                self.nodes[machine.name] = DeviceNode(
                    firmware, self.database, open_one(), scheduler,
                    device_random(cell, machine, plan), cycle_s,
                )
        except BaseException:
            self.close()
            raise
        self.started = False
        self.started_at: float | None = None
        self._cycle: CyclicTask | None = None
        self._status: dict[float, Task] = {}
        self._resume: dict[str, Any] | None = None  # the timing a restore continues on

    def _plan(self, machine: Machine, override: Mapping[str, Any] | FaultPlan | None) -> FaultPlan:
        if override is None:
            return machine_faults(self.cell, machine)
        if isinstance(override, FaultPlan):
            return override
        return parse_faults(self.cell, machine, override)

    def secure(self, key: bytes | None) -> None:
        """Sign and check every frame with the cell's key, as the controllers do (before `start`);
        None leaves the firmware unauthenticated. Its FD frames switch to the cell's data bit rate
        where the cell file gives one (`bus: {data_bitrate: N}`)."""
        switch = self.cell.bus.data_bitrate is not None
        for node in self.nodes.values():
            node.port.endpoint.secure(Authenticator(key) if key is not None else None, switch)

    def start(self) -> Emulator:
        """One cycle task runs every node's firmware cycle, one task per status period publishes.

        Each node still has its own bus, endpoint and timing; sharing the scheduler entries only
        saves the scheduler's work (the simulated clock's speed is mostly scheduler and bus work).
        """
        if self.started:
            return self
        self.started = True
        resume = self._resume or {}
        now = self.scheduler.now()
        self.started_at = float(resume.get("started_at", now))
        nodes = list(self.nodes.values())
        for node in nodes:
            node.start(cyclic=False)
        if not nodes:
            return self
        every = self.scheduler.every

        def cycle_all() -> bool:
            return any([n.cycle() for n in nodes])  # every node cycles; no short-circuit

        on_demand = None if self.wire is not None else False
        # The cycle's grid begins at the start; a restored one stays on it, and on demand it is
        # armed where it was armed, or idle until a wake-up if it was idle: frames waiting on a
        # bus are read when they were read (saved states of before: it looks at once).
        first = 0
        if self._resume is not None:
            first = max(0, math.ceil((now - self.started_at) / self.cycle_s - 1e-9))
        demand = dict(resume.get("cycle", {}))
        if demand.get("armed") is not None:
            first = max(first, int(demand["armed"]))
        cycle = self.scheduler.cyclic(self.cycle_s, cycle_all, "devices.cycle", self.started_at, on_demand,
                                      first)
        if cycle.on_demand and demand:
            cycle._last_index = int(demand["last"])
            if demand.get("armed") is None:
                cycle.cancel()  # idle: the next wake-up arms it
        self._cycle = cycle
        self._tasks.append(cycle)
        if self.wire is not None:
            self.wire.listen({n.port.endpoint.database.get_message_by_name(n.command_name).frame_id
                              for n in nodes}, cycle.wake)
            for node in nodes:
                node.port.wire = self.wire
                node.firmware.listeners.append(lambda _fw: cycle.wake())
        periods: dict[float, list[DeviceNode]] = {}
        for node in nodes:
            periods.setdefault(node.status_cycle_s, []).append(node)
        saved_status = {float(k): v for k, v in resume.get("status", {}).items()}
        for period, group in periods.items():
            first, index = self.started_at + period, 0
            if period in saved_status:
                first, index = float(saved_status[period]["origin"]), int(saved_status[period]["index"])
            task = every(period, lambda group=group: [n.publish_cyclic() for n in group], "devices.status",
                         first, index=index)
            self._status[period] = task
            self._tasks.append(task)
        return self

    def recipe(self) -> dict[str, Any]:
        """What the cell file does not say about this emulation, as JSON: the machines emulated,
        the firmware cycle and every machine's fault plan as it runs (a test's overrides included),
        so a recording can build the very same emulator again."""
        return {
            "machines": list(self.nodes),
            "cycle_s": self.cycle_s,
            "faults": {name: node.faults.to_json() for name, node in self.nodes.items()},
        }

    # --- saved state ----------------------------------------------------------------------------
    def saved(self) -> dict[str, dict[str, Any]]:
        """Every emulated device and the plant as JSON (`restore` continues from it): "plant", one
        entry per machine under "devices", and "emulator" (the time, where the tasks are on their
        grids)."""
        return {
            "emulator": {
                "time": self.scheduler.now(),
                "started_at": self.started_at,
                "status": {repr(p): {"origin": t.origin, "index": t.index} for p, t in self._status.items()},
                "cycle": self._demand(),
            },
            "plant": self.plant.saved(),
            "devices": {name: node.saved() for name, node in self.nodes.items()},
        }

    def _demand(self) -> dict[str, Any]:
        """Where the on-demand cycle is: the grid index it is armed at (None: idle) and the last
        it ran at ({} when it runs every cycle, or has not started)."""
        cycle = self._cycle
        if cycle is None or not cycle.on_demand:
            return {}
        return {"armed": cycle.armed_index, "last": cycle._last_index}

    def restore(self, state: Mapping[str, Mapping[str, Any]]) -> None:
        """Continue from `saved()` of the same cell's emulator: call it on a new emulator before
        `start`, with its scheduler at the saved time. Timers due at one instant are scheduled in
        the order they were first scheduled."""
        if self.started:
            raise ValueError("restore an emulator before it starts")
        devices = state["devices"]
        if set(devices) != set(self.nodes):
            raise ValueError(f"saved devices {sorted(devices)} are not the emulated {sorted(self.nodes)}")
        self.plant.restore(dict(state["plant"]))
        timers: list[Timer] = []
        for name, node in self.nodes.items():
            timers.extend(node.restore(dict(devices[name])))
        for _due, _since, arm in sorted(timers, key=lambda timer: (timer[0], timer[1])):
            arm()
        emulator = state["emulator"]
        self._resume = {k: v for k, v in emulator.items() if v is not None}

    def close(self) -> None:
        for task in self._tasks:
            task.cancel()
        self._tasks.clear()
        for node in self.nodes.values():
            node.close()

    def __enter__(self) -> Emulator:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()

    def firmware(self, machine: str) -> Firmware:
        return self.nodes[machine].firmware

    def add_tap(self, tap: Tap) -> None:
        """See every frame each node sends ("tx") or receives ("rx"): the recorder's hook."""
        for node in self.nodes.values():
            node.taps.append(tap)

    def add_failure_listener(self, listener: FailureListener) -> None:
        """Hear every internal failure of a firmware (what failed, the traceback): to record it."""
        for node in self.nodes.values():
            node.firmware.failure_listeners.append(listener)

    def failures(self) -> dict[str, str]:
        """Machine -> what failed, for every firmware latched in its internal fault."""
        return {name: node.firmware.failure for name, node in self.nodes.items() if node.firmware.failure}

    def status_line(self) -> str:
        """One line for a live display: each machine's state and the parts that left the cell."""
        parts = []
        for name, node in self.nodes.items():
            fw = node.firmware
            text = f"{name} {fw.state.value}:{fw.code}#{fw.seq}"
            if fw.error.value != "none":
                text += f"({fw.error.value})"
            if node.crashed:
                text += " CRASHED"
            parts.append(text)
        return f"t={self.scheduler.now():8.2f}s  " + "  ".join(parts) + f"  out={self.plant.out_count()}"
