"""Every small fault of one round, not a sample: for each global transition, every pattern of up
to two of its first round's frames lost or duplicated.

The frames of a coordinated round are each machine participant's Report (enabled) and the
coordinator's Fire; of a direct one (Fig. 8) the initiator's request and the responder's reply.
With k frames there are 2k patterns of one fault and 4·C(k, 2) of two. Each pattern is a whole
run (`plcnet.fuzz.runner.run_schedule`, no other fault) judged by every invariant; a lost frame is
one its sender believes sent, a duplicate the same frame twice (the receivers' alive counters
see the repeat).
"""

from __future__ import annotations

import itertools
from collections.abc import Iterator
from dataclasses import dataclass

import can

from plcnet.control.plan import SYSTEM, GlobalSpec, Via
from plcnet.fieldbus import Function, function_of, messages_by_id
from plcnet.fuzz.runner import Outcome, Target, run_schedule
from plcnet.fuzz.schedule import Schedule
from plcnet.runtime.cellrun import CellRun
from plcnet.testing.faulty_bus import PassThroughBus

ACTIONS = ("lost", "duplicated")
MAX_FAULTS = 2


@dataclass(frozen=True)
class RoundFrame:
    """One frame of a round: `kind` report, fire, request or reply, sent by `sender`."""

    kind: str
    sender: str

    def describe(self) -> str:
        return f"{self.sender}'s {self.kind}"


Pattern = tuple[tuple[RoundFrame, str], ...]  # (frame, action) for each faulty frame


def round_frames(spec: GlobalSpec) -> tuple[RoundFrame, ...]:
    if spec.via is Via.COORDINATOR:
        return (*(RoundFrame("report", m) for m in spec.machines), RoundFrame("fire", SYSTEM))
    initiator, responder = spec.machines
    return RoundFrame("request", initiator), RoundFrame("reply", responder)


def patterns(frames: tuple[RoundFrame, ...], most: int = MAX_FAULTS) -> list[Pattern]:
    """Every pattern of 1..`most` of `frames` each lost or duplicated, in a fixed order."""
    found: list[Pattern] = []
    for size in range(1, most + 1):
        for chosen in itertools.combinations(frames, size):
            for actions in itertools.product(ACTIONS, repeat=size):
                found.append(tuple(zip(chosen, actions, strict=True)))
    return found


def describe(pattern: Pattern) -> str:
    return ", ".join(f"{frame.describe()} {action}" for frame, action in pattern)


class RoundBus(PassThroughBus):
    """A controller's sends, with the first frame of each kind the pattern names for the global
    transition numbered `number` lost or sent twice; `hit` counts the faults done."""

    def __init__(self, bus: can.BusABC, run: CellRun, sender: str, number: int,
                 actions: dict[str, str]) -> None:
        self.by_id = messages_by_id(run.database)
        self.database = run.database
        self.number = number
        self.actions = dict(actions)  # kind -> action, removed once done
        self.hit = 0
        self.sender = sender
        super().__init__(bus)

    def _kind(self, msg: can.Message) -> str | None:
        message = self.by_id.get(msg.arbitration_id)
        function = None if message is None else function_of(message.name)
        if function not in (Function.REPORT, Function.FIRE, Function.SYNC):
            return None
        signals = self.database.decode_message(msg.arbitration_id, msg.data)
        if function is Function.SYNC:
            kind = str(signals["Kind"])
            return kind if int(signals["SyncId"]) == self.number and kind in ("request", "reply") else None
        if int(signals["GlobalId"]) != self.number:
            return None
        if function is Function.REPORT:
            return "report" if str(signals["State"]) == "enabled" else None
        return "fire"

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        action = self.actions.pop(self._kind(msg) or "", None) if self.actions else None
        if action is None:
            self.bus.send(msg, timeout)
            return
        self.hit += 1
        if action == "duplicated":
            self.bus.send(msg, timeout)
            self.bus.send(msg, timeout)


@dataclass(frozen=True)
class PatternOutcome:
    gid: str
    pattern: Pattern
    outcome: Outcome
    hit: int  # faults the pattern did (fewer than it names: a frame of it was never sent)


def run_pattern(target: Target, spec: GlobalSpec, pattern: Pattern) -> PatternOutcome:
    """One run of the target with the pattern's faults on the first round of `spec`."""
    buses: list[RoundBus] = []

    def setup(run: CellRun) -> None:
        for name, node in run.controllers.items():
            actions = {frame.kind: action for frame, action in pattern if frame.sender == name}
            if actions:
                bus = RoundBus(node.port.bus, run, name, spec.number, actions)
                node.port.bus = bus
                buses.append(bus)

    schedule = Schedule(0, "exhaustive", 0.0, ())
    outcome = run_schedule(target, schedule, setup=setup)
    return PatternOutcome(spec.gid, pattern, outcome, sum(bus.hit for bus in buses))


def all_patterns(target: Target) -> Iterator[tuple[GlobalSpec, Pattern]]:
    """(global transition, pattern) for every pattern of every global transition of the cell."""
    for spec in target.plan.globals:
        for pattern in patterns(round_frames(spec)):
            yield spec, pattern


def pattern_counts(target: Target) -> dict[str, int]:
    """How many patterns each global transition has."""
    return {spec.gid: len(patterns(round_frames(spec))) for spec in target.plan.globals}
