"""The reference lockstep program: a cell's own Python controller behind the lockstep protocol.

    python -m plcnet.runtime.lockstep CELL NODE --lockstep

builds the cell's plan as `plcnet run` does (every rule of the rule book checked) and answers the
protocol of `plcnet.control.lockstep` on stdin/stdout with controller NODE, stepped as a replay
steps it (`plcnet.control.stepping`). What it writes is what that controller sends, fires, sets and
rejects (its scans and heartbeats on their grid at the very float the run's scheduler had:
`OnGrid`), so any other program that speaks the protocol for the same cell can be compared with it
line by line, and `plcnet replay --verify --external NODE='python -m plcnet.runtime.lockstep CELL
NODE'` checks the protocol itself on a recording. A bad CELL or NODE is one line on stderr and
exit status 2 (a cell whose design fails a check too: it is no cell to run).
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Callable, Iterable, Sequence
from typing import Any

import can

from plcnet.control.lockstep import serve
from plcnet.control.observer import Observer
from plcnet.control.stats import ON_TIME, ScanTiming
from plcnet.control.stepping import SteppedController
from plcnet.errors import DesignCheckFailed, InputError

PROGRAM = "plcnet.runtime.lockstep"
GRID_SNAP_S = 2e-9  # how far nine decimals (and the float read back) can move a time


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog=f"python -m {PROGRAM}", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("cell", metavar="CELL", help="the cell file")
    parser.add_argument("node", metavar="NODE", help="the controller to run: system or a machine's name")
    parser.add_argument("--lockstep", action="store_true", required=True,
                        help="speak the lockstep protocol on stdin/stdout")
    args = parser.parse_args(argv)
    try:
        build = _builder(args.cell, args.node)
    except (InputError, DesignCheckFailed) as exc:
        print(f"{PROGRAM}: {exc}", file=sys.stderr)
        return 2
    places, stepped = build
    try:
        return serve(args.node, places, stepped, sys.stdin, sys.stdout)
    except BrokenPipeError:  # the harness went away: nobody is left to answer
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())  # nor to flush to at exit
        return 1


Build = Callable[[float, Observer], SteppedController]


def _builder(cell_path: str, node: str) -> tuple[tuple[str, ...], Build]:
    """The controller's net places and what builds it at a start time (a bad cell or node is an
    `InputError`)."""
    from plcnet.rulebook import load
    from plcnet.runtime.plan import plan_for_design

    loaded = load(cell_path)
    plan = plan_for_design(loaded.design)
    if node not in plan.names:
        raise InputError(f"no controller {node!r} in the cell (its controllers: {', '.join(plan.names)})",
                         cell_path)
    database = loaded.database
    places = tuple(p.name for p in plan.controller(node).net.places)

    def stepped(at: float, observer: Observer) -> SteppedController:
        return OnGrid(plan, node, database, observer, origin=at)

    return places, stepped


def on_grid(t: float, origin: float, period: float) -> float:
    """`t` as the scheduler computes the deadline it stands for (origin + k·period), where nine
    decimals moved it off that float; any other time as it is."""
    grid = origin + round((t - origin) / period) * period
    return grid if abs(grid - t) <= GRID_SNAP_S else t


class OnGrid(SteppedController):
    """A stepped controller whose scans and heartbeats at a deadline of their grid run at the very
    float the run's scheduler had (start + k·cycle), as the replay gives them: a time written with
    nine decimals is that float rounded, and a controller comparing times (a repeat after
    `retry_s`, a silence after so many heartbeats) must not decide differently on the rounding."""

    def __init__(self, *args: Any, origin: float, **kwargs: Any) -> None:
        super().__init__(*args, origin=origin, **kwargs)
        self.origin = origin

    def scan(
        self, at: float, messages: Iterable[can.Message] = (), *, reset: bool = False,
        timing: ScanTiming = ON_TIME,
    ) -> bool:
        return super().scan(on_grid(at, self.origin, self.cycle_s), messages, reset=reset, timing=timing)

    def heartbeat(self, at: float) -> None:
        super().heartbeat(on_grid(at, self.origin, self.heartbeat_s))


if __name__ == "__main__":
    sys.exit(main())
