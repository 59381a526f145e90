"""The `plcnet` command: one module per subcommand, each with `register(subparsers)`.

A subcommand's `run(args)` returns the exit code: 0 success, 1 a check failed, 2 bad input.
`InputError` anywhere becomes one line on stderr and exit 2, never a traceback; a cell whose
design fails a refinement check (`DesignCheckFailed`) one line and exit 1. Anything else is a bug in
plcnet: one "internal error" line and exit 3, the traceback with `plcnet --debug` (or
PLCNET_DEBUG=1).

Only the subcommand that runs is imported (with what it needs: python-can for a bus, the design
layer for a cell), so a small tool's start stays small: `plcnet check NET` loads no bus, `plcnet
--help` no subcommand at all. `SUBCOMMANDS` is the one place a subcommand's one-line help is written.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import os
import signal
import sys
import threading
import traceback
from collections.abc import Sequence
from typing import Any, NoReturn

from plcnet.errors import DesignCheckFailed, InputError

SUBCOMMANDS: dict[str, str] = {  # name -> the line `plcnet --help` shows for it
    "check": "analyse a net or every level of a cell: safeness, deadlocks, liveness, reversibility",
    "fire": "fire a transition sequence from the initial marking (gates free)",
    "tables": "print a net in Table 1 notation",
    "graph": "draw a net as SVG or Graphviz DOT",
    "design": "refine a cell file into task, conceptual, detailed and local nets and the G-table",
    "emulate": "run the cell's emulated machines on a bus",
    "run": "run a cell on a CAN bus",
    "replay": "verify a recording by re-execution, or play its frames onto a bus",
    "trace": "summarise a recording, print its firings or export its frames",
    "dbc": "generate the DBC file of a cell's bus",
    "home": "bring every machine of a cell to rest (with its controllers stopped)",
    "codegen": "generate C or Structured Text controllers from a cell's nets",
    "fuzz": "run a cell under thousands of seeded fault schedules and check its invariants",
    "keys": "make a key file for a cell's authenticated frames",
}


class _Version(argparse.Action):
    """`--version`, reading the installed version only when asked (importlib.metadata is slow)."""

    def __init__(self, option_strings: list[str], dest: str = argparse.SUPPRESS, **kwargs: Any) -> None:
        super().__init__(option_strings, dest, nargs=0, help="show the version and exit", **kwargs)

    def __call__(self, parser: argparse.ArgumentParser, *_: Any) -> None:
        from plcnet import __version__

        print(f"plcnet {__version__}")
        parser.exit()


class _OneLineParser(argparse.ArgumentParser):
    """A bad command line is one line and exit 2, as every other bad input (argparse prints the
    usage first, two lines or more); `--help` still prints the usage."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: {message} (see {self.prog} --help)\n")


class _HelpedSubparsers:
    """The subparsers action as a subcommand's `register` sees it: its parser gets its help line
    from `SUBCOMMANDS`."""

    def __init__(self, subparsers: argparse._SubParsersAction) -> None:
        self._subparsers = subparsers

    def add_parser(self, name: str, **kwargs: Any) -> argparse.ArgumentParser:
        return self._subparsers.add_parser(name, help=SUBCOMMANDS[name], **kwargs)


def chosen_subcommand(argv: Sequence[str]) -> str | None:
    """The subcommand named on the command line: its first word that is not an option."""
    for word in argv:
        if not word.startswith("-"):
            return word if word in SUBCOMMANDS else None
    return None


def build_parser(argv: Sequence[str] | None = None) -> argparse.ArgumentParser:
    """The command's parser, with the full parser of the subcommand `argv` names (every one's when
    `argv` is None) and a one-line entry for each of the others."""
    parser = _OneLineParser(
        prog="plcnet", description="Petri-net PLC for multi-robot cells on CAN."
    )
    parser.add_argument("--version", action=_Version)
    parser.add_argument("--debug", action="store_true",
                        help="on an internal error (a bug, exit 3), print its traceback")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND")
    wanted = chosen_subcommand(argv) if argv is not None else None
    for name, help_line in SUBCOMMANDS.items():
        if argv is None or name == wanted:
            importlib.import_module(f"plcnet.cli.{name}").register(_HelpedSubparsers(subparsers))
        else:
            subparsers.add_parser(name, help=help_line)
    return parser


class _Stopped(BaseException):
    """SIGTERM or SIGINT before a command took it over (a daemon's own handler stops it cleanly)."""

    def __init__(self, signum: int) -> None:
        super().__init__(signum)
        self.signum = signum


def _on_stop_signal(signum: int, _frame: object) -> None:
    # The first one stops the command; one more while it unwinds changes nothing (no traceback).
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    raise _Stopped(signum)


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    command = chosen_subcommand(argv) or "plcnet"
    # Until `run` and `emulate` install their own handlers (a second or so of imports and loading),
    # SIGTERM or Ctrl-C must stop the command with one line, not kill it silently or print the
    # traceback of an import; an ignored signal (a background job's SIGINT) stays ignored.
    main_thread = threading.current_thread() is threading.main_thread()
    previous = {s: signal.getsignal(s) for s in (signal.SIGTERM, signal.SIGINT)} if main_thread else {}
    ours = [s for s, handler in previous.items()
            if handler is signal.SIG_DFL or handler is signal.default_int_handler]
    for stopping in ours:
        signal.signal(stopping, _on_stop_signal)
    try:
        return _main(argv)
    except (_Stopped, KeyboardInterrupt) as exc:
        signum = exc.signum if isinstance(exc, _Stopped) else signal.SIGINT
        print(f"plcnet {command}: stopped by {signal.Signals(signum).name}", file=sys.stderr)
        return 128 + signum
    finally:
        for stopping, handler in previous.items():
            signal.signal(stopping, handler)


def console() -> None:
    """The `plcnet` program: `main`, then its exit code, its output out before a late signal can
    cut it off (a second SIGTERM just after a daemon's summary must not turn exit 0 into a kill)."""
    code = main()
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        signal.signal(signal.SIGINT, signal.SIG_IGN)
    with contextlib.suppress(Exception):
        sys.stdout.flush()
        sys.stderr.flush()
    sys.exit(code)


def _main(argv: list[str]) -> int:
    parser = build_parser(argv)
    args = parser.parse_args(argv)
    if not getattr(args, "run", None):
        parser.print_help(sys.stderr)
        return 2
    try:
        return int(args.run(args))
    except InputError as exc:
        print(f"plcnet {args.command}: {exc}", file=sys.stderr)
        return 2
    except DesignCheckFailed as exc:  # the cell is well formed, but its design fails a check
        where = f"{args.cell}: " if getattr(args, "cell", None) else ""
        print(f"plcnet {args.command}: {where}{exc}", file=sys.stderr)
        return 1
    except BrokenPipeError:
        return 0
    except Exception as exc:  # a bug in plcnet, not the user's mistake
        print(f"plcnet {args.command}: internal error: {type(exc).__name__}: {exc} "
              "(a bug in plcnet; plcnet --debug shows where)", file=sys.stderr)
        if args.debug or os.environ.get("PLCNET_DEBUG"):
            traceback.print_exc(file=sys.stderr)
        return 3
