"""`plcnet fuzz CELL... [--seeds N | --minutes M] [--faults PROFILE] [--generated] [-o DIR]`:
deterministic simulation testing of a cell's real controllers and emulated machines.

Each run, from one seed, draws a fault schedule (frames lost, repeated, damaged or delayed on
controllers' and devices' sends, bursts and steady rates; a controller silent for a while or
killed and restarted from its retained state; a device command stalling or failing; a babbling
device; a slow scan clock; a controller bus-off), runs the cell on the simulated clock and wire
through the faults, resets it as an operator would until it runs again, and checks from the
plant and the run's log: every global transition fired whole and once, every workpiece out
along its route and none lost or doubled, no interlock broken, a silent or faulted node holding
the cell within 3 heartbeats, the workpieces out after the faults (liveness), and `replay
--verify` of the run's recording (what the faults did to each frame and a restart's state on
record in it).

A failing run prints the command that reproduces it from its seed, writes its recording to DIR
and shrinks its schedule to the fewest faults that still fail, then to the shortest windows
(`--keep` reruns those only).
`--exhaustive` runs, for each global transition, every pattern of up to 2 of its first round's
frames lost or duplicated, and says how many patterns each has.

Profiles (--faults): mixed (default), frames, nodes, devices, protocol, replayable, rounds (frame
faults aimed at coordination rounds: a Report or Fire lost, repeated or held back across one).
Exit 0 when every run passed, 1 when one failed, 2 on bad input.
"""

from __future__ import annotations

import argparse
import itertools
import time
from pathlib import Path
from typing import TYPE_CHECKING

from plcnet.errors import InputError
from plcnet.fuzz.schedule import DEFAULT_PROFILE, PROFILES, Cut, parse_keep
from plcnet.runtime.wording import plural

if TYPE_CHECKING:
    from plcnet.fuzz.campaign import Campaign

