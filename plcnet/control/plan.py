"""What each controller runs, independent of how the design layer derived it.

A `CellPlan` is the contract between design and runtime: the nets, which transition of which net
is a part of which global transition, and how each global transition is synchronised. `SYSTEM`
and `Via` belong to `plcnet.cell.participants` (design needs them too); they are re-exported here.
"""

from __future__ import annotations

from dataclasses import dataclass

from plcnet.cell.model import Cell, Machine
from plcnet.cell.participants import SYSTEM, Via
from plcnet.net.model import Net

__all__ = ["SYSTEM", "CellPlan", "ControllerPlan", "GlobalSpec", "Via"]


@dataclass(frozen=True)
class GlobalSpec:
    """One global transition: its id, its number on the bus, its parts in each participant."""

    gid: str
    number: int
    participants: tuple[str, ...]
    parts: tuple[tuple[str, str], ...]  # (participant, transition name in its net)
    via: Via
    label: str = ""

    def part(self, participant: str) -> str:
        for who, transition in self.parts:
            if who == participant:
                return transition
        raise KeyError(f"{self.gid} has no part in {participant}")

    @property
    def machines(self) -> tuple[str, ...]:
        return tuple(p for p in self.participants if p != SYSTEM)


@dataclass(frozen=True)
class ControllerPlan:
    """One controller: its name, node id, scan cycle and net; `machine` is None for the system."""

    name: str
    node_id: int
    cycle_s: float
    net: Net
    machine: Machine | None = None


@dataclass(frozen=True)
class CellPlan:
    cell: Cell
    controllers: tuple[ControllerPlan, ...]
    globals: tuple[GlobalSpec, ...]
    heartbeat_s: float

    def controller(self, name: str) -> ControllerPlan:
        for plan in self.controllers:
            if plan.name == name:
                return plan
        raise KeyError(name)

    def globals_of(self, participant: str) -> tuple[GlobalSpec, ...]:
        return tuple(g for g in self.globals if participant in g.participants)

    def by_number(self) -> dict[int, GlobalSpec]:
        return {g.number: g for g in self.globals}

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(plan.name for plan in self.controllers)
