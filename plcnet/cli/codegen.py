"""`plcnet codegen CELL -o DIR [--node NAME ...] [--lang c|st]`: the cell's controllers as sources.

C (the default): C11 sources for every controller of the cell's plan (each machine's local net
controller and the system controller with its coordinator), the frame codec cantools generates
from the cell's DBC, and a Makefile building one program per controller (`make -C DIR`). Each
program runs `--lockstep` (stepped over stdin/stdout, so `plcnet replay FILE --verify --external
NODE=DIR/NODE` checks it against a recording) or on SocketCAN (`DIR/NODE --channel vcan0`).

`--lang st`: IEC 61131-3 Structured Text, one function block per controller.
"""

from __future__ import annotations

import argparse
import importlib

from plcnet.errors import InputError
from plcnet.rulebook import load


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "codegen", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("cell", help="cell file (.yaml)")
    parser.add_argument("-o", "--output", required=True, metavar="DIR", help="folder to write into")
    parser.add_argument("--node", action="append", default=None, metavar="NAME",
                        help="only this controller (system or a machine); repeatable")
    parser.add_argument("--lang", choices=("c", "st"), default="c", help="c (default) or st")
    parser.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from plcnet.runtime.plan import plan_for_design

    loaded = load(args.cell)  # through the rule book, as run reads it
    plan = plan_for_design(loaded.design)
    for name in args.node or ():
        if name not in plan.names:
            raise InputError(f"no controller {name!r} (its controllers: {', '.join(plan.names)})", args.cell)
    if args.lang == "st":
        try:
            module = importlib.import_module("plcnet.codegen.st")
        except ModuleNotFoundError as exc:
            if exc.name and exc.name.startswith("plcnet.codegen.st"):
                raise InputError("Structured Text generation (--lang st) is not available in this "
                                 "version") from None
            raise
        files = module.write_project(plan, args.output, args.node)
    else:
        from plcnet.codegen.c import write_project

        files = write_project(plan, args.output, args.node, database=loaded.database)
    print(f"wrote {len(files)} files to {args.output}")
    return 0
