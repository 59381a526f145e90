"""The `plcnet` command: one module per subcommand, each with `register(subparsers)`.

A subcommand's `run(args)` returns the exit code: 0 success, 1 a check failed, 2 bad input.
`InputError` anywhere becomes one line on stderr and exit 2, never a traceback; a cell whose
design fails a refinement check (`RefinementError`) one line and exit 1. Anything else is a bug in
plcnet: one "internal error" line and exit 3, the traceback with `plcnet --debug` (or
PLCNET_DEBUG=1).
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
import traceback
from collections.abc import Sequence

from plcnet import __version__
from plcnet.design import RefinementError
from plcnet.errors import InputError

SUBCOMMANDS = ("check", "fire", "tables", "graph", "design", "emulate", "run", "replay", "trace", "dbc",
               "home")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="plcnet", description="Petri-net PLC for multi-robot cells on CAN."
    )
    parser.add_argument("--version", action="version", version=f"plcnet {__version__}")
    parser.add_argument("--debug", action="store_true",
                        help="on an internal error (a bug, exit 3), print its traceback")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in SUBCOMMANDS:
        importlib.import_module(f"plcnet.cli.{name}").register(subparsers)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "run", None):
        parser.print_help(sys.stderr)
        return 2
    try:
        return int(args.run(args))
    except InputError as exc:
        print(f"plcnet {args.command}: {exc}", file=sys.stderr)
        return 2
    except RefinementError as exc:  # the cell is well formed, but its design fails a check
        where = f"{args.cell}: " if getattr(args, "cell", None) else ""
        print(f"plcnet {args.command}: {where}{exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:
        return 0
    except Exception as exc:  # a bug in plcnet, not the user's mistake
        print(f"plcnet {args.command}: internal error: {type(exc).__name__}: {exc} "
              "(a bug in plcnet; plcnet --debug shows where)", file=sys.stderr)
        if args.debug or os.environ.get("PLCNET_DEBUG"):
            traceback.print_exc(file=sys.stderr)
        return 3
