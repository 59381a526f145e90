"""A fault schedule: what goes wrong in one fuzz run, where and when, drawn from one seed.

The same seed, cell and profile always give the same schedule (`draw_schedule`), so a failing run
is reproduced from its seed alone; `Schedule.only` keeps some of its faults, which is what the
shrinker searches over and what `plcnet fuzz --keep` runs again.

Faults are in the words of the injectors they use (`plcnet.fuzz.inject`): frame faults on a
controller's sends (a window with a rate: a burst, short and dense, or a steady rate over the
whole fault phase; a repeated frame's copy may come up to 0.3 s late, past a round), frame faults
of a device (its own fault plan: a burst, or a steady rate from the start), a device command that
stalls or fails on its n-th run, a babbling device, a controller that falls silent and comes
back, one killed and restarted from its retained state, a slow scan clock (scans late,
overrunning) and a controller whose sends are all lost (bus-off).

Half of the controllers' frame-fault windows are aimed at a coordination round: they open just
before a global transition fired in a clean run of the cell (`rounds`), on one of its
participants, where a frame lost, repeated or held back crosses the round's boundary (a rate
spread over the whole run rarely hits the few frames of a round).

`Schedule.only` also shortens windows (`cuts`: the part of a fault's window kept), which is how
the shrinker, after the fewest faults, looks for the shortest windows that still fail.
"""

from __future__ import annotations

import random
from collections.abc import Iterable
from dataclasses import dataclass, replace

from plcnet.cell.model import Cell, Machine, MachineKind
from plcnet.cell.participants import SYSTEM

# Controller-side (a window on the node's sends) and device-side (the device's fault plan).
CONTROLLER_FRAMES = ("drop", "duplicate", "corrupt", "delay")
DEVICE_FRAMES = ("device_drop", "device_duplicate", "device_corrupt", "device_delay")
COMMANDS = ("stall", "fail")
NODES = ("silent", "restart", "slow", "bus_off")
KINDS = (*CONTROLLER_FRAMES, *DEVICE_FRAMES, *COMMANDS, "babble", *NODES)

# What `replay --verify` cannot re-execute: nothing now. A controller's frames are on record as its
# scan made them and what the injector did to each on the wire as its fate (`/can/fate`), which
# the verify honours; a restarted controller's state at its restart is a `/snapshot` of it.
NOT_REPLAYED: frozenset[str] = frozenset()

PROFILES: dict[str, tuple[str, ...]] = {
    "mixed": KINDS,
    "frames": (*CONTROLLER_FRAMES, *DEVICE_FRAMES),
    "nodes": (*NODES, "babble"),
    "devices": (*DEVICE_FRAMES, *COMMANDS, "babble"),
    "protocol": ("drop", "duplicate", "delay", "silent", "restart"),  # the coordination rounds
    "replayable": tuple(k for k in KINDS if k not in NOT_REPLAYED),
    "rounds": ("drop", "duplicate", "delay"),  # every window aimed at a coordination round
}
AIMED = frozenset({"rounds"})  # profiles whose controller frame faults are all aimed at rounds
DEFAULT_PROFILE = "mixed"
MAX_FAULTS = 4  # per run: enough to combine, few enough to shrink quickly

_COMMAND_CODES: dict[MachineKind, tuple[str, ...]] = {
    MachineKind.CONVEYOR: ("carry_in", "carry_out"),
    MachineKind.ROBOT: ("move", "approach", "retreat", "grip", "release"),
    MachineKind.MACHINING_CENTER: ("clamp", "unclamp", "process"),
}


@dataclass(frozen=True)
class Fault:
    """One fault: `kind` (one of KINDS) on `target` (a controller or a machine) from `at` for
    `duration` seconds; `rate` a probability per frame, `amount` the kind's number (seconds of
    delay or lateness, the babble period), `code` and `nth` a command's run (of a controller's
    frame fault: the message function it hits, "" for every frame)."""

    kind: str
    target: str
    at: float = 0.0
    duration: float = 0.0
    rate: float = 0.0
    amount: float = 0.0
    code: str = ""
    nth: int = 0

    @property
    def end(self) -> float:
        return self.at + self.duration

    def describe(self) -> str:
        window = f"{self.at:.3f}-{self.end:.3f} s"
        if self.kind in CONTROLLER_FRAMES:
            extra = f", {self.amount * 1e3:.0f} ms" if self.kind == "delay" else ""
            if self.kind == "duplicate" and self.amount:
                extra = f", the copy {self.amount * 1e3:.0f} ms late"
            which = f"{self.code} frames" if self.code else "frames"
            return f"{self.target} {which} {self.kind} p={self.rate:.3f}{extra} at {window}"
        if self.kind in DEVICE_FRAMES:
            extra = f", {self.amount * 1e3:.0f} ms" if self.kind == "device_delay" else ""
            when = f"at {window}" if self.duration else "throughout"
            return f"{self.target} device frames {self.kind[7:]} p={self.rate:.3f}{extra} {when}"
        if self.kind in COMMANDS:
            return f"{self.target} device {self.kind}s its {_ordinal(self.nth)} {self.code}"
        if self.kind == "babble":
            return f"{self.target} device babbles every {self.amount * 1e3:.1f} ms at {window}"
        if self.kind == "slow":
            return f"{self.target} scans {self.amount * 1e3:.0f} ms late, overrunning, at {window}"
        what = {"silent": "falls silent", "restart": "killed and restarted from its retained state",
                "bus_off": "bus-off (every frame it sends lost)"}[self.kind]
        return f"{self.target} {what} at {window}"


