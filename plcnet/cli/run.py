"""`plcnet run CELL`: the cell's controllers (and its emulated machines) on a CAN bus.

Default: every controller and every emulated machine in this process on the in-process virtual
bus, real clock, until the workpieces came out (3 by default; 0 runs until Ctrl-C or SIGTERM),
recorded to logs/<cell>-<UTC time>.mcap. `--node` runs only the named controllers (one process per
controller, as on real hardware); the machines then run elsewhere (`plcnet emulate`) unless
`--emulate` names them. SIGTERM and SIGINT stop it cleanly: hold, close the bus, finish the file.
SIGUSR1 is the operator's reset (clears a hold once every node is back).
`--record-rotate 64MB` or `--record-rotate 1h` starts a new, self-contained MCAP file
(FILE-0001.mcap, FILE-0002.mcap, ...) whenever the current one is that big or that old.

On the simulated clock a hold ends the run (there is no operator to reset it).

Whatever fails once the run has started is a fault, never bad input: a frame a controller cannot
encode or an exception in its scan is an `internal` fault of that controller (the cell holds), an
exception in emulated firmware latches the device's internal fault, and anything else stops the
run as failed; the summary is printed, the recording is closed and holds the fault (with the
exception's traceback), and the exit code is 1.

Exit codes: 0 stopped cleanly (workpieces done, --duration reached, or SIGTERM/SIGINT) with no
fault and no hold; 1 a controller or device faulted, the run failed, or the cell was holding when
it stopped; 2 bad input, found before the run starts. As a service (docs/daemon.md): SIGTERM,
then exit 0 or 1, never a traceback.
"""

from __future__ import annotations

import argparse
import contextlib
import signal
import sys
import time
from collections.abc import Sequence

from plcnet.cli.keys import UNAUTHENTICATED, cell_key, check_key_cell
from plcnet.errors import InputError
from plcnet.runtime.cellrun import CellRun
from plcnet.runtime.launch import Recording, build_run, open_recording, recording_path
from plcnet.runtime.rotation import Rotation, parse_rotation
from plcnet.runtime.statefile import plant_elsewhere, retain_in, state_dir
from plcnet.runtime.status import status_line, summary_lines
from plcnet.runtime.wording import plural


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "run", description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("cell", help="cell file (.yaml)")
    parser.add_argument("--bus", default=None, metavar="INTERFACE:CHANNEL",
                        help="python-can bus (default virtual:plcnet, or CAN_INTERFACE/CAN_CHANNEL)")
    parser.add_argument("--clock", choices=("real", "sim"), default="real",
                        help="real: scans at their cycle in real time (default); sim: simulated "
                        "time, event-driven scans, as fast as the CPU allows, ends at a hold")
    parser.add_argument("--workpieces", type=int, default=None, metavar="N",
                        help="stop after N workpieces came out (default 3; 0 = run until stopped)")
    parser.add_argument("--node", action="append", default=None, metavar="NAME",
                        help="run only this controller (system or a machine); repeatable")
    parser.add_argument("--emulate", default=None, metavar="M1,M2",
                        help="machines to emulate here (default: all, or none with --node)")
    parser.add_argument("--record", default=None, metavar="FILE", help="MCAP file (default logs/...)")
    parser.add_argument("--no-record", action="store_true", help="do not record")
    parser.add_argument("--record-rotate", default=None, metavar="SIZE|TIME",
                        help="new self-contained file each SIZE (64MB, 512KiB) or TIME (30m, 1h)")
    parser.add_argument("--duration", type=float, default=None, metavar="S",
                        help="stop after S seconds of (real or simulated) time from the start of the run")
    parser.add_argument("--state-dir", default=None, metavar="DIR",
                        help="retain each controller's state in DIR and continue from it on start "
                        "(default $STATE_DIRECTORY, else state/, whenever a machine of the cell "
                        "runs outside this process)")
    parser.add_argument("--no-retain", action="store_true", help="keep no retained state")
    parser.add_argument("--quiet", action="store_true", help="no live status line")
    parser.add_argument("--keys", metavar="FILE", help="the cell's key file (`plcnet keys`): every "
                        "frame signed and checked (default: unauthenticated, said at start)")
    parser.set_defaults(run=run)


def _repeated(names: Sequence[str]) -> str:
    """The names given more than once, comma-separated ("" when none is)."""
    return ", ".join(sorted({name for name in names if names.count(name) > 1}))


