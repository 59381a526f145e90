"""Robot firmware: turn between robot positions, enter and leave workplaces, grip and release.

Positions and workplaces come from the cell: `move` goes between robot positions (the robot must
not be inside a workplace), `approach` enters a workplace from its approach position, `retreat`
goes back there, `home` returns to the home position from anywhere (leaving a workplace first).
Interlocks are latched faults, checked before the arm moves: entering a workplace whose machine is
working (a running belt, a machining center processing or moving its vice), entering with a part
where a part already is, or where another robot is (collision); pulling a gripped part out of a
clamped vice; releasing a part outside a workplace (the gripper stays shut, nothing is dropped).

Meeting points (a position `meets` another in the cell file) are where two robots' grippers meet:
standing at one, a robot grips the part the robot standing still at the other holds out; the part
is then held by both, and either may let go while the other holds it (a handover). Releasing
there with nobody else holding is still a mid-air release, and moving away from the other while
both hold the part would tear it out of the other gripper (latched like pulling it out of a vice).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from plcnet.cell.model import Cell, Machine, MachineKind
from plcnet.clock import Scheduler
from plcnet.devices.faults import FaultPlan
from plcnet.devices.firmware import Action, Firmware, Plan, Refuse, Trip
from plcnet.devices.plant import Plant, Workpiece
from plcnet.devices.vocabulary import Error


class Robot(Firmware):
    kind = MachineKind.ROBOT

    def __init__(
        self, cell: Cell, machine: Machine, plant: Plant, scheduler: Scheduler,
        faults: FaultPlan | None = None,
    ) -> None:
        super().__init__(cell, machine, plant, scheduler, faults)
        self.body = plant.robots[machine.name]
        self.positions = set(cell.position_names)
        self.approach_of = {w.name: w.approach for w in cell.workplaces if w.approach is not None}
        self.owner_of = {w.name: w.machine for w in cell.workplaces}
        home = machine.home if machine.home in self.positions else None
        self.home = home or (cell.position_names[0] if cell.positions else self.body.position)

    def params(self, signals: Mapping[str, Any]) -> tuple[Any, ...]:
        return (str(signals.get("Target", "none")),)

    def plan(self, code: str, signals: Mapping[str, Any]) -> Plan:
        target = str(signals.get("Target", "none"))
        body = self.body
        if code == "move":
            if target not in self.positions:
                return Refuse(Error.BAD_TARGET)
            if body.inside is not None:
                return Refuse(Error.WRONG_POSITION)
            if self._pinned() and target != body.position:
                return Trip(Error.PART_CLAMPED)
            return self.action(code, signals, {})
        if code == "approach":
            if target not in self.approach_of:
                return Refuse(Error.BAD_TARGET)
            if body.inside is not None or body.position != self.approach_of[target]:
                return Refuse(Error.WRONG_POSITION)
            if self._pinned():
                return Trip(Error.PART_CLAMPED)
            return self._enter(target) or self.action(code, signals, {})
        if code == "retreat":
            if body.inside is None:
                return Refuse(Error.WRONG_POSITION)
            return self._leave() or self.action(code, signals, {})
        if code == "grip":
            return self._grip()
        if code == "release":
            return self._release()
        # home
        if self._pinned() and self.home != body.position:
            return Trip(Error.PART_CLAMPED)
        if body.inside is not None:
            return self._leave() or self.action(code, signals, {})
        return self.action(code, signals, {})

    def action(self, code: str, signals: Mapping[str, Any], memo: Mapping[str, Any]) -> Action:
        target = str(signals.get("Target", "none"))
        body = self.body
        if code == "move":
            return self._travel(target, self._move_time(target))
        if code == "approach":
            return self._entering(target)
        if code == "retreat":
            return self._leaving(self.approach_of.get(body.inside or "", body.position), 0.0)
        if code == "grip":
            part = self.part(memo["part"])
            meets = memo.get("meets")
            return self._taking_over(meets, part) if meets is not None else self._gripping(part)
        if code == "release":
            return self._releasing(self.part(memo["part"]))
        # home
        if body.inside is not None:
            approach = self.approach_of.get(body.inside, body.position)
            return self._leaving(self.home, self._move_time(self.home, approach))
        return self._travel(self.home, self._move_time(self.home))

    def _grip(self) -> Plan:
        body = self.body
        meets = self.cell.meets(body.position) if body.inside is None else None
        if body.inside is None and meets is None:
            return Refuse(Error.WRONG_POSITION)
        if body.holding is not None:
            return Refuse(Error.GRIPPER_FULL)
        if meets is not None:
            offered = self.plant.held_out_at(meets)
            if offered is None or len(offered[1].holders) != 1:
                return Refuse(Error.NO_PART)
            return self._taking_over(meets, offered[1])
        assert body.inside is not None
        part = self.plant.part_at(body.inside)
        if part is None or part.holders:
            return Refuse(Error.NO_PART)
        return self._gripping(part)

    def _gripping(self, part: Workpiece) -> Action:
        body = self.body

        def grip() -> None:
            body.gripper_closed, body.holding = True, part.id
            self.plant.grip(part, self.name)

        return Action(self.duration("grip_s"), grip, memo={"part": part.id})

    def _taking_over(self, meets: str, part: Workpiece) -> Action:
        """Grip, at a meeting point, the part the robot at the paired position holds out."""
        body = self.body

        def grip() -> None:
            body.gripper_closed = True
            still = self.plant.held_out_at(meets)
            if still is not None and still[1] is part and len(part.holders) == 1:
                body.holding = part.id  # still held out there: now both hold it
                self.plant.grip(part, self.name)
            # otherwise the part was taken away meanwhile: the gripper closes on nothing

        return Action(self.duration("grip_s"), grip, memo={"part": part.id, "meets": meets})

    def _release(self) -> Plan:
        body = self.body
        if body.holding is None:
            return Refuse(Error.GRIPPER_EMPTY)
        held = self.plant.parts[body.holding]
        if body.inside is None and not self._others_hold(held):
            return Trip(Error.MID_AIR_RELEASE)
        return self._releasing(held)

    def _releasing(self, held: Workpiece) -> Action:
        body = self.body

        def start() -> None:
            body.releasing = True

        def release() -> None:
            body.gripper_closed, body.holding, body.releasing = False, None, False
            self.plant.ungrip(held, self.name, self.scheduler.now())  # handed over, or put down

        def abort() -> None:
            body.releasing = False

        return Action(self.duration("release_s"), release, start, abort, {"part": held.id})

    def _others_hold(self, part: Workpiece) -> bool:
        """Another gripper holds the part and is not letting go of it."""
        return any(h != self.name and not self.plant.robots[h].releasing for h in part.holders)

    def _pinned(self) -> bool:
        """The part in the gripper is held by another gripper too: the arm must not move away."""
        body = self.body
        return body.holding is not None and len(self.plant.parts[body.holding].holders) > 1

    def _move_time(self, target: str, start: str | None = None) -> float:
        return 0.0 if target == (start or self.body.position) else self.duration("move_s")

    def _travel(self, target: str, duration: float) -> Action:
        body = self.body

        def arrive() -> None:
            body.moving, body.position = False, target

        return Action(duration, arrive, self._set_moving, self._stop)

    def _enter(self, workplace: str) -> Trip | None:
        """The interlocks of entering `workplace` (None: it may)."""
        body = self.body
        others = [r for r in self.plant.robots_in(workplace) if r != self.name]
        if others:
            return Trip(Error.COLLISION)
        if self.plant.machine_working(self.owner_of[workplace]):
            return Trip(Error.INTERLOCK)
        if body.holding is not None and self.plant.part_at(workplace) is not None:
            return Trip(Error.COLLISION)
        return None

    def _entering(self, workplace: str) -> Action:
        body = self.body

        def start() -> None:
            body.moving, body.passage = True, workplace

        def arrive() -> None:
            body.moving, body.passage, body.inside, body.position = False, None, workplace, workplace
            if body.holding is not None:
                self.plant.move_part(self.plant.parts[body.holding], workplace, self.scheduler.now())

        return Action(self.duration("approach_s"), arrive, start, self._stop)

    def _leave(self) -> Trip | None:
        """The interlock of leaving the workplace the robot is in (None: it may)."""
        body = self.body
        if body.holding is not None and self.plant.parts[body.holding].clamped:
            return Trip(Error.PART_CLAMPED)
        return None

    def _leaving(self, target: str, extra: float) -> Action:
        body = self.body
        workplace = body.inside
        assert workplace is not None

        def start() -> None:
            body.moving, body.passage = True, workplace

        def arrive() -> None:
            body.moving, body.passage, body.inside, body.position = False, None, None, target
            if body.holding is not None:
                self.plant.move_part(self.plant.parts[body.holding], self.name, self.scheduler.now())

        return Action(self.duration("retreat_s") + extra, arrive, start, self._stop)

    def _set_moving(self) -> None:
        self.body.moving = True

    def _stop(self) -> None:
        self.body.moving, self.body.passage = False, None

    def flags(self) -> dict[str, Any]:
        body = self.body
        return {
            "Position": body.position,
            "GripperClosed": int(body.gripper_closed),
            "Holding": int(body.holding is not None),
            "Moving": int(body.moving),
        }
