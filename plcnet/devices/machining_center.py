"""Machining center firmware: a vice that clamps the workpiece in its working space, and programs.

Clamping needs a part in the working space; a program needs the vice clamped on a part whose route
has this processing due (`operation_for`) and no robot inside (the door interlock). Unclamping
while a robot grips the part is allowed: that is how the robot takes the processed part out.
`ProcessedPart` tells whether the processing at this workplace is done: the route has it and no
further processing here is due.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from plcnet.cell.model import Cell, Machine, MachineKind, Operation
from plcnet.clock import Scheduler
from plcnet.devices.faults import FaultPlan
from plcnet.devices.firmware import Action, Firmware, Plan, Refuse
from plcnet.devices.plant import Plant, Workpiece
from plcnet.devices.route import processings_at, program_of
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
        self.processings = processings_at(cell, self.workplace, machine.name)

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
            return self.action(code, signals, {"part": part.id})
        if code == "unclamp":
            if not vice.clamped:
                return Refuse(Error.VICE_OPEN)
            return self.action(code, signals, {"part": None if part is None else part.id})
        # process
        if not vice.clamped:
            return Refuse(Error.VICE_OPEN)
        if part is None:
            return Refuse(Error.NO_PART)
        program = int(signals.get("Program", 0))
        operation = self.operation_for(part, program)
        if isinstance(operation, Error):
            return Refuse(operation)
        if self.plant.robots_in(self.workplace):
            return Refuse(Error.ROBOT_IN_WORKSPACE)
        return self.action(code, signals, {"part": part.id, "operation": operation.name})

    def action(self, code: str, signals: Mapping[str, Any], memo: Mapping[str, Any]) -> Action:
        vice = self.vice
        part = None if memo.get("part") is None else self.part(memo["part"])
        if code == "clamp":
            assert part is not None

            def clamp() -> None:
                vice.moving, vice.clamped, part.clamped = False, True, True

            return Action(self.duration("clamp_s"), clamp, self._vice_moving, self._vice_still, dict(memo))
        if code == "unclamp":

            def unclamp() -> None:
                vice.moving, vice.clamped = False, False
                if part is not None:
                    part.clamped = False

            return Action(self.duration("unclamp_s"), unclamp, self._vice_moving, self._vice_still,
                          dict(memo))
        # process
        assert part is not None
        program = int(signals.get("Program", 0))
        operation = next(op for op in self.processings if op.name == memo["operation"])

        def start() -> None:
            vice.processing = True

        def stop() -> None:
            vice.processing = False

        def done() -> None:
            stop()
            self.plant.program_finished(part, operation, self.name, program, self.scheduler.now())

        return Action(self.duration("process_s"), done, start, stop, dict(memo))

    def operation_for(self, part: Workpiece, program: int) -> Operation | Error:
        """Which operation of the part's route a `process` with `program` is, or why it may not run.

        It is the part's next due operation when that is a processing at this workplace by this
        machine and its program (`params.program`, default 0) is `program`. Otherwise the process is
        refused: `part_processed` when the route already has a processing here with this program
        done (the same operation again), `not_due` when it has not: a processing here that comes
        later in the task, a part whose route has not reached this workplace yet, or a Program that
        differs from the one the route expects now. Another machine's processing never counts.
        """
        due = self.plant.due(part)
        if due is not None and due in self.processings and program_of(due) == program:
            return due
        done = {step.operation for step in part.route}
        if any(op.name in done and program_of(op) == program for op in self.processings):
            return Error.PART_PROCESSED
        return Error.NOT_DUE

    def processed_here(self, part: Workpiece) -> bool:
        """The route has the processing at this workplace done: some done, none due next."""
        due = self.plant.due(part)
        if due is not None and due in self.processings:
            return False
        done = {step.operation for step in part.route}
        return any(op.name in done for op in self.processings)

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
            "ProcessedPart": int(part is not None and self.processed_here(part)),
        }
