"""`plcnet emulate CELL`: run a cell's emulated machines alone, for controllers in other processes.

Each machine is its own node on the bus (`--bus`, e.g. `remote:ws://127.0.0.1:PORT/` or
`socketcan:vcan0`); `--only CV1,R` emulates some of them (the others are real or absent).
SIGTERM and SIGINT stop it cleanly: the scheduler finishes the callback that runs, every bus is
closed, and a summary line goes to stderr. On a terminal a live status line is shown.
Exit 0 when it stopped, 1 when a machine's firmware failed inside (latched as an `internal`
fault, recorded), 2 on bad input.
"""

from __future__ import annotations

import argparse
import signal
import sys
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from types import FrameType

from plcnet.cli.keys import UNAUTHENTICATED, cell_key
from plcnet.clock import RealClock, Scheduler, SimClock
from plcnet.devices import Emulator
from plcnet.devices.node import DEFAULT_CYCLE_S, Tap
from plcnet.errors import InputError
from plcnet.rulebook import load

STATUS_LINE_S = 0.25


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "emulate",
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("cell", help="cell file (.yaml)")
    parser.add_argument(
        "--bus", help="INTERFACE:CHANNEL (default: python-can's configuration, else virtual:plcnet)"
    )
    parser.add_argument("--only", help="comma-separated machines to emulate (default: all)")
    parser.add_argument("--clock", choices=("real", "sim"), default="real", help="default: real")
    parser.add_argument("--duration", type=float, help="stop after S seconds of clock time")
    parser.add_argument(
        "--cycle-ms", type=float, default=DEFAULT_CYCLE_S * 1000, help="firmware cycle (default: 2)"
    )
    parser.add_argument("--quiet", action="store_true", help="no live status line")
    parser.add_argument("--record", metavar="FILE",
                        help="MCAP file (default logs/<cell>-emulate-<UTC time>.mcap)")
    parser.add_argument("--no-record", action="store_true", help="do not record")
    parser.add_argument("--keys", metavar="FILE", help="the cell's key file (`plcnet keys`): sign and "
                        "check every frame (default: unauthenticated)")
    parser.set_defaults(run=run)


def recording_taps(args: argparse.Namespace, emulator: Emulator) -> list[Tap]:
    """Where a recorder plugs in: taps that see every frame each device sends or receives.

    Recording to MCAP is not part of `emulate` yet; a recorder returns its tap here (and the
    plant's `snapshot()` gives the world state for a device-state channel).
    """
    return []


def run(args: argparse.Namespace) -> int:
    if args.duration is not None and not args.duration >= 0:  # nan too
        raise InputError(f"--duration {args.duration}: must be a number of seconds, 0 or more")
    if args.clock == "sim" and args.duration is None:
        raise InputError("--clock sim needs --duration (simulated time runs as fast as it can)")
    if not 0 < args.cycle_ms <= 100:
        raise InputError(f"--cycle-ms {args.cycle_ms}: outside (0, 100]")
    cell = load(args.cell).cell  # through the rule book, as check and run read it
    only = args.only.split(",") if args.only is not None else None
    scheduler = Scheduler(RealClock() if args.clock == "real" else SimClock())
    key = cell_key(args.keys, cell.name)
    emulator = Emulator(cell, scheduler, bus=args.bus, only=only, cycle_s=args.cycle_ms / 1000)
    emulator.secure(key)
    live = not args.quiet and sys.stderr.isatty()
    from plcnet.runtime.emulation import emulate_recording_path, open_emulator_recording

    path = None if args.no_record else (args.record or emulate_recording_path(cell))
    with emulator, _stop_on_signals(scheduler) as stopped, \
            open_emulator_recording(emulator, path, args.bus, args.clock):
        for tap in recording_taps(args, emulator):
            emulator.add_tap(tap)
        if live:
            scheduler.every(STATUS_LINE_S, lambda: _show(emulator.status_line()), "status line")
        names = ", ".join(emulator.nodes) or "no machine"
        print(f"plcnet emulate: running {names} on {args.bus or 'the configured bus'} "
              f"({args.clock} clock{'' if key else '; ' + UNAUTHENTICATED})", file=sys.stderr, flush=True)
        until = None if args.duration is None else scheduler.now() + args.duration
        scheduler.run(until=until, stop=stopped)
    if live:
        sys.stderr.write("\n")
    print(_summary(emulator), file=sys.stderr)
    failures = emulator.failures()
    for name, text in failures.items():
        print(f"plcnet emulate: {name} firmware failed: {text}", file=sys.stderr)
    if path is not None:
        print(f"plcnet emulate: recorded to {path}", file=sys.stderr)
    return 1 if failures else 0


def _show(line: str) -> None:
    sys.stderr.write("\r" + line + "\x1b[K")
    sys.stderr.flush()


def _summary(emulator: Emulator) -> str:
    nodes = ", ".join(
        f"{name}: {node.published} sent, {node.endpoint.accepted} accepted, {node.rejected} rejected"
        + (" (crashed)" if node.crashed else "")
        for name, node in emulator.nodes.items()
    )
    return f"plcnet emulate: stopped at t={emulator.scheduler.now():.3f}s; {nodes}"


@contextmanager
def _stop_on_signals(scheduler: Scheduler) -> Iterator[Callable[[], bool]]:
    """SIGTERM/SIGINT make the scheduler return, so the `with` blocks close every bus."""
    received: list[int] = []

    def stop(signum: int, frame: FrameType | None) -> None:
        received.append(signum)
        scheduler.stop()

    previous = {sig: signal.signal(sig, stop) for sig in (signal.SIGTERM, signal.SIGINT)}
    try:
        yield lambda: bool(received)
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
