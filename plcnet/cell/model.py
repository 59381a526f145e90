"""Frozen model of a robot cell as the engineer specifies it (paper §3, Fig. 1)."""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import Enum
from typing import Any

from plcnet.net.model import Arbitration


class MachineKind(Enum):
    CONVEYOR = "conveyor"
    ROBOT = "robot"
    MACHINING_CENTER = "machining_center"


class ResourcePolarity(Enum):
    """What a token in a machine's resource place of the conceptual net means.

    The paper marks the conveyors' and the machining center's places when they are free, and the
    robot's place when it is busy (Table 1, Fig. 5); a cell chooses per machine, default free.
    """

    FREE = "free"
    BUSY = "busy"


@dataclass(frozen=True)
class Machine:
    """One active component: its CAN node id, PLC scan cycle and firmware timings (seconds)."""

    name: str
    kind: MachineKind
    node: int
    scan_ms: float = 10.0
    timings: tuple[tuple[str, float], ...] = ()
    home: str | None = None  # robots: the position they return to between subtasks
    resource: ResourcePolarity = ResourcePolarity.FREE
    faults: tuple[tuple[str, Any], ...] = ()  # fault injection, read by plcnet.devices
    label: str = ""
    where: str = field(default="", compare=False)  # line:column in the cell file

    def timing(self, key: str, default: float | None = None) -> float:
        for name, value in self.timings:
            if name == key:
                return value
        if default is None:
            raise KeyError(f"machine {self.name} has no timing {key!r}")
        return default

    @property
    def timing_dict(self) -> dict[str, float]:
        return dict(self.timings)

    @property
    def fault_dict(self) -> dict[str, Any]:
        return dict(self.faults)


@dataclass(frozen=True)
class SystemNode:
    """The system controller (conceptual net + coordinator) as a node on the bus."""

    node: int = 1
    scan_ms: float = 10.0
    heartbeat_ms: float = 100.0


@dataclass(frozen=True)
class BusTiming:
    """The cell's CAN bus: its (nominal) bit rate, which the simulated wire times frames at (0: an
    ideal wire, every frame delivered the instant it is sent), and the CAN FD data phase's bit
    rate (None: FD frames, a secured cell's, stay at the nominal rate throughout; else they switch
    to it after arbitration, BRS)."""

    bitrate: int = 500_000
    data_bitrate: int | None = None


@dataclass(frozen=True)
class Workplace:
    """A place where a workpiece can be held, owned by a machine, with the robots' approach point."""

    name: str
    machine: str
    approach: str | None = None
    label: str = ""


@dataclass(frozen=True)
class Operation:
    """One step of the task: moves the workpiece between positional states, using machines.

    `source` → `target` are positional states (workplaces, or the cell's entry/exit); a processing
    operation has `source == target` (the physical state changes, the position does not).
    `roles` names which machine plays which role of the library subnet (carrier, source, target,
    ...); roles left out are inferred by the design layer from the workplaces.
    """

    name: str
    subtask: str
    source: str
    target: str
    machines: tuple[str, ...]
    roles: tuple[tuple[str, str], ...] = ()
    params: tuple[tuple[str, Any], ...] = ()
    label: str = ""
    where: str = field(default="", compare=False)  # line:column in the cell file
    param_where: tuple[tuple[str, str], ...] = field(default=(), compare=False)  # param -> line:column

    @property
    def role_dict(self) -> dict[str, str]:
        return dict(self.roles)

    def where_of(self, param: str) -> str:
        """line:column of one of its params (of the operation itself if unknown)."""
        return dict(self.param_where).get(param, self.where)


@dataclass(frozen=True)
class ResourceRule:
    """The arbitration rule for a machine shared by several operations (e.g. the robot)."""

    machine: str
    rule: Arbitration
    operations: tuple[str, ...]  # in the order the rule uses (for ORDER and PRIORITY)


@dataclass(frozen=True)
class Cell:
    """A whole cell file, validated."""

    name: str
    machines: tuple[Machine, ...]
    workplaces: tuple[Workplace, ...]
    positions: tuple[tuple[str, str], ...]  # robot positions: name, label
    operations: tuple[Operation, ...]
    entry: str = "entry"
    exit: str = "exit"
    arbitration: tuple[ResourceRule, ...] = ()
    system: SystemNode = SystemNode()
    bus: BusTiming = BusTiming()
    library: str | None = None  # folder of subtask nets, relative to the cell file (None: `library_folder`)
    seed: int = 0
    label: str = ""
    file: str = ""
    # Pairs of robot positions where the grippers of two robots meet (a handover), file order,
    # each pair once: a physical fact of the cell, read by the emulated plant.
    meeting_points: tuple[tuple[str, str], ...] = ()

    def machine(self, name: str) -> Machine:
        for machine in self.machines:
            if machine.name == name:
                return machine
        raise KeyError(name)

    def workplace(self, name: str) -> Workplace:
        for workplace in self.workplaces:
            if workplace.name == name:
                return workplace
        raise KeyError(name)

    @property
    def machine_names(self) -> tuple[str, ...]:
        return tuple(m.name for m in self.machines)

    @property
    def position_names(self) -> tuple[str, ...]:
        return tuple(name for name, _ in self.positions)

    def meets(self, position: str) -> str | None:
        """The position whose gripper meets a gripper at `position`, if any."""
        for first, second in self.meeting_points:
            if position == first:
                return second
            if position == second:
                return first
        return None
