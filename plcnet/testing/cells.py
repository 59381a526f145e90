"""Valid cell files nobody wrote by hand, deterministic from a seed, for tests of "if `plcnet
check` passes, the cell runs".

`generate_cell(seed)` draws a cell with `random.Random(seed)`: 1-4 robots, 0-4 machining centers
in series between an entry conveyor (`carry_in`) and an exit conveyor (`carry_out`); each hop
between two stations a `transfer` (one robot) or a mid-air `handover` (two robots at a pair of
positions that meet); each machining center one or two `process` operations in a row (different
programs 0-255); random names (DBC identifiers), node ids, scan cycles, heartbeat, timings,
`free`/`busy` resource places, arbitration rules for shared machines and frame faults on some
devices. Every robot takes part in some operation, homes are robot positions, every workplace has
an approach position and every conveyor and machining center owns exactly one workplace, so the
file passes `plcnet.cell.load_cell`; whether the design accepts it is what a test finds out.

`GeneratedCell.text` is the YAML, `GeneratedCell.shape` what was chosen (for messages and the
benchmark), `write_cell` puts it in a folder as `cell.yaml` with `library:` pointing at the
repository's `cells/library`. From the command line::

    python -m plcnet.testing.cells SEED -o DIR [--robots 1-2] [--machining-centers 0-2]
"""

from __future__ import annotations

import argparse
import random
import sys
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import yaml

from plcnet.cell import SYSTEM
from plcnet.cell.shipped import shipped_folder
from plcnet.fieldbus.names import SYSTEM_NODE

RULES = ("order", "priority", "rotation")
_UPPER = "ABCDEFGHJKLMNPQRSTUVWXYZ"
_WORDS = {
    "robot": ("Arm", "Robot", "Rob", "Kuka", "Fanuc", "Picker", "Handler", "Scara"),
    "machining_center": ("Mill", "Lathe", "Mc", "Drill", "Cnc", "Grinder", "Bore", "Hurco"),
    "conveyor": ("Belt", "Cv", "Feed", "Conv", "Track", "Chute", "Roller", "Band"),
    "position": ("P", "S", "Pos", "Wait", "Front", "Park", "Home", "Hand"),
    "workplace": ("W", "Wp", "Slot", "Vice", "Nest", "Table", "Pallet", "Fix"),
    "operation": ("op", "step", "move", "load", "unload", "feed", "pass", "hand"),
}
_RESERVED = {SYSTEM_NODE, SYSTEM, "in", "out", "entry", "exit", "raw", "done", "none"}
FAULT_P_MAX = 0.03
# A machine controller holds the cell when three of its device's Status frames in a row are lost
# (`DEVICE_SILENCE_CYCLES`): a generated cell must not lose its device by chance. The frames a
# plan loses or holds back (dropped, corrupted, delayed: a late one widens the gap before it) stay
# under LOSS_MAX combined, so three in a row (LOSS_MAX³ ≈ 1e-7 per frame) come once in some ten
# thousand runs of a few thousand Status frames; duplicates lose nothing and keep FAULT_P_MAX.
LOSS_MAX = 0.005
LOSS_WEIGHTS = {"drop": 1, "corrupt": 1, "delay": 1}
# Seconds per command, drawn per machine (short enough that 5 workpieces take a minute or two of
# simulated time through four machining centers).
TIMINGS = {
    "conveyor": {"carry_s": (0.2, 1.0)},
    "robot": {"move_s": (0.1, 0.5), "approach_s": (0.05, 0.3), "retreat_s": (0.05, 0.3),
              "grip_s": (0.05, 0.2), "release_s": (0.05, 0.2)},
    "machining_center": {"clamp_s": (0.05, 0.3), "unclamp_s": (0.05, 0.3), "process_s": (0.2, 2.0)},
}
ENDS = (("in", "out"), ("entry", "exit"), ("raw", "done"))


def default_library_dir() -> Path:
    """The shipped `cells/library`, as `default_dbc_dir` finds `dbc/`: generated cells use the
    shipped subtask nets wherever they are written."""
    return shipped_folder("cells/library")


@dataclass(frozen=True)
class Hop:
    """One move of the workpiece between two stations: a transfer by one robot, or a handover
    from `robots[0]` (the giver) to `robots[1]` (the taker)."""

    subtask: str  # "transfer" or "handover"
    robots: tuple[str, ...]
    source: str  # the stations' owners
    target: str

    def describe(self) -> str:
        who = "->".join(self.robots)
        return f"{self.subtask} {who} ({self.source}->{self.target})"


