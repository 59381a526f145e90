"""The physical world the emulated machines share: workpieces and the bodies that hold them.

Firmware sees the world only through sensors and its own actuators; in emulation the `Plant` is
those sensors and actuators, so the robot can only grip a part that is at the workplace it is in,
the machining center sees a part when the robot has released it into its vice, and so on. A test
asks the plant where each workpiece is and how many left the cell. Workpieces are created only at
the entry conveyor's workplace and removed only at the exit; nothing else makes or loses one
(`check_conservation`). At a meeting point of the cell (two robot positions whose grippers meet)
one workpiece can be held by two grippers at once: it is still one part (`held_out_at`).

The plant holds mutable simulation state on purpose: it is the world, not a model object.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from plcnet.cell.model import Cell, MachineKind, Workplace


@dataclass
class Workpiece:
    """One part and its life: where it is, who grips it, what was done to it."""

    id: int
    location: str  # a workplace, a robot's name (carried outside any workplace), or the cell's exit
    holders: list[str] = field(default_factory=list)  # robots gripping it, first gripper first
    clamped: bool = False  # clamped in a machining center's vice
    processed: bool = False
    program: int | None = None
    history: list[tuple[float, str]] = field(default_factory=list)  # (time, location) per move

    @property
    def held_by(self) -> str | None:
        """The robot that gripped it first of those holding it (the one carrying it)."""
        return self.holders[0] if self.holders else None


@dataclass
class RobotBody:
    position: str  # last position reached: a robot position or a workplace it is inside
    inside: str | None = None  # the workplace it is inside
    passage: str | None = None  # the workplace it is entering or leaving right now
    moving: bool = False
    gripper_closed: bool = False
    holding: int | None = None  # id of the workpiece in the gripper
    releasing: bool = False  # the gripper is opening (a release in progress)


@dataclass
class ViceBody:
    clamped: bool = False
    moving: bool = False  # the vice is clamping or unclamping
    processing: bool = False


@dataclass
class BeltBody:
    running: bool = False


class Plant:
    """The shared world of one process: every machine's body and every workpiece."""

    def __init__(self, cell: Cell) -> None:
        self.cell = cell
        self.robots: dict[str, RobotBody] = {}
        self.vices: dict[str, ViceBody] = {}
        self.belts: dict[str, BeltBody] = {}
        for machine in cell.machines:
            if machine.kind is MachineKind.ROBOT:
                start = machine.home or (cell.position_names[0] if cell.positions else "")
                inside = start if _is_workplace(cell, start) else None
                self.robots[machine.name] = RobotBody(position=start, inside=inside)
            elif machine.kind is MachineKind.MACHINING_CENTER:
                self.vices[machine.name] = ViceBody()
            else:
                self.belts[machine.name] = BeltBody()
        self.parts: dict[int, Workpiece] = {}
        self._ids = itertools.count(1)
        self.created = 0
        self.exited: list[tuple[int, str, float]] = []  # (workpiece id, conveyor, time)
        self.retired: dict[int, Workpiece] = {}  # the parts that left, with their history
        self.version = 0  # advanced by every firmware state change (which is when the world changes)
        # Called with (part, location, time) whenever a workpiece appears, moves or leaves (a recorder).
        self.listeners: list[Callable[[Workpiece, str, float], None]] = []

    # --- sensors -------------------------------------------------------------------------------
    def part_at(self, workplace: str) -> Workpiece | None:
        for part in self.parts.values():
            if part.location == workplace:
                return part
        return None

    def robots_in(self, workplace: str) -> list[str]:
        """Robots inside the workplace or passing its boundary (entering or leaving)."""
        return [
            name for name, body in self.robots.items()
            if workplace in (body.inside, body.passage)
        ]

    def held_out_at(self, position: str) -> tuple[str, Workpiece] | None:
        """The robot standing still at `position` outside any workplace holding a part, and the part."""
        for name, body in self.robots.items():
            if (body.position == position and body.inside is None and not body.moving
                    and not body.releasing and body.holding is not None):
                return name, self.parts[body.holding]
        return None

    def workplace_of(self, machine: str) -> Workplace | None:
        for workplace in self.cell.workplaces:
            if workplace.machine == machine:
                return workplace
        return None

    def machine_working(self, machine: str) -> bool:
        """Whether the machine owning a workplace is moving something in it right now."""
        if machine in self.vices:
            vice = self.vices[machine]
            return vice.processing or vice.moving
        if machine in self.belts:
            return self.belts[machine].running
        body = self.robots.get(machine)
        return body.moving if body is not None else False

    # --- actuators -----------------------------------------------------------------------------
    def create_part(self, workplace: str, now: float) -> Workpiece:
        part = Workpiece(next(self._ids), workplace, history=[(now, workplace)])
        self.parts[part.id] = part
        self.created += 1
        self._moved(part, workplace, now)
        return part

    def move_part(self, part: Workpiece, location: str, now: float) -> None:
        part.location = location
        part.history.append((now, location))
        self._moved(part, location, now)

    def remove_part(self, part: Workpiece, conveyor: str, now: float) -> None:
        del self.parts[part.id]
        part.location = self.cell.exit
        part.history.append((now, self.cell.exit))
        self.exited.append((part.id, conveyor, now))
        self.retired[part.id] = part
        self._moved(part, self.cell.exit, now)

    def _moved(self, part: Workpiece, location: str, now: float) -> None:
        for listener in self.listeners:
            listener(part, location, now)

    # --- questions a test asks -----------------------------------------------------------------
    def where(self) -> dict[int, str]:
        """Every workpiece still in the cell and where it is."""
        return {part.id: part.location for part in self.parts.values()}

    def out_count(self, conveyor: str | None = None) -> int:
        return sum(1 for _, by, _ in self.exited if conveyor is None or by == conveyor)

    def check_conservation(self) -> bool:
        """No workpiece was made or lost except at the entry and the exit.

        Every gripper holding a part holds one that is in the cell, the part names it among its
        holders and back, and a part held only by grippers is where its first holder carries it
        (a part two grippers hold counts once).
        """
        if self.created != len(self.parts) + len(self.exited):
            return False
        for name, body in self.robots.items():
            if body.holding is not None:
                part = self.parts.get(body.holding)
                if part is None or name not in part.holders:
                    return False
        for part in self.parts.values():
            if len(set(part.holders)) != len(part.holders):
                return False
            if any(self.robots[h].holding != part.id for h in part.holders):
                return False
            if part.location in self.robots and part.location != part.held_by:
                return False  # outside every workplace with nobody (or someone else) holding it
        return True

    def snapshot(self) -> dict[str, Any]:
        """JSON-serialisable picture of the world, for logs and recordings."""
        return {
            "parts": {
                str(p.id): {
                    "location": p.location, "held_by": p.held_by, "holders": list(p.holders),
                    "clamped": p.clamped,
                    "processed": p.processed,
                }
                for p in self.parts.values()
            },
            "created": self.created,
            "out": [{"id": i, "by": by, "t": t} for i, by, t in self.exited],
            "robots": {
                n: {"position": b.position, "inside": b.inside, "moving": b.moving,
                    "holding": b.holding}
                for n, b in self.robots.items()
            },
            "vices": {n: {"clamped": v.clamped, "processing": v.processing} for n, v in self.vices.items()},
            "belts": {n: {"running": b.running} for n, b in self.belts.items()},
        }


def _is_workplace(cell: Cell, name: str) -> bool:
    return any(w.name == name for w in cell.workplaces)