@dataclass(frozen=True)
class Round:
    """A global transition's firing in a clean run: when, its participants, and (coordinated)
    the machine participant whose Report came last, completing it, and when that Report came."""

    at: float
    participants: tuple[str, ...]
    last: str = ""
    last_at: float = 0.0


Cut = tuple[int, float, float]  # (fault index, start, end): the share of its window kept, 0..1


def parse_keep(text: str) -> tuple[list[int], list[Cut]]:
    """`--keep` words: `0,2` (faults 0 and 2) or `2@0.5-0.75` (fault 2, the third quarter of its
    window only); 'none' keeps no fault. A word that is neither is a ValueError."""
    if text == "none":
        return [], []
    keep: list[int] = []
    cuts: list[Cut] = []
    for word in text.split(","):
        index, _, window = word.strip().partition("@")
        keep.append(int(index))
        if window:
            start, _, end = window.partition("-")
            low, high = float(start), float(end)
            if not 0.0 <= low < high <= 1.0:
                raise ValueError(f"window {window!r} of fault {index}: expected A-B with 0 <= A < B <= 1")
            cuts.append((int(index), low, high))
    return keep, cuts


def keep_words(indices: Iterable[int], cuts: Iterable[Cut]) -> str:
    """The `--keep` text of some faults and cuts (`parse_keep` reads it back)."""
    window = {i: (a, b) for i, a, b in cuts}
    words = [f"{i}@{window[i][0]:g}-{window[i][1]:g}" if i in window else str(i) for i in indices]
    return ",".join(words) or "none"


@dataclass(frozen=True)
class Schedule:
    """The faults drawn for one run, and which of them it injects (`kept`; None: all); every
    window ends by `horizon_s`."""

    seed: int
    profile: str
    horizon_s: float
    drawn: tuple[Fault, ...]
    kept: tuple[int, ...] | None = None
    cuts: tuple[Cut, ...] = ()

    @property
    def indices(self) -> tuple[int, ...]:
        return self.kept if self.kept is not None else tuple(range(len(self.drawn)))

    @property
    def faults(self) -> tuple[Fault, ...]:
        window = {i: (a, b) for i, a, b in self.cuts}
        return tuple(_cut(self.drawn[i], *window[i]) if i in window else self.drawn[i]
                     for i in self.indices)

    def only(self, keep: Iterable[int], cuts: Iterable[Cut] = ()) -> Schedule:
        """The schedule injecting the drawn faults at `keep` only (indices into `drawn`), each
        fault named in `cuts` in the part of its window kept there."""
        chosen = tuple(sorted(set(keep)))
        bad = [i for i in chosen if not 0 <= i < len(self.drawn)]
        if bad:
            raise ValueError(f"fault {bad[0]} is not in the schedule (it has {len(self.drawn)}: 0-"
                             f"{len(self.drawn) - 1})")
        kept_cuts = tuple(sorted((i, a, b) for i, a, b in cuts if i in chosen))
        for i, _, _ in kept_cuts:
            if not self.drawn[i].duration:
                raise ValueError(f"fault {i} has no window to cut")
        return replace(self, kept=chosen, cuts=kept_cuts)

    @property
    def keep_text(self) -> str:
        """What `--keep` says to run this part of the drawn schedule again."""
        return keep_words(self.indices, self.cuts)

    @property
    def replayable(self) -> bool:
        """Whether `replay --verify` can re-execute this run's recording."""
        return not any(f.kind in NOT_REPLAYED for f in self.faults)

    def lines(self) -> list[str]:
        return [f"[{i}] {f.describe()}" for i, f in zip(self.indices, self.faults, strict=True)]


def draw_schedule(cell: Cell, seed: int, profile: str, horizon_s: float,
                  controllers: Iterable[str], rounds: Iterable[Round] = ()) -> Schedule:
    """The schedule of `seed` for `cell` (its controllers as planned, the rounds of a clean run):
    1..MAX_FAULTS faults of the profile's kinds, every window inside (0, horizon_s]."""
    kinds = PROFILES[profile]
    rng = random.Random(f"plcnet-fuzz/{cell.name}/{profile}/{seed}")
    names = tuple(controllers)
    aims = tuple(r for r in rounds if 0.2 < r.at < horizon_s * 0.95 and set(r.participants) <= set(names))
    aimed = 1.0 if profile in AIMED else 0.5
    machines = cell.machines
    faults = []
    for _ in range(rng.randint(1, MAX_FAULTS)):
        kind = rng.choice(kinds)
        faults.append(_draw(rng, kind, names, machines, horizon_s, aims, aimed))
    return Schedule(seed, profile, horizon_s, _one_regime(faults))


