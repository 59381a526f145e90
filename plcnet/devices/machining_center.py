"""Machining center firmware: a vice that clamps the workpiece in its working space, and programs.

Clamping needs a part in the working space; a program needs the vice clamped on an unprocessed
part and no robot inside (the door interlock). Unclamping while a robot grips the part is allowed:
that is how the robot takes the processed part out.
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


class MachiningCenter(Firmware):
    kind = MachineKind.MACHINING_CENTER

    def __init__(
        self, cell: Cell, machine: Machine, plant: Plant, scheduler: Scheduler,
        faults: FaultPlan | None = None,
    ) -> None:
        super().__init__(cell, machine, plant, scheduler, faults)
        self.workplace = self.own_workplace()
        self.vice = plant.vices[machine.name]

    def params(self, signals: Mapping[str, Any]) -> tuple[Any, ...]:
        return (signals.get("Program", 0),)

    def plan(self, code: str, signals: Mapping[str, Any]) -> Plan:
        part = self.plant.part_at(self.workplace)
        vice = self.vice
        if code == "clamp":
            if vice.clamped:
                return Refuse(Error.VICE_CLAMPED)
            if part is None:
                return Refuse(Error.NO_PART)

            def clamp() -> None:
                vice.moving, vice.clamped, part.clamped = False, True, True

            return Action(self.duration("clamp_s"), clamp, self._vice_moving, self._vice_still)
        if code == "unclamp":
            if not vice.clamped:
                return Refuse(Error.VICE_OPEN)

            def unclamp() -> None:
                vice.moving, vice.clamped = False, False
                if part is not None:
                    part.clamped = False

            return Action(self.duration("unclamp_s"), unclamp, self._vice_moving, self._vice_still)
        # process
        if not vice.clamped:
            return Refuse(Error.VICE_OPEN)
        if part is None:
            return Refuse(Error.NO_PART)
        if part.processed:
            return Refuse(Error.PART_PROCESSED)
        if self.plant.robots_in(self.workplace):
            return Refuse(Error.ROBOT_IN_WORKSPACE)
        program = int(signals.get("Program", 0))

        def start() -> None:
            vice.processing = True

        def stop() -> None:
            vice.processing = False

        def done() -> None:
            stop()
            part.processed, part.program = True, program

        return Action(self.duration("process_s"), done, start, stop)

    def _vice_moving(self) -> None:
        self.vice.moving = True

    def _vice_still(self) -> None:
        self.vice.moving = False

    def flags(self) -> dict[str, Any]:
        part = self.plant.part_at(self.workplace)
        return {
            "ViceClamped": int(self.vice.clamped),
            "Processing": int(self.vice.processing),
            "PartPresent": int(part is not None),
            "ProcessedPart": int(part is not None and part.processed),
        }
