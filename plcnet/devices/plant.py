"""The physical world the emulated machines share: workpieces and the bodies that hold them.

Firmware sees the world only through sensors and its own actuators; in emulation the `Plant` is
those sensors and actuators, so the robot can only grip a part that is at the workplace it is in,
the machining center sees a part when the robot has released it into its vice, and so on. A test
asks the plant where each workpiece is and how many left the cell. Workpieces are created only at
the entry conveyor's workplace and removed only at the exit; nothing else makes or loses one
(`check_conservation`). At a meeting point of the cell (two robot positions whose grippers meet)
one workpiece can be held by two grippers at once: it is still one part (`held_out_at`).

Each workpiece carries its route (`plcnet.devices.route`): the operations of the task done to it,
in task order, where, by which machines, with which program and when. The plant writes a step
when the world shows an operation done (the part appears, is released at the operation's target
workplace, its program finishes, it leaves), and only for the part's next due operation, so a part
may pass several machines and the firmware can ask what is done and what is due.

A plant that runs for weeks stays the same size: it remembers the last `keep_left` parts that left
the cell (their routes and paths, for the oracles; None: all) and the last `keep_left` exits, and
counts every part made and every exit by conveyor, which is what conservation and the out counts
read. A part in the cell keeps its whole history; that is bounded by the task.

The plant holds mutable simulation state on purpose: it is the world, not a model object.
"""

from __future__ import annotations

import dataclasses
from collections import Counter, deque
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol, overload

from plcnet.cell.model import Cell, MachineKind, Operation, Workplace
from plcnet.devices.route import RouteStep, due, in_operation_order, is_processing


@dataclass
class Workpiece:
    """One part and its life: where it is, who grips it, what was done to it (its route)."""

    id: int
    location: str  # a workplace, a robot's name (carried outside any workplace), or the cell's exit
    holders: list[str] = field(default_factory=list)  # robots gripping it, first gripper first
    clamped: bool = False  # clamped in a machining center's vice
    route: list[RouteStep] = field(default_factory=list)  # the task's operations done, in order
    carriers: list[str] = field(default_factory=list)  # robots that gripped it since its last step
    left: bool = False  # it left the cell
    history: list[tuple[float, str]] = field(default_factory=list)  # (time, location) per move

    @property
    def held_by(self) -> str | None:
        """The robot that gripped it first of those holding it (the one carrying it)."""
        return self.holders[0] if self.holders else None

    @property
    def processed(self) -> bool:
        """Some processing operation is done to it."""
        return any(step.processing for step in self.route)

    @property
    def program(self) -> int | None:
        """The program of the last processing done to it."""
        return next((step.program for step in reversed(self.route) if step.processing), None)


class PartListener(Protocol):
    """Told when a workpiece appears, moves or leaves (`step` None), and of every route step."""

    def __call__(
        self, part: Workpiece, location: str, time: float, step: RouteStep | None = None
    ) -> None: ...


KEEP_LEFT = 128  # parts that left the cell a plant remembers (a test of that many judges them all)

Exit = tuple[int, str, float]  # (workpiece id, conveyor or who took it out, time)


