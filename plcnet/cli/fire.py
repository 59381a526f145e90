"""`plcnet fire NET T1 T2 ...`: play a firing sequence by hand, printed like the paper's Table 2.

Gates are free (every gate allows), so the sequence checks the net's structure alone. A step that
is not enabled stops the run with exit 1 and one line naming the step, the transition and the
marking; an unknown transition name is bad input (exit 2) and is reported before anything fires.
"""

from __future__ import annotations

import argparse
import json
import sys

from plcnet.errors import InputError
from plcnet.net.engine import Engine
from plcnet.net.formats import load_net


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "fire",
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("net", help="net file (.yaml, .pnml or Table 1 text)")
    parser.add_argument("transitions", nargs="+", metavar="T", help="transitions to fire, in order")
    parser.add_argument("--json", action="store_true", help="print a JSON list of the steps")
    parser.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    net = load_net(args.net)
    for step, name in enumerate(args.transitions, start=1):
        if name not in net.transition_index:
            raise InputError(f"unknown transition {name!r}", args.net, f"step {step}")
    engine = Engine(net, gates_free=True)
    steps: list[dict[str, object]] = []
    width = max(len(name) for name in (*args.transitions, "fired"))
    if not args.json:
        print(f"{'time':>4}  {'fired':<{width}}  places with token")
        print(f"{0:>4}  {'-':<{width}}  {_places(engine, engine.marking)}")
    failure = None
    for step, name in enumerate(args.transitions, start=1):
        if not engine.is_fireable(name):
            reasons = "; ".join(engine.why_not(name))
            failure = (
                f"plcnet fire: {args.net}: step {step}: transition {name} is not enabled in "
                f"marking {engine.format_marking()}: {reasons}"
            )
            break
        firing = engine.fire(name)
        places = engine.places_in_order(firing.marking)
        steps.append({"fired": name, "marking": places})
        if not args.json:
            print(f"{step:>4}  {name:<{width}}  {','.join(places)}")
    if args.json:
        print(json.dumps(steps))
    if failure:
        print(failure, file=sys.stderr)
        return 1
    return 0


def _places(engine: Engine, marking: frozenset[str]) -> str:
    return ",".join(engine.places_in_order(marking)) or "(none)"