DEFAULT_SEEDS = 100


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("fuzz", description=__doc__,
                                   formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("cells", nargs="*", metavar="CELL", help="cell files (.yaml)")
    budget = parser.add_mutually_exclusive_group()
    budget.add_argument("--seeds", type=int, default=None, metavar="N",
                        help=f"run seeds 0..N-1 (default {DEFAULT_SEEDS})")
    budget.add_argument("--minutes", type=float, default=None, metavar="M",
                        help="run seeds from 0 on for M minutes of wall time")
    budget.add_argument("--seed", type=int, default=None, metavar="S", help="run seed S only")
    parser.add_argument("--keep", default=None, metavar="I,J",
                        help="with --seed: inject only these faults of its schedule ('none': no fault; "
                        "I@A-B: fault I in the share A..B of its window only)")
    parser.add_argument("--faults", default=DEFAULT_PROFILE, metavar="PROFILE",
                        help=f"which faults to draw: {', '.join(PROFILES)} (default {DEFAULT_PROFILE})")
    parser.add_argument("--generated", action="store_true",
                        help="run on generated cells too (every other seed; all of them without CELL)")
    parser.add_argument("--workpieces", type=int, default=None, metavar="N",
                        help="workpieces each run must bring out (default 3)")
    parser.add_argument("-o", "--output", default=str(Path("logs") / "fuzz"), metavar="DIR",
                        help="where failing runs' recordings (and generated cells) go (default logs/fuzz)")
    parser.add_argument("--no-verify", action="store_true", help="record nothing, verify no replay")
    parser.add_argument("--no-shrink", action="store_true", help="do not shrink a failing schedule")
    parser.add_argument("--exhaustive", action="store_true",
                        help="every pattern of up to 2 lost or duplicated frames of one round, per "
                        "global transition (of each CELL)")
    parser.add_argument("--round", default=None, metavar="GID",
                        help="with --exhaustive: this global transition's patterns only")
    parser.set_defaults(run=run)


def _keep(text: str | None, seed: int | None) -> tuple[list[int], list[Cut]] | None:
    if text is None:
        return None
    if seed is None:
        raise InputError("--keep needs --seed (it names faults of one seed's schedule)")
    try:
        return parse_keep(text.strip())
    except ValueError as exc:
        why = str(exc) if "window" in str(exc) else "expected fault numbers like 0,2 (2@0.5-1: " \
            "the second half of its window) or 'none'"
        raise InputError(f"--keep {text!r}: {why}") from None


def run(args: argparse.Namespace) -> int:
    if args.faults not in PROFILES:
        raise InputError(f"--faults {args.faults!r}: expected one of {', '.join(PROFILES)}")
    if not args.cells and not args.generated:
        raise InputError("name a cell file, or --generated for generated cells")
    if args.seeds is not None and args.seeds < 1:
        raise InputError(f"--seeds {args.seeds}: must be at least 1")
    if args.minutes is not None and not args.minutes > 0:  # nan too
        raise InputError(f"--minutes {args.minutes}: must be more than 0")
    if args.workpieces is not None and args.workpieces < 1:
        raise InputError(f"--workpieces {args.workpieces}: must be at least 1")
    if args.round is not None and not args.exhaustive:
        raise InputError("--round needs --exhaustive")
    keep = _keep(args.keep, args.seed)
    from plcnet.fuzz.campaign import Campaign  # the whole runtime: only when it runs
    from plcnet.fuzz.runner import WORKPIECES

    campaign = Campaign(args.cells, generated=args.generated, profile=args.faults,
                        workpieces=args.workpieces or WORKPIECES, out=args.output,
                        verify=not args.no_verify, shrinking=not args.no_shrink)
    if args.exhaustive:
        return _exhaustive(campaign, args.round)
    if args.seed is not None:
        return _one(campaign, args.seed, keep)
    seeds = range(args.seeds or DEFAULT_SEEDS) if args.minutes is None else itertools.count()
    totals = campaign.run(seeds, args.minutes)
    for line in totals.lines():
        print(line)
    return 1 if totals.failed else 0


def _one(campaign: Campaign, seed: int, kept: tuple[list[int], list[Cut]] | None) -> int:
    target = campaign.target(seed)
    if target is None:
        raise InputError(f"--generated --seed {seed}: the design refuses that generated cell")
    keep, cuts = kept if kept is not None else (None, [])
    try:
        schedule = target.schedule(seed, campaign.profile)
        if keep is not None:
            schedule = schedule.only(keep, cuts)
    except ValueError as exc:
        raise InputError(f"--keep: {exc}") from None
    print(f"{target.cell.name} seed {seed}: {plural(len(schedule.faults), 'fault')}")
    for line in schedule.lines():
        print(f"  fault {line}")
    outcome = campaign.run_seed(seed, keep, cuts)
    assert outcome is not None
    if not outcome.failed:
        checked = " and replay --verify" if outcome.verified else ""
        print(f"passed every invariant{checked}: {outcome.workpieces} workpieces out, "
              f"{plural(outcome.resets, 'reset')}, {outcome.simulated_s:.1f} simulated s")
    for line in campaign.totals.lines()[1:2]:
        print(line)
    return 1 if outcome.failed else 0


def _exhaustive(campaign: Campaign, only: str | None) -> int:
    from plcnet.fuzz.exhaustive import describe, patterns, round_frames, run_pattern

    if not campaign.cells:
        raise InputError("--exhaustive needs a cell file")
    failed = 0
    started = time.perf_counter()
    runs = 0
    for path in campaign.cells:
        target = campaign.target_of(Path(path))
        specs = [s for s in target.plan.globals if only is None or s.gid == only]
        if not specs:
            raise InputError(f"--round {only}: {path} has no such global transition "
                             f"({', '.join(s.gid for s in target.plan.globals)})", str(path))
        for spec in specs:
            found = patterns(round_frames(spec))
            bad = 0
            for index, pattern in enumerate(found):
                result = run_pattern(target, spec, pattern)
                runs += 1
                if result.outcome.failed:
                    bad += 1
                    print(f"FAILED: {target.cell.name} {spec.gid} pattern {index} "
                          f"({describe(pattern)}): {result.outcome.problems[0]}")
            frames = ", ".join(f.describe() for f in round_frames(spec))
            print(f"{target.cell.name} {spec.gid}: {len(found)} patterns of its round ({frames}), "
                  f"{len(found) - bad} passed")
            failed += bad
    wall = time.perf_counter() - started
    print(f"{runs} pattern run(s), {failed} failed, {wall:.1f} s")
    return 1 if failed else 0