class ExitLog(Sequence[Exit]):
    """The parts that left, in order: the last `keep` exits (None: all), and counts of every one.

    A sequence of the exits it holds (index 0 is the oldest held); `total` and `count(by)` count
    every exit ever appended, so the books balance however long the plant runs.
    """

    def __init__(self, keep: int | None = KEEP_LEFT) -> None:
        if keep is not None and keep < 1:
            raise ValueError("keep must be at least 1 (or None: keep all)")
        self._recent: deque[Exit] = deque(maxlen=keep)
        self._by: Counter[str] = Counter()
        self.total = 0

    def append(self, exit_: Exit) -> None:
        self._recent.append(exit_)
        self._by[exit_[1]] += 1
        self.total += 1

    def count_by(self, by: str | None = None) -> int:
        """Exits through `by` (a conveyor, or who took parts out), every one; None: all."""
        return self.total if by is None else self._by[by]

    @property
    def dropped(self) -> int:
        return self.total - len(self._recent)

    def __len__(self) -> int:
        return len(self._recent)

    def __iter__(self) -> Iterator[Exit]:
        return iter(self._recent)

    @overload
    def __getitem__(self, index: int) -> Exit: ...
    @overload
    def __getitem__(self, index: slice) -> list[Exit]: ...
    def __getitem__(self, index: int | slice) -> Exit | list[Exit]:
        if isinstance(index, slice):
            return list(self._recent)[index]
        return self._recent[index]

    def __repr__(self) -> str:
        return f"ExitLog(total={self.total}, recent={list(self._recent)!r})"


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
    """The shared world of one process: every machine's body and every workpiece.

    `keep_left`: how many of the parts that left it remembers (None: every one).
    """

    def __init__(self, cell: Cell, keep_left: int | None = KEEP_LEFT) -> None:
        if keep_left is not None and keep_left < 1:
            raise ValueError("keep_left must be at least 1 (or None: keep all)")
        self.cell = cell
        self.keep_left = keep_left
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
        self._next_id = 1
        self.created = 0
        self.exited = ExitLog(keep_left)  # (workpiece id, conveyor, time) of the last parts out
        self.retired: dict[int, Workpiece] = {}  # the last parts out by the exit, with their history
        self.version = 0  # advanced by every firmware state change (which is when the world changes)
        # Called with (part, location, time) whenever a workpiece appears, moves or leaves, and with
        # the step too when its route grows (a recorder).
        self.listeners: list[PartListener] = []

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

    def due(self, part: Workpiece) -> Operation | None:
        """The part's next operation of the task (None: its route is complete)."""
        return due(self.cell, part.route)

    # --- actuators -----------------------------------------------------------------------------
    def create_part(self, workplace: str, now: float, conveyor: str | None = None) -> Workpiece:
        """A part appears on `workplace` (carried in by `conveyor`, default its owner): carry_in."""
        part = Workpiece(self._next_id, workplace, history=[(now, workplace)])
        self._next_id += 1
        self.parts[part.id] = part
        self.created += 1
        self._moved(part, workplace, now)
        op = self.due(part)
        if op is not None and op.source == self.cell.entry and op.target == workplace:
            self._step(part, op, workplace, (conveyor or self._owner(workplace),), None, now)
        return part

    def move_part(self, part: Workpiece, location: str, now: float) -> None:
        part.location = location
        part.history.append((now, location))
        self._moved(part, location, now)

    def grip(self, part: Workpiece, robot: str) -> None:
        """A robot's gripper closes on the part."""
        part.holders.append(robot)
        if robot not in part.carriers:
            part.carriers.append(robot)

    def ungrip(self, part: Workpiece, robot: str, now: float) -> None:
        """A robot's gripper opens: the part stays with the other gripper (a handover) or where it is.

        Released by its last gripper at the due transfer's (or handover's) target workplace, the
        part has been carried there: that operation is done.
        """
        part.holders.remove(robot)
        if part.location == robot and part.held_by is not None:
            self.move_part(part, part.held_by, now)  # handed over
            return
        op = self.due(part)
        if (not part.holders and op is not None and op.source != op.target
                and op.target == part.location and _is_workplace(self.cell, op.target)):
            machines = [self._owner(op.source), *part.carriers, self._owner(op.target)]
            self._step(part, op, op.target, machines, None, now)

    def program_finished(
        self, part: Workpiece, operation: Operation, machine: str, program: int, now: float
    ) -> None:
        """A machine finished `program` on the part: the processing operation is done."""
        if is_processing(operation) and self.due(part) == operation:
            self._step(part, operation, operation.source, (machine,), program, now)

    def remove_part(self, part: Workpiece, conveyor: str, now: float) -> None:
        """The part leaves the cell on `conveyor`: carry_out, when that is what is due."""
        op, source = self.due(part), part.location
        del self.parts[part.id]
        part.location = self.cell.exit
        part.left = True
        part.history.append((now, self.cell.exit))
        self.exited.append((part.id, conveyor, now))
        self.retired[part.id] = part
        if self.keep_left is not None and len(self.retired) > self.keep_left:
            del self.retired[next(iter(self.retired))]  # the oldest (dicts keep insertion order)
        self._moved(part, self.cell.exit, now)
        if op is not None and op.target == self.cell.exit and op.source == source:
            self._step(part, op, source, (conveyor,), None, now)

    def _step(
        self, part: Workpiece, operation: Operation, workplace: str, machines: Iterable[str],
        program: int | None, now: float,
    ) -> None:
        step = RouteStep(
            operation.name, operation.subtask, workplace,
            in_operation_order(operation, (m for m in machines if m)), program, now,
        )
        part.route.append(step)
        part.carriers.clear()
        for listener in self.listeners:
            listener(part, part.location, now, step)

    def _owner(self, workplace: str) -> str:
        return next((w.machine for w in self.cell.workplaces if w.name == workplace), "")

    def _moved(self, part: Workpiece, location: str, now: float) -> None:
        for listener in self.listeners:
            listener(part, location, now)

    # --- questions a test asks -----------------------------------------------------------------
    def where(self) -> dict[int, str]:
        """Every workpiece still in the cell and where it is."""
        return {part.id: part.location for part in self.parts.values()}

    def out_count(self, conveyor: str | None = None) -> int:
        """Parts that left the cell (on `conveyor`), every one, remembered or not."""
        return self.exited.count_by(conveyor)

    def check_conservation(self) -> bool:
        """No workpiece was made or lost except at the entry and the exit.

        Every gripper holding a part holds one that is in the cell, the part names it among its
        holders and back, and a part held only by grippers is where its first holder carries it
        (a part two grippers hold counts once).
        """
        if self.created != len(self.parts) + self.exited.total:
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
                    "route": [step.operation for step in p.route],
                }
                for p in self.parts.values()
            },
            "created": self.created,
            "out_count": self.exited.total,
            "out": [{"id": i, "by": by, "t": t} for i, by, t in self.exited],  # the last ones
            "robots": {
                n: {"position": b.position, "inside": b.inside, "moving": b.moving,
                    "holding": b.holding}
                for n, b in self.robots.items()
            },
            "vices": {n: {"clamped": v.clamped, "processing": v.processing} for n, v in self.vices.items()},
            "belts": {n: {"running": b.running} for n, b in self.belts.items()},
        }


    # --- saved state ----------------------------------------------------------------------------
    def saved(self) -> dict[str, Any]:
        """Everything the world holds, as JSON: bodies, parts in the cell (whole), the last parts out
        and the books, so `restore` into a fresh plant of the same cell continues where this is."""
        return {
            "next_id": self._next_id,
            "created": self.created,
            "version": self.version,
            "robots": {n: dataclasses.asdict(b) for n, b in self.robots.items()},
            "vices": {n: dataclasses.asdict(b) for n, b in self.vices.items()},
            "belts": {n: dataclasses.asdict(b) for n, b in self.belts.items()},
            "parts": [_part_json(p) for p in self.parts.values()],
            "retired": [_part_json(p) for p in self.retired.values()],
            "exited": {"recent": [list(e) for e in self.exited], "by": dict(self.exited._by),
                       "total": self.exited.total},
        }

    def restore(self, state: dict[str, Any]) -> None:
        """Take over `saved()` of a plant of the same cell. Bodies are updated in place (the
        firmware holds them); parts are new objects."""
        for bodies, key in ((self.robots, "robots"), (self.vices, "vices"), (self.belts, "belts")):
            saved = state[key]
            if set(saved) != set(bodies):
                raise ValueError(f"saved {key} {sorted(saved)} are not the cell's {sorted(bodies)}")
            for name, body in bodies.items():
                for key_, value in saved[name].items():
                    setattr(body, key_, value)
        self._next_id = int(state["next_id"])
        self.created = int(state["created"])
        self.version = int(state["version"])
        self.parts = {p.id: p for p in map(_part_of, state["parts"])}
        self.retired = {p.id: p for p in map(_part_of, state["retired"])}
        exited = ExitLog(self.keep_left)
        for i, by, t in state["exited"]["recent"]:
            exited._recent.append((int(i), str(by), float(t)))
        exited._by.update({str(k): int(v) for k, v in state["exited"]["by"].items()})
        exited.total = int(state["exited"]["total"])
        self.exited = exited


def _part_json(part: Workpiece) -> dict[str, Any]:
    return {
        "id": part.id, "location": part.location, "holders": list(part.holders),
        "clamped": part.clamped, "route": [step.to_json() for step in part.route],
        "carriers": list(part.carriers), "left": part.left,
        "history": [[t, where] for t, where in part.history],
    }


def _part_of(data: dict[str, Any]) -> Workpiece:
    route = [RouteStep(s["operation"], s["subtask"], s["workplace"], tuple(s["machines"]), s["program"],
                       float(s["time"])) for s in data["route"]]
    return Workpiece(int(data["id"]), str(data["location"]), list(data["holders"]), bool(data["clamped"]),
                     route, list(data["carriers"]), bool(data["left"]),
                     [(float(t), str(where)) for t, where in data["history"]])


def _is_workplace(cell: Cell, name: str) -> bool:
    return any(w.name == name for w in cell.workplaces)
