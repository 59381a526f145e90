"""What a controller is, read from outside: for the runtime's status, tests and a stepping driver.

A snapshot is a frozen copy, so whoever holds it cannot change the controller through it and it
stays what it was while the controller runs on. It is a view, not the retained state: the
protocol's memory (reservations, sequence numbers) is not in it.
"""

from __future__ import annotations

from dataclasses import dataclass

from plcnet.fieldbus import NodeState


@dataclass(frozen=True)
class ControllerCounts:
    """Counters of one controller; the ones a kind of controller does not have stay 0."""

    scans: int = 0  # scans run
    frames_sent: int = 0  # frames its port put on the bus
    firings: int = 0  # transitions fired, local ones and parts of global ones
    reports_sent: int = 0  # a machine controller's Report frames
    fires_done: int = 0  # a machine controller's coordinated parts fired on a Fire
    global_firings: int = 0  # the system controller's Fires sent for new rounds


@dataclass(frozen=True)
class ControllerSnapshot:
    """One controller now: its heartbeat state, marking, latched faults and counters."""

    name: str
    state: NodeState
    marking: frozenset[str]
    faults: tuple[str, ...]
    counts: ControllerCounts
    hold_reason: str | None = None  # the system controller's hold, if the cell holds
    suspended: bool = False  # fallen silent (a crash injected) until resumed
