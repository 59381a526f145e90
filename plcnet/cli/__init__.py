"""The `plcnet` command: one module per subcommand, each with `register(subparsers)`.

A subcommand's `run(args)` returns the exit code: 0 success, 1 a check failed, 2 bad input.
`InputError` anywhere becomes one line on stderr and exit 2, never a traceback; a cell whose
design fails a refinement check (`RefinementError`) one line and exit 1.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

from plcnet import __version__
from plcnet.design import RefinementError
from plcnet.errors import InputError

SUBCOMMANDS = ("check", "fire", "tables", "graph", "design", "emulate", "run", "replay", "trace", "dbc")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="plcnet", description="Petri-net PLC for multi-robot cells on CAN."
    )
    parser.add_argument("--version", action="version", version=f"plcnet {__version__}")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in SUBCOMMANDS:
        try:
            module = importlib.import_module(f"plcnet.cli.{name}")
        except ModuleNotFoundError as exc:
            if exc.name != f"plcnet.cli.{name}":
                raise
            continue
        module.register(subparsers)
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