@dataclass(frozen=True)
class CellShape:
    """What the generator chose, in a few words: enough to tell cells apart in a report."""

    seed: int
    name: str
    robots: tuple[str, ...]
    machining_centers: tuple[str, ...]
    conveyors: tuple[str, str]  # entry, exit
    hops: tuple[Hop, ...]
    programs: tuple[tuple[int, ...], ...]  # per machining center, its process operations' programs
    busy: tuple[str, ...] = ()
    arbitration: tuple[tuple[str, str], ...] = ()  # (machine, rule)
    faulty: tuple[str, ...] = ()
    operations: int = 0

    @property
    def machines(self) -> int:
        return len(self.robots) + len(self.machining_centers) + 2

    @property
    def handovers(self) -> int:
        return sum(1 for hop in self.hops if hop.subtask == "handover")

    def summary(self) -> str:
        mcs = ", ".join(f"{mc} x{len(p)}" for mc, p in zip(self.machining_centers, self.programs,
                                                           strict=True))
        parts = [
            f"seed {self.seed}: {len(self.robots)} robot(s), {len(self.machining_centers)} MC(s)"
            + (f" ({mcs})" if mcs else ""),
            "hops " + "; ".join(h.describe() for h in self.hops),
        ]
        if self.busy:
            parts.append("busy " + ",".join(self.busy))
        if self.arbitration:
            parts.append("arbitration " + ",".join(f"{m}:{r}" for m, r in self.arbitration))
        if self.faulty:
            parts.append("faults " + ",".join(self.faulty))
        return "; ".join(parts)


@dataclass(frozen=True)
class GeneratedCell:
    seed: int
    text: str
    shape: CellShape
    data: dict[str, Any] = field(compare=False, repr=False, default_factory=dict)


@dataclass(frozen=True)
class Limits:
    """How big a generated cell may be (inclusive ranges)."""

    robots: tuple[int, int] = (1, 4)
    machining_centers: tuple[int, int] = (0, 4)
    faults: bool = True
    busy: float = 0.3  # the chance of a machine's resource place meaning "busy" (the paper's robot)

    @staticmethod
    def small() -> Limits:
        """Cells whose state spaces stay small: what a test suite can afford for many seeds."""
        return Limits(robots=(1, 2), machining_centers=(0, 2))

    def but(self, **changes: object) -> Limits:
        return replace(self, **changes)  # type: ignore[arg-type]


class _Names:
    """Fresh names in the cell's one namespace (machines, positions, workplaces, operations)."""

    def __init__(self, rng: random.Random) -> None:
        self.rng = rng
        self.taken: set[str] = set(_RESERVED)

    def fresh(self, what: str) -> str:
        rng = self.rng
        for _ in range(1000):
            style = rng.randrange(4)
            word = rng.choice(_WORDS[what])
            if style == 0:
                name = "".join(rng.choice(_UPPER) for _ in range(rng.randint(1, 3))) + str(rng.randint(1, 99))
            elif style == 1:
                name = f"{word}{rng.randint(1, 99)}"
            elif style == 2:
                name = f"{word}_{rng.randint(1, 99)}"
            else:
                name = word.upper() + str(rng.randint(1, 9))
            if what == "operation":
                name = name.lower()
            if name not in self.taken and name.lower() not in {t.lower() for t in _RESERVED}:
                self.taken.add(name)
                return name
        raise RuntimeError("no fresh name left")  # pragma: no cover: 1000 draws never all clash


def _range(rng: random.Random, bounds: tuple[int, int]) -> int:
    return rng.randint(bounds[0], bounds[1])


def _seconds(rng: random.Random, low: float, high: float) -> float:
    return round(rng.uniform(low, high), 2)


def _hops(rng: random.Random, robots: list[str], stations: list[str]) -> list[Hop]:
    """A transfer or handover per hop, every robot in at least one of them."""
    count = len(stations) - 1
    while True:
        kinds = [
            "handover" if len(robots) >= 2 and rng.random() < 0.35 else "transfer" for _ in range(count)
        ]
        slots = sum(2 if kind == "handover" else 1 for kind in kinds)
        if slots >= len(robots):
            break
    while True:
        pool = list(robots)
        rng.shuffle(pool)
        crews: list[list[str]] = []
        for kind in kinds:
            size = 2 if kind == "handover" else 1
            crew: list[str] = []
            while len(crew) < size:
                choice = pool.pop() if pool else rng.choice(robots)
                if choice not in crew:  # a robot drawn twice for one crew: the check below retries
                    crew.append(choice)
            crews.append(crew)
        used = {r for crew in crews for r in crew}
        if used == set(robots) and all(len(set(c)) == len(c) for c in crews):
            break
    return [Hop(kind, tuple(crew), stations[i], stations[i + 1])
            for i, (kind, crew) in enumerate(zip(kinds, crews, strict=True))]


