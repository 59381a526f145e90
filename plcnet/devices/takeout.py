"""The operator's hands in the emulated plant: take workpieces out of a machine (`TakeOut` frames).

A part held in a gripper or lying on a workplace cannot be removed by any machine's command; an
operator takes it out. `plcnet home` asks for that with the operator's `TakeOut` frame
(`plcnet.fieldbus.operator_dbc`), naming the machine by its node id; the emulated plant answers it
here, a real plant ignores it. As a careful operator would, it takes nothing from a machine that
moves, nor a part clamped in a vice (the vice must be opened first), and it opens a robot's
gripper it takes a part out of (or finds closed on nothing), since no command opens an empty
gripper.

The plant's books stay balanced (`Plant.check_conservation`): a part taken out left the cell,
through the operator's hands instead of the exit conveyor, so it is counted among the parts
that left (`Plant.exited`, by `OPERATOR`) but not among the finished ones (`Plant.retired`,
whose routes are complete), and its last location is `OPERATOR`.
"""

from __future__ import annotations

from plcnet.devices.plant import Plant, Workpiece

OPERATOR = "operator"  # where a part taken out went, and who took it out of the cell


def reachable_parts(plant: Plant, machine: str) -> list[Workpiece]:
    """The parts an operator can take out of `machine` now: held in its gripper or lying on its
    workplace, not clamped, with nothing that holds them in motion."""
    parts: list[Workpiece] = []
    robot = plant.robots.get(machine)
    if robot is not None:
        if robot.holding is not None and not (robot.moving or robot.releasing):
            parts.append(plant.parts[robot.holding])
    else:
        workplace = plant.workplace_of(machine)
        part = plant.part_at(workplace.name) if workplace is not None else None
        if part is not None and not plant.machine_working(machine):
            parts.append(part)
    return [part for part in parts if not part.clamped and not _moved_by_a_holder(plant, part)]


def take_out(plant: Plant, machine: str, now: float) -> list[Workpiece]:
    """Take out every part `machine` holds or has on its workplace; the parts taken out.

    Robots whose gripper held such a part get it opened; a robot that stands still with its
    gripper closed on nothing gets it opened too.
    """
    taken = reachable_parts(plant, machine)
    for part in taken:
        for holder in list(part.holders):
            _open_gripper(plant, holder)
        _leave(plant, part, now)
    robot = plant.robots.get(machine)
    if robot is not None and robot.gripper_closed and robot.holding is None and not robot.moving:
        robot.gripper_closed = False
    return taken


def _moved_by_a_holder(plant: Plant, part: Workpiece) -> bool:
    return any(plant.robots[h].moving or plant.robots[h].releasing for h in part.holders)


def _open_gripper(plant: Plant, robot: str) -> None:
    body = plant.robots[robot]
    body.holding, body.gripper_closed, body.releasing = None, False, False


def _leave(plant: Plant, part: Workpiece, now: float) -> None:
    del plant.parts[part.id]
    part.holders.clear()
    part.carriers.clear()
    part.location = OPERATOR
    part.left = True
    part.history.append((now, OPERATOR))
    plant.exited.append((part.id, OPERATOR, now))
    for listener in plant.listeners:
        listener(part, OPERATOR, now)
