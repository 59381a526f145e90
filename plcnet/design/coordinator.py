"""The coordinator table (paper §4): every transition that ends up in two or more controllers'
nets is a global transition, G1.. for the conceptual transitions in task order, then the
machine-to-machine synchronizations of the detailed net in task order.

Which way a global transition is synchronized (`via`): through the coordinator when the system
controller takes part or three or more machines do; two machines alone synchronize directly,
request and reply (paper Fig. 8). `Via` and `SYSTEM` are `plcnet.cell.participants`' words, shared
with the control layer that runs the table.
"""

from __future__ import annotations

from dataclasses import dataclass

from plcnet.cell.participants import SYSTEM, Via

COORDINATOR = Via.COORDINATOR
DIRECT = Via.DIRECT


@dataclass(frozen=True)
class GlobalTransition:
    """G<n>: its participants ("system" first, then the cell's machine order), the name of its
    part in each participant's local net, the transition of the detailed net it comes from."""

    gid: str
    participants: tuple[str, ...]
    parts: tuple[tuple[str, str], ...]
    via: Via
    label: str
    detailed: str

    def part(self, participant: str) -> str:
        return dict(self.parts)[participant]

    def to_json(self) -> dict:
        return {
            "participants": list(self.participants),
            "via": self.via.value,
            "label": self.label,
            "parts": dict(self.parts),
            "detailed": self.detailed,
        }


def via_rule(participants: tuple[str, ...]) -> Via:
    if SYSTEM in participants or len(participants) >= 3:
        return Via.COORDINATOR
    return Via.DIRECT


def coordinator_table(globals_: tuple[GlobalTransition, ...]) -> dict:
    """The table as plain data: what coordinator.yaml holds."""
    return {g.gid: g.to_json() for g in globals_}
