"""`plcnet check NET_OR_CELL [--json]`: the analysis of a net, or of every level of a cell, before
the cell starts.

A net file (.yaml, .pnml or Table 1 text): exit 0 when the net is safe, live and free of
deadlocks over its complete state space; 1 when a property fails or the state limit cut the
search short (a limit reached is not a pass: the figures are lower bounds, raise `--state-limit`);
2 on bad input. A cell file (YAML with 'machines:') is refined and every level checked; a busy
resource place is a guard there, and its contacts are reported without failing the check
(`--state-limit` and `--no-invariants` apply to net files).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from plcnet.cell import is_cell_file
from plcnet.errors import InputError
from plcnet.net.analysis import DEFAULT_STATE_LIMIT, Report, analyse
from plcnet.net.formats import load_net


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "check",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("net", metavar="NET_OR_CELL",
                        help="net file (.yaml, .pnml or Table 1 text) or cell file (YAML with 'machines:')")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument(
        "--state-limit",
        type=int,
        default=DEFAULT_STATE_LIMIT,
        metavar="N",
        help=f"stop exploring after N markings (default {DEFAULT_STATE_LIMIT})",
    )
    parser.add_argument("--no-invariants", action="store_true", help="skip place and transition invariants")
    parser.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    if args.state_limit < 1:
        raise InputError(f"--state-limit {args.state_limit}: must be at least 1")
    path = Path(args.net)
    if is_cell_file(path):
        from plcnet.cli.design import check_cell  # the design layer, for cell files only

        return check_cell(path, args.json)  # refined into its nets, every level checked
    net = load_net(path)
    report = analyse(net, state_limit=args.state_limit, invariants=not args.no_invariants)
    if args.json:
        data = {"file": str(path), **report.to_json()}
        print(json.dumps(data, indent=None))
    else:
        print(format_report(report, str(path)))
    return 0 if report.passed else 1


def _yes(value: bool | None) -> str:
    return "unknown (incomplete search)" if value is None else ("yes" if value else "NO")


def _path(steps: tuple[str, ...]) -> str:
    return " ".join(steps) if steps else "(initial marking)"


def format_report(report: Report, file: str) -> str:
    """The report as lines a controls engineer reads at a glance."""
    lines = [
        f"{file}: net {report.net} ({report.semantics} semantics), "
        f"{report.places} places, {report.transitions} transitions",
        f"reachability graph: {report.states} states, {report.edges} edges"
        + ("" if report.complete else f" (INCOMPLETE: state limit {report.state_limit})"),
    ]
    if report.unsafe is not None:
        u = report.unsafe
        step = f"firing {u.transition} " if u.transition else ""
        lines.append(f"safe: NO - after {_path(u.path)}, {step}puts a second token in place {u.place}")
    else:
        lines.append(f"safe: {_yes(report.safe)}")
    for c in report.contacts:
        lines.append(f"contacts on guard place {c.place}: {c.count}, blocked by design, the first after "
                     f"{_path(c.path)}, firing {c.transition}")
    if report.semantics == "pt":
        lines.append(f"bound: at most {report.bound} token(s) in a place")
    if report.deadlocks:
        more = "+" if not report.complete else ""
        lines.append(f"deadlocks: {report.deadlocks}{more} - one after {_path(report.deadlock_path or ())}")
    else:
        lines.append("deadlocks: none" if report.complete else "deadlocks: none found so far")
    lines.append(f"live: {_yes(report.live)}")
    lines.append(f"reversible: {_yes(report.reversible)}")
    if report.dead_transitions is not None:
        dead = ", ".join(report.dead_transitions) or "none"
        lines.append(f"dead transitions: {dead}")
    for title, items in (
        ("place invariants", report.place_invariants),
        ("transition invariants", report.transition_invariants),
    ):
        if items is not None:
            lines.append(f"{title} ({len(items)}):")
            lines += [f"  {item.describe()}" for item in items]
    lines += [f"note: {note}" for note in report.notes]
    lines.append("result: " + ("PASS" if report.passed else "FAIL"))
    return "\n".join(lines)
