"""`plcnet home CELL [--bus INTERFACE:CHANNEL] [--timeout S]`: bring every machine of a cell to rest.

Run it with the cell's controllers stopped, so the cell can start again from its initial marking.
It listens to the machines' Status frames and brings each to rest through its own commands, as
its controller would send them: `reset` when in error or fault, then a robot `home`, a machining
center `unclamp`. A part in a gripper or on a workplace no command can remove: it asks the
operator to take it out (an emulated plant does it on the operator's TakeOut frame,
dbc/operator.dbc; at a real plant the operator does it by hand while home waits), then goes on.
It waits until every machine reports at rest or --timeout seconds have passed (default 30).
With every machine at rest it removes the cell's retained controller states from the state
directory (as `plcnet run` finds it: --state-dir, $STATE_DIRECTORY, state/), so the controllers
start cold from the initial marking (`--keep-state` keeps them).

Output: one line per machine, "R: part taken out, homed from S31" or "CV1: at rest" (exit 0);
for a machine not at rest, what is wrong and what the operator must do (exit 1). A controller's
heartbeat on the bus means a controller still runs, and homing under it would fight it: one line,
exit 2, and nothing is sent after it. Bad input (cell file, --bus, --timeout): one line, exit 2.
"""

from __future__ import annotations

import argparse
import sys

from plcnet.cell.participants import SYSTEM
from plcnet.clock import RealClock, Scheduler
from plcnet.control.homing import Homing
from plcnet.errors import InputError
from plcnet.fieldbus import open_bus
from plcnet.rulebook import load
from plcnet.runtime.statefile import clear_states, state_dir

DEFAULT_TIMEOUT_S = 30.0


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "home",
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("cell", help="cell file (.yaml)")
    parser.add_argument("--bus", default=None, metavar="INTERFACE:CHANNEL",
                        help="python-can bus (default virtual:plcnet, or CAN_INTERFACE/CAN_CHANNEL)")
    parser.add_argument("--timeout", type=float, default=DEFAULT_TIMEOUT_S, metavar="S",
                        help=f"give up after S seconds (default {DEFAULT_TIMEOUT_S:g})")
    parser.add_argument("--state-dir", default=None, metavar="DIR",
                        help="where the controllers retain their state (default $STATE_DIRECTORY, "
                        "else state/): cleared once every machine is at rest")
    parser.add_argument("--keep-state", action="store_true",
                        help="leave the retained controller states as they are")
    parser.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    if not args.timeout > 0:
        raise InputError(f"--timeout {args.timeout}: must be more than 0")
    loaded = load(args.cell)  # through the rule book, as check, run and emulate read it
    cell = loaded.cell
    with open_bus(args.bus) as bus:
        scheduler = Scheduler(RealClock())
        homing = Homing(cell, loaded.database, bus, scheduler, args.timeout).start()
        scheduler.run(stop=lambda: homing.finished)
    outcome = homing.outcome()
    if outcome.heartbeat is not None:
        print(f"plcnet home: {args.cell}: a controller is running (heard {outcome.heartbeat} on the "
              "bus): stop the cell's controllers first, homing under one would fight it",
              file=sys.stderr)
        return 2
    for machine in outcome.machines:
        print(machine.line())
    if not outcome.at_rest:
        return 1
    if not args.keep_state:
        folder = state_dir(args.state_dir)
        removed = clear_states(folder, cell.name, (SYSTEM, *cell.machine_names))
        if removed:
            print(f"retained states removed from {folder}: "
                  + ", ".join(path.name for path in removed) + " (the controllers start cold)")
    return 0