def _faults(rng: random.Random) -> dict[str, Any]:
    drawn = {key: rng.uniform(0.001, FAULT_P_MAX)
             for key in rng.sample(("drop", "corrupt", "duplicate", "delay"), rng.randint(1, 4))}
    lost = sum(p * LOSS_WEIGHTS.get(key, 0) for key, p in drawn.items())
    scale = min(1.0, LOSS_MAX / lost) if lost else 1.0
    faults: dict[str, Any] = {}
    for key, p in drawn.items():
        p = round(p * scale if key in LOSS_WEIGHTS else p, 4) or 0.0001
        faults[key] = {"p": p, "s": round(rng.uniform(0.002, 0.02), 3)} if key == "delay" else p
    return faults


def generate_cell(
    seed: int, limits: Limits | None = None, library: str | Path | None = None
) -> GeneratedCell:
    """A valid cell file drawn from `random.Random(seed)`; the same seed gives the same text."""
    limits = limits or Limits()
    rng = random.Random(seed)
    names = _Names(rng)
    n_robots = _range(rng, limits.robots)
    n_mcs = _range(rng, limits.machining_centers)
    n_robots = min(n_robots, 2 * (n_mcs + 1))  # each hop takes at most two robots
    entry, exit_ = rng.choice(ENDS)
    cv_in, cv_out = names.fresh("conveyor"), names.fresh("conveyor")
    mcs = [names.fresh("machining_center") for _ in range(n_mcs)]
    robots = [names.fresh("robot") for _ in range(n_robots)]
    stations = [cv_in, *mcs, cv_out]
    hops = _hops(rng, robots, stations)

    # Workplaces (one per station) and their approach positions; positions for homes, handovers.
    workplace = {station: names.fresh("workplace") for station in stations}
    approach = {station: names.fresh("position") for station in stations}
    positions: dict[str, Any] = {}
    for station in stations:
        positions[approach[station]] = f"in front of {workplace[station]}"
    meeting: list[tuple[str, str]] = []
    for hop in hops:
        if hop.subtask == "handover":
            giver_at, taker_at = names.fresh("position"), names.fresh("position")
            meeting.append((giver_at, taker_at))
            positions[giver_at] = f"{hop.robots[0]} holds the part out"
            positions[taker_at] = {"label": f"{hop.robots[1]} takes it", "meets": giver_at}
    homes: dict[str, str] = {}
    for robot in robots:
        if rng.random() < 0.5:
            home = names.fresh("position")
            positions[home] = f"home of {robot}"
        else:
            home = rng.choice([approach[s] for s in stations])
        homes[robot] = home
    # The file lists positions in a random order (a taker's position may come before its giver's).
    position_items = list(positions.items())
    rng.shuffle(position_items)

    # Operations in task order.
    operations: list[dict[str, Any]] = []
    uses: dict[str, list[str]] = {m: [] for m in [*stations, *robots]}

    def add(op: dict[str, Any]) -> None:
        operations.append(op)
        for machine in op["machines"]:
            uses[machine].append(op["name"])

    add({"name": names.fresh("operation"), "subtask": "carry_in", "from": entry,
         "to": workplace[cv_in], "machines": [cv_in]})
    programs: list[tuple[int, ...]] = []
    for index, hop in enumerate(hops):
        machines = [hop.source, *hop.robots, hop.target]
        op: dict[str, Any] = {"name": names.fresh("operation"), "subtask": hop.subtask,
                              "from": workplace[hop.source], "to": workplace[hop.target]}
        if hop.subtask == "handover":
            giver_at, taker_at = meeting.pop(0)
            explicit = rng.random() < 0.6
            if explicit:
                rng.shuffle(machines)
                op["roles"] = {"giver": hop.robots[0], "taker": hop.robots[1]}
            else:  # the first robot listed gives: keep the giver ahead of the taker
                others = [hop.source, hop.target]
                rng.shuffle(others)
                machines = [others[0], hop.robots[0], others[1], hop.robots[1]] if rng.random() < 0.5 \
                    else [hop.robots[0], hop.robots[1], *others]
            op["params"] = {"giver_at": giver_at, "taker_at": taker_at}
        else:
            rng.shuffle(machines)
        op["machines"] = machines
        add(op)
        if index < len(mcs):
            mc = mcs[index]
            count = 1 if rng.random() < 0.6 else 2
            chosen = rng.sample(range(256), count)
            programs.append(tuple(chosen))
            for program in chosen:
                process: dict[str, Any] = {"name": names.fresh("operation"), "subtask": "process",
                                           "at": workplace[mc], "machines": [mc]}
                if program or rng.random() < 0.5:
                    process["params"] = {"program": program}
                add(process)
    add({"name": names.fresh("operation"), "subtask": "carry_out", "from": workplace[cv_out],
         "to": exit_, "machines": [cv_out]})

    # Machines, in a random order in the file.
    kinds = {cv_in: "conveyor", cv_out: "conveyor", **dict.fromkeys(mcs, "machining_center"),
             **dict.fromkeys(robots, "robot")}
    ordered = list(kinds)
    rng.shuffle(ordered)
    node_ids = rng.sample(range(1, 128), len(ordered) + 1)
    heartbeat_ms = rng.randint(50, 200)
    system: dict[str, Any] = {"node": node_ids[0], "scan_ms": rng.randint(1, 20),
                              "heartbeat_ms": heartbeat_ms}
    machines: dict[str, Any] = {}
    busy: list[str] = []
    faulty: list[str] = []
    for node_id, name in zip(node_ids[1:], ordered, strict=True):
        kind = kinds[name]
        entry_: dict[str, Any] = {"kind": kind, "node": node_id}
        if rng.random() < 0.8:
            entry_["scan_ms"] = rng.randint(1, 20)
        if kind == "robot":
            entry_["home"] = homes[name]
        if rng.random() < limits.busy:
            entry_["resource"] = "busy"
            busy.append(name)
        elif rng.random() < 0.2:
            entry_["resource"] = "free"
        if rng.random() < 0.9:
            entry_["timings"] = {key: _seconds(rng, *bounds) for key, bounds in TIMINGS[kind].items()}
        if limits.faults and rng.random() < 0.3:
            entry_["faults"] = _faults(rng)
            faulty.append(name)
        machines[name] = entry_

    # Arbitration: every machine with two or more runs sometimes, and now and then one with one.
    arbitration: dict[str, Any] = {}
    for machine in ordered:
        ops = uses[machine]
        shared = kinds[machine] == "robot" and len(ops) >= 2
        if (shared and rng.random() < 0.8) or (not shared and len(ops) >= 2 and rng.random() < 0.1):
            listed = list(ops)
            rng.shuffle(listed)
            rule: dict[str, Any] = {"rule": rng.choice(RULES)}
            if rng.random() < 0.85:
                rule["operations"] = listed
            arbitration[machine] = rule

    name = f"gen{seed}"
    data: dict[str, Any] = {
        "name": name,
        "label": f"generated from seed {seed}",
        "seed": rng.randint(0, 9999),
        "system": system,
        "library": str(library) if library is not None else str(default_library_dir()),
        "machines": machines,
        "positions": dict(position_items),
        "workplaces": {
            workplace[s]: {"machine": s, "approach": approach[s]} for s in stations
        },
        "task": {"entry": entry, "exit": exit_, "operations": operations},
    }
    if arbitration:
        data["arbitration"] = arbitration
    shape = CellShape(
        seed=seed,
        name=name,
        robots=tuple(robots),
        machining_centers=tuple(mcs),
        conveyors=(cv_in, cv_out),
        hops=tuple(hops),
        programs=tuple(programs),
        busy=tuple(busy),
        arbitration=tuple((m, r["rule"]) for m, r in arbitration.items()),
        faulty=tuple(faulty),
        operations=len(operations),
    )
    header = f"# Generated by plcnet.testing.cells from seed {seed}: {shape.summary()}\n"
    text = header + yaml.safe_dump(data, sort_keys=False, default_flow_style=None, width=100)
    return GeneratedCell(seed, text, shape, data)


