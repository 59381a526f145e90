"""Conveyor firmware: carry the next workpiece in to its workplace, or the one on it out of the cell.

The belt will not start while a robot is in (or passing into) its workplace. An entry conveyor
(the task's operation from the entry uses it) only carries in, an exit conveyor only carries out.
A workpiece enters the cell when carry_in finishes (it appears on the workplace) and leaves it
when carry_out finishes; both are steps of its route (`plcnet.devices.route`).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from plcnet.cell.model import Cell, Machine, MachineKind
from plcnet.clock import Scheduler
from plcnet.devices.faults import FaultPlan
from plcnet.devices.firmware import Action, Firmware, Plan, Refuse
from plcnet.devices.plant import Plant
from plcnet.devices.vocabulary import Error


class Conveyor(Firmware):
    kind = MachineKind.CONVEYOR

    def __init__(
        self, cell: Cell, machine: Machine, plant: Plant, scheduler: Scheduler,
        faults: FaultPlan | None = None,
    ) -> None:
        super().__init__(cell, machine, plant, scheduler, faults)
        self.workplace = self.own_workplace()
        self.belt = plant.belts[machine.name]
        # Which end of the cell the belt serves: parts come in only from the entry and leave only
        # to the exit. A conveyor the task does not tie to either end may do both.
        ops = [op for op in cell.operations if machine.name in op.machines]
        feeds = any(op.source == cell.entry for op in ops)
        drains = any(op.target == cell.exit for op in ops)
        self.feeds = feeds or not drains
        self.drains = drains or not feeds

    def plan(self, code: str, signals: Mapping[str, Any]) -> Plan:
        part = self.plant.part_at(self.workplace)
        if self.plant.robots_in(self.workplace):
            return Refuse(Error.ROBOT_IN_WORKSPACE)
        if code == "carry_in":
            if not self.feeds:
                return Refuse(Error.NO_PART)  # nothing comes in from this end of the belt
            if part is not None:
                return Refuse(Error.PART_PRESENT)
            return self.action(code, signals, {})
        # carry_out
        if not self.drains:
            return Refuse(Error.BAD_TARGET)  # this belt does not lead out of the cell
        if part is None:
            return Refuse(Error.NO_PART)
        return self.action(code, signals, {"part": part.id})

    def action(self, code: str, signals: Mapping[str, Any], memo: Mapping[str, Any]) -> Action:
        if code == "carry_in":
            return self._run(lambda: self.plant.create_part(self.workplace, self.scheduler.now(), self.name))
        part = self.part(memo["part"])
        return self._run(lambda: self.plant.remove_part(part, self.name, self.scheduler.now()), memo)

    def _run(self, effect: Any, memo: Mapping[str, Any] | None = None) -> Action:
        def start() -> None:
            self.belt.running = True

        def stop() -> None:
            self.belt.running = False

        def finish() -> None:
            stop()
            effect()

        return Action(self.duration("carry_s"), finish, start, stop, dict(memo or {}))

    def flags(self) -> dict[str, Any]:
        return {
            "PartPresent": int(self.plant.part_at(self.workplace) is not None),
            "Running": int(self.belt.running),
        }
