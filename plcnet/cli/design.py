"""`plcnet design CELL [-o DIR] [--json]`: refine a cell file into its nets (paper §3–§4) and
write every level: task.yaml, conceptual.yaml, detailed.yaml, local/<NAME>.yaml and the
coordinator table coordinator.yaml. Exit 0 done, 1 a refinement step broke safeness or liveness,
2 bad input.

Also the cell-file branches of `plcnet check` and `plcnet graph`.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from plcnet.design import Design, LevelCheck, RefinementError, check_design
from plcnet.design.output import design_summary, level_picture, write_design
from plcnet.errors import InputError
from plcnet.net.model import Net
from plcnet.rulebook import load


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "design",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("cell", help="cell file (YAML with 'machines:')")
    parser.add_argument("-o", "--output", metavar="DIR",
                        help="folder to write the nets into (default: design/<cell name>)")
    parser.add_argument("--library", metavar="DIR",
                        help="library of subtask nets (default: the cell's 'library', else a "
                             "library/ beside it, else the shipped one)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.set_defaults(run=run)


def design_of(path: str | Path, library: str | None = None) -> Design:
    """Load through the rule book and refine; a broken refinement step is the caller's (exit 1)."""
    return load(path, library).design


def run(args: argparse.Namespace) -> int:
    try:
        design = design_of(args.cell, args.library)
    except RefinementError as exc:
        print(f"plcnet design: {args.cell}: {exc}", file=sys.stderr)
        return 1
    directory = Path(args.output) if args.output else Path("design") / design.cell.name
    written = write_design(design, directory)
    if args.json:
        print(json.dumps({**design_summary(design), "files": [str(p) for p in written]}))
        return 0
    print(f"{args.cell}: cell {design.cell.name}, {len(design.steps)} refinement steps, "
          f"detailed net {len(design.detailed.places)} places / {len(design.detailed.transitions)} "
          f"transitions, {len(design.local)} local nets")
    for step in design.steps:
        print(f"  {step.name}: {step.check.report.states} states, safe and live")
    for g in design.globals:
        print(f"  {g.gid}: {', '.join(g.participants)}  ({g.via}; {g.label})")
    print(f"wrote {len(written)} files to {directory}")
    return 0


def check_cell(path: str | Path, as_json: bool) -> int:
    """`plcnet check CELL`: refine and analyse every level; exit 0 when every level passes."""
    try:
        design = design_of(path)
    except RefinementError as exc:
        if as_json:
            print(json.dumps({"file": str(path), "passed": False, "error": str(exc)}))
        else:
            print(f"{path}: {exc}\nresult: FAIL")
        return 1
    checks = check_design(design)
    passed = all(c.passed for c in checks)
    if as_json:
        print(json.dumps(_check_json(path, design, checks, passed)))
    else:
        print(f"{path}: cell {design.cell.name}, {len(design.steps)} refinement steps")
        for step in design.steps:
            print(f"  {step.name}: {step.check.report.states} states, safe and live")
        for c in checks:
            r = c.report
            flags = ", ".join(f"{name} {'yes' if value else 'NO'}" for name, value in (
                ("safe", r.safe), ("live", r.live), ("deadlock-free", r.deadlocks == 0),
                ("reversible", r.reversible), ("resources conserved", all(x.holds for x in c.conservation))))
            problem = c.problem()
            print(f"  {c.level}: {r.places} places, {r.transitions} transitions, {r.states} states: "
                  f"{flags}{' - ' + problem if problem else ''}")
            if c.contacts:
                print(f"    contacts on guard places: {_contacts(c)}")
        print("result: " + ("PASS" if passed else "FAIL"))
    return 0 if passed else 1


def _contacts(check: LevelCheck) -> str:
    """`9 (R busy) - blocked by design (2 contacts, the first after 1 2 3, firing 6)`, per place."""
    return "; ".join(
        f"{c.place} ({check.guard_label(c.place)}) - blocked by design ({c.count} "
        f"contact{'s' if c.count != 1 else ''}, the first after {' '.join(c.path) or 'the start'}, "
        f"firing {c.transition})"
        for c in check.contacts
    )


def _check_json(path: str | Path, design: Design, checks: tuple[LevelCheck, ...], passed: bool) -> dict:
    detailed = next(c for c in checks if c.level == "detailed").report
    return {
        "file": str(path),
        "cell": design.cell.name,
        "places": detailed.places,
        "transitions": detailed.transitions,
        "states": detailed.states,
        "edges": detailed.edges,
        "safe": all(c.report.safe for c in checks),
        "deadlocks": sum(c.report.deadlocks for c in checks),
        "live": all(c.report.live for c in checks),
        "reversible": all(c.report.reversible for c in checks),
        "conservative": all(x.holds for c in checks for x in c.conservation),
        "passed": passed,
        "levels": [c.to_json() for c in checks],
        "global_transitions": {g.gid: list(g.participants) for g in design.globals},
        "via": {g.gid: g.via for g in design.globals},
    }


def cell_picture(path: str | Path, level: str | None) -> tuple[Net, dict[str, str]]:
    """`plcnet graph CELL --level ...`: the net of the level with its global transitions tagged."""
    try:
        design = design_of(path)
    except RefinementError as exc:
        raise InputError(str(exc), str(path)) from None
    return level_picture(design, level or "conceptual")