def write_cell(cell: GeneratedCell, folder: str | Path, name: str = "cell.yaml") -> Path:
    """Write the cell's YAML into `folder` (made if need be); the path of the file."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / name
    path.write_text(cell.text, encoding="utf-8")
    return path


def _bounds(text: str) -> tuple[int, int]:
    low, _, high = text.partition("-")
    return int(low), int(high or low)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m plcnet.testing.cells",
        description="Write the cell generated from SEED to DIR/cell.yaml and print what it holds.",
    )
    parser.add_argument("seed", type=int)
    parser.add_argument("-o", "--output", default=".", metavar="DIR")
    parser.add_argument("--robots", default=None, metavar="LOW-HIGH", help="default 1-4")
    parser.add_argument("--machining-centers", default=None, metavar="LOW-HIGH", help="default 0-4")
    parser.add_argument("--small", action="store_true", help="the test suite's limits (1-2 robots, 0-2 MCs)")
    parser.add_argument("--no-faults", action="store_true", help="no frame faults on the devices")
    args = parser.parse_args(argv)
    limits = Limits.small() if args.small else Limits()
    if args.robots:
        limits = limits.but(robots=_bounds(args.robots))
    if args.machining_centers:
        limits = limits.but(machining_centers=_bounds(args.machining_centers))
    if args.no_faults:
        limits = limits.but(faults=False)
    cell = generate_cell(args.seed, limits)
    path = write_cell(cell, args.output)
    print(f"{path}: {cell.shape.summary()}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