def _one_regime(faults: list[Fault]) -> tuple[Fault, ...]:
    """A device's frame faults all in the window of its first (a device's fault plan has one):
    a later burst on a device with a steady rate becomes a steady rate (at most the steady
    range's 3 %), a later steady rate on a device with a burst acts in that burst."""
    first: dict[str, Fault] = {}
    out = []
    for fault in faults:
        if fault.kind in DEVICE_FRAMES:
            lead = first.setdefault(fault.target, fault)
            if bool(lead.duration) != bool(fault.duration):
                rate = fault.rate if lead.duration else min(fault.rate, 0.03)
                fault = replace(fault, at=lead.at, duration=lead.duration, rate=rate)
        out.append(fault)
    return tuple(out)


def _draw(rng: random.Random, kind: str, controllers: tuple[str, ...], machines: tuple[Machine, ...],
          horizon: float, rounds: tuple[Round, ...], aimed: float) -> Fault:
    machine = rng.choice(machines)
    if kind in DEVICE_FRAMES:
        delay = round(rng.uniform(0.002, 0.05), 4) if kind == "device_delay" else 0.0
        if rng.random() < 0.5:  # a steady rate from the start
            return Fault(kind, machine.name, rate=round(rng.uniform(0.003, 0.03), 4), amount=delay)
        at = round(rng.uniform(0.1, horizon * 0.9), 3)  # a burst
        duration = rng.uniform(0.02, min(0.5, max(horizon - at, 0.03)))
        return Fault(kind, machine.name, at, round(duration, 3), round(rng.uniform(0.3, 1.0), 4), delay)
    if kind in COMMANDS:
        return Fault(kind, machine.name, code=rng.choice(_COMMAND_CODES[machine.kind]), nth=rng.randint(1, 3))
    at = round(rng.uniform(0.1, horizon * 0.9), 3)
    if kind in CONTROLLER_FRAMES:
        target, code, frames = rng.choice(controllers), "", ()
        if rounds and rng.random() < aimed:  # aimed at a round: opens shortly before it fired
            aim = rng.choice(rounds)
            target = rng.choice(aim.participants)
            at = aim.at - rng.uniform(0.0, 0.2)
            if aim.last and rng.random() < 0.5:  # at the Report that completed it
                target, at = aim.last, aim.last_at - rng.uniform(0.0, 0.05)
            at = round(max(0.1, at), 3)
            frames = ("fire", "resync") if target == SYSTEM else ("report",) if aim.last else ("sync",)
            code = rng.choice(("", *frames))  # all its frames, or the round's
        room = max(horizon - at, 0.01)
        if aimed == 1.0:  # a burst on the round's frames
            duration, rate = rng.uniform(0.05, min(0.5, room)), rng.uniform(0.5, 1.0)
            code = rng.choice((code, frames[0])) if frames else code
        elif rng.random() < 0.5:  # a burst
            duration, rate = rng.uniform(0.01, min(0.5, room)), rng.uniform(0.3, 1.0)
        else:  # a steady rate to the end of the fault phase
            duration, rate = room, rng.uniform(0.005, 0.05)
        amount = 0.0
        if kind == "delay":  # past heartbeats too (the node's next ones overtake it)
            amount = round(rng.uniform(0.001 if aimed < 1 else 0.05, 0.3), 4)
        elif kind == "duplicate" and rng.random() < 0.5:
            amount = round(rng.uniform(0.005, 0.3), 4)  # the copy late (a slow gateway's)
        return Fault(kind, target, at, round(duration, 3), round(rate, 4), amount, code)
    room = max(horizon - at, 0.01)
    if kind == "babble":
        return Fault(kind, machine.name, at, round(rng.uniform(0.05, min(2.0, room)), 3),
                     amount=round(rng.uniform(0.001, 0.01), 4))
    target = rng.choice(controllers if kind != "silent" or len(controllers) == 1
                        else tuple(c for c in controllers if c != SYSTEM) or controllers)
    if kind == "slow":
        return Fault(kind, target, at, round(rng.uniform(0.05, min(1.5, room)), 3),
                     amount=round(rng.choice((rng.uniform(0.001, 0.05), rng.uniform(0.2, 1.0))), 4))
    return Fault(kind, target, at, round(rng.uniform(0.02, min(2.0, room)), 3))


def _cut(fault: Fault, low: float, high: float) -> Fault:
    """The fault in the part `low`..`high` of its window only."""
    at = round(fault.at + fault.duration * low, 4)
    return replace(fault, at=at, duration=round(fault.duration * (high - low), 4))


def _ordinal(n: int) -> str:
    return {1: "1st", 2: "2nd", 3: "3rd"}.get(n, f"{n}th")