def run(args: argparse.Namespace) -> int:
    if twice := _repeated(args.node or ()):
        raise InputError(f"--node {twice} given twice: one controller runs once")
    emulate = None
    if args.emulate is not None:
        emulate = tuple(m.strip() for m in args.emulate.split(",") if m.strip())
        if twice := _repeated(emulate):
            raise InputError(f"--emulate names {twice} twice")
        if not emulate:
            raise InputError(f"--emulate {args.emulate!r} names no machine (none here: leave it out "
                             "with --node, and run the machines elsewhere)")
    elif args.node:
        emulate = ()
    workpieces = args.workpieces
    if workpieces is None:
        workpieces = 0 if args.node else 3
    if workpieces < 0:
        raise InputError(f"--workpieces {workpieces}: must be 0 or more")
    if args.duration is not None and not args.duration >= 0:  # nan too
        raise InputError(f"--duration {args.duration}: must be a number of seconds, 0 or more")
    rotation = None if args.record_rotate is None else parse_rotation(args.record_rotate)
    if rotation is not None and args.no_record:
        raise InputError("--record-rotate needs a recording, not --no-record")
    if args.record and args.no_record:
        raise InputError(f"--record {args.record} and --no-record contradict each other")
    if args.clock == "sim" and args.duration is None and emulate == ():
        raise InputError("--clock sim with no machine here needs --duration (nothing elsewhere runs on "
                         "its simulated time)")
    if args.no_retain and args.state_dir:
        raise InputError("--state-dir and --no-retain contradict each other")
    key = cell_key(args.keys, None)
    cell_run, plan = build_run(args.cell, bus=args.bus, clock=args.clock, nodes=args.node, emulate=emulate,
                               key=key)
    if args.keys:
        with contextlib.ExitStack() as undo:
            undo.callback(cell_run.close)
            check_key_cell(args.keys, plan.cell.name)  # the key of this cell, not another's
            undo.pop_all()
    with contextlib.ExitStack() as undo:
        undo.callback(cell_run.close)  # bad retained state is bad input: close the bus first
        if args.state_dir or (not args.no_retain and plant_elsewhere(cell_run)):
            retain_in(state_dir(args.state_dir), plan, cell_run.controllers,
                      background=args.clock == "real")
        undo.pop_all()
    path = None if args.no_record else (args.record or recording_path(plan.cell))
    stopping = {"signal": None}

    def on_signal(signum: int, _frame: object) -> None:
        stopping["signal"] = signal.Signals(signum).name
        cell_run.request_stop()

    def on_reset(_signum: int, _frame: object) -> None:
        cell_run.reset()

    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGTERM, signal.SIGINT)}
    if hasattr(signal, "SIGUSR1"):
        previous[signal.SIGUSR1] = signal.signal(signal.SIGUSR1, on_reset)
    started = time.monotonic()
    live = not args.quiet and sys.stderr.isatty() and args.clock == "real"
    try:
        with cell_run, open_recording(cell_run, path, args.bus, args.clock, rotation) as recording:
            if key is None:
                print(f"plcnet run: {UNAUTHENTICATED}", file=sys.stderr, flush=True)
            cell_run.start()
            # --duration counts from here: on the real clock, building the nodes took time already.
            end = None if args.duration is None else cell_run.scheduler.now() + args.duration
            next_status = 0.0

            def stop() -> bool:
                nonlocal next_status
                if stopping["signal"]:
                    return True
                if workpieces and cell_run.workpieces_out >= workpieces:
                    return True
                if end is not None and cell_run.scheduler.now() >= end:
                    return True
                if args.clock == "sim" and cell_run.holding:
                    return True  # nobody can reset a simulated cell: its hold is the end of the run
                if live and time.monotonic() >= next_status:
                    next_status = time.monotonic() + 0.5
                    print("\r" + status_line(cell_run, time.monotonic() - started), end="",
                          file=sys.stderr, flush=True)
                return False

            try:
                cell_run.run(until=end, stop=stop)
            except Exception as exc:  # mid-run nothing is bad input: a failure, on record, exit 1
                cell_run.failed(exc)
            cell_run.hold_and_stop()
            if recording is not None:
                recording.finish(cell_run)
        # Our handlers stay until the summary is out: a second SIGTERM while the recording is
        # being finished or the summary printed changes nothing (it would kill a default handler).
        if live:
            print(file=sys.stderr)
        return _report(cell_run, time.monotonic() - started, stopping["signal"], path, recording, rotation)
    finally:
        for sig, handler in previous.items():
            with contextlib.suppress(Exception):
                signal.signal(sig, handler)


def _report(cell_run: CellRun, wall_s: float, stopped_by: str | None, path: object,
            recording: Recording | None, rotation: Rotation | None) -> int:
    """The summary on stdout, and the exit code: 1 if a controller faulted or the cell holds."""
    for line in summary_lines(cell_run, wall_s):
        print(line)
    if stopped_by:
        print(f"  stopped by {stopped_by}")
    if rotation is not None and recording is not None:
        paths = recording.paths
        shown = paths if len(paths) <= 3 else [paths[0], "...", paths[-1]]
        print(f"  recorded to {plural(len(paths), 'file')}: " + ", ".join(map(str, shown)))
    elif path:
        print(f"  recorded to {path}")
    faulted = any(node.faults for node in cell_run.controllers.values())
    devices = cell_run.emulator is not None and bool(cell_run.emulator.failures())
    holding = cell_run.system is not None and cell_run.system.holding
    return 1 if (faulted or devices or holding or cell_run.failure) else 0
