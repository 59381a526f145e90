"""One cell file through everything `plcnet check` and `plcnet run` do, and a verdict.

`try_cell(path)` loads the cell through the rule book, refines it and checks every level as
`plcnet check` does (and runs the design it checked, as `plcnet run` does); a cell
refused there (bad input: exit 2; a level not safe, live, reversible or conservative: exit 1) is
`refused` with the one-line reason. An accepted cell runs on the simulated clock until
`workpieces` came out, recorded to MCAP, and must then show: every workpiece out along exactly
the route its task gives (through the robots and workplaces in order, processed by the last
program), no fault, no hold; the coordination protocols kept on the bus
(`plcnet.testing.coordination`, from the recording's frames alone); and `plcnet replay --verify`
of the recording passing. Anything else, an exception anywhere included, is `failed`: a cell
that passes `check` must run.
"""

from __future__ import annotations

import re
import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from plcnet.cell import library_folder, load_cell
from plcnet.cell.model import Cell, MachineKind
from plcnet.control.plan import CellPlan
from plcnet.design import RefinementError, check_design
from plcnet.design.library import Library
from plcnet.design.roles import bind_roles
from plcnet.devices.vocabulary import DEFAULT_TIMINGS
from plcnet.errors import InputError
from plcnet.rulebook import checked
from plcnet.runtime.cellrun import CellRun
from plcnet.runtime.launch import open_recording
from plcnet.runtime.plan import plan_for_design
from plcnet.runtime.replay import verify_recording
from plcnet.testing.coordination import CoordinationCounts, coordination_problems
from plcnet.testing.hilcell import private_bus
from plcnet.testing.oracles import interlock_problems, workpiece_paths

RAN, REFUSED, FAILED = "ran", "refused", "failed"
RETRY_S = 1.0  # the runtime's default retry time of a direct request


@dataclass(frozen=True)
class Outcome:
    """What became of one cell: `verdict` ran / refused / failed, `reason` one line (the same
    for the same kind of problem in other cells: names and numbers replaced), `detail` all of it."""

    verdict: str
    reason: str = ""
    detail: str = ""
    stage: str = ""  # load, design, check, run, route, protocol, replay
    machines: int = 0
    states: int | None = None  # the detailed net's reachable markings
    design_s: float = 0.0  # the rule book and refinement (every step analysed)
    check_s: float = 0.0  # every level analysed
    run_s: float = 0.0  # the simulated run, recorded (wall time)
    simulated_s: float = 0.0
    workpieces: int = 0
    counts: CoordinationCounts | None = field(default=None, compare=False)

    @property
    def accepted(self) -> bool:
        return self.verdict != REFUSED

    def line(self) -> str:
        what = f"{self.verdict} at {self.stage}" if self.verdict != RAN else RAN
        return f"{what}: {self.detail.splitlines()[0] if self.detail else ''}".rstrip(": ")


def reason_class(text: str, cell: Cell | None) -> str:
    """`text` with the cell's own names and all numbers replaced, so that one kind of problem in
    many generated cells counts once."""
    line = text.strip().splitlines()[0] if text.strip() else ""
    if cell is not None:
        kinds = {m.name: m.kind.value.upper() for m in cell.machines}
        kinds.update({w.name: "WORKPLACE" for w in cell.workplaces})
        kinds.update({p: "POSITION" for p in cell.position_names})
        kinds.update({op.name: "OP" for op in cell.operations})
        if cell.file:
            kinds[cell.file] = "CELL"
        for name in sorted(kinds, key=len, reverse=True):
            line = re.sub(rf"(?<![A-Za-z0-9_]){re.escape(name)}(?![A-Za-z0-9_])", kinds[name], line)
    line = re.sub(r"/\S*cell\.yaml", "CELL", line)
    line = re.sub(r"\d+(\.\d+)?", "N", line)
    return re.sub(r"\bN( N)+\b", "N ...", line)  # a path of firings is one path, however long


def expected_route(cell: Cell) -> tuple[str, ...]:
    """Where a workpiece must be, in order, from the entry conveyor's workplace to the exit:
    a transfer adds its carrier then its target, a handover its giver, its taker and its target."""
    library = Library(library_folder(cell))
    route: list[str] = []
    for op in cell.operations:
        if op.subtask == "carry_in":
            route.append(op.target)
        elif op.subtask == "carry_out":
            route.append(cell.exit)
        elif op.subtask in ("transfer", "handover"):
            roles = bind_roles(op, library.get(op.subtask), cell)
            robots = [roles["carrier"]] if op.subtask == "transfer" else [roles["giver"], roles["taker"]]
            route += [*robots, op.target]
    return tuple(route)


def last_program(cell: Cell) -> int | None:
    programs = [int(dict(op.params).get("program", 0)) for op in cell.operations if op.subtask == "process"]
    return programs[-1] if programs else None


def time_limit(cell: Cell, workpieces: int) -> float:
    """Simulated seconds a run may take: a generous multiple of one workpiece's work."""
    per_part = 0.0
    for machine in cell.machines:
        defaults = DEFAULT_TIMINGS[machine.kind]
        per_part += sum(machine.timing(key, value) for key, value in defaults.items())
        if machine.kind is MachineKind.ROBOT:
            per_part += 4 * machine.timing("move_s", defaults["move_s"])
    return 30.0 + 4.0 * per_part * (workpieces + len(cell.machines))


def _crash(stage: str, exc: BaseException, cell: Cell | None, **known: object) -> Outcome:
    text = f"{type(exc).__name__}: {exc}"
    return Outcome(FAILED, reason_class(f"{stage} raised {text}", cell), f"{text}\n{traceback.format_exc()}",
                   stage, **known)  # type: ignore[arg-type]


def try_cell(
    path: str | Path,
    *,
    workpieces: int = 5,
    record: str | Path | None = None,
    verify: bool = True,
    on_stage: Callable[[str], None] | None = None,
) -> Outcome:
    """Check, run and judge one cell file (see the module's docstring). `record` is the MCAP
    file (default: `run.mcap` beside the cell)."""
    path = Path(path)
    record = Path(record) if record is not None else path.with_name("run.mcap")
    stage = on_stage or (lambda _name: None)
    cell: Cell | None = None
    known: dict[str, object] = {}
    try:
        stage("load")
        cell = load_cell(path)
        known["machines"] = len(cell.machines)
        stage("design")
        started = time.perf_counter()
        try:
            design = checked(cell).design  # the rule book, then refinement: what check and run do
        except (InputError, RefinementError) as exc:
            return Outcome(REFUSED, reason_class(str(exc), cell), str(exc), "design", **known)  # type: ignore[arg-type]
        known["design_s"] = time.perf_counter() - started
        stage("check")
        started = time.perf_counter()
        checks = check_design(design)
        known["check_s"] = time.perf_counter() - started
        detailed = next(c for c in checks if c.level == "detailed")
        known["states"] = detailed.report.states
        failed = [c for c in checks if not c.passed]
        if failed:
            text = "; ".join(f"{c.level}: {c.problem()}" for c in failed)
            return Outcome(REFUSED, reason_class(f"{failed[0].level}: {failed[0].problem()}", cell), text,
                           "check", **known)  # type: ignore[arg-type]
    except InputError as exc:
        return Outcome(REFUSED, reason_class(str(exc), cell), str(exc), "load" if cell is None else "design",
                       **known)  # type: ignore[arg-type]
    except Exception as exc:
        return _crash("load" if cell is None else "design", exc, cell, **known)
    try:
        stage("run")
        plan = plan_for_design(design)
        outcome = _run(cell, plan, workpieces, record, known)
        if outcome is not None:
            return outcome
    except Exception as exc:
        return _crash("run", exc, cell, **known)
    try:
        stage("protocol")
        problems, counts = coordination_problems(record, plan, RETRY_S)
        known["counts"] = counts
        if problems:
            return _failed("protocol", problems, cell, known)
        if verify:
            stage("replay")
            report = verify_recording(record)
            if not report.ok:
                return _failed("replay", report.lines(), cell, known)
    except Exception as exc:
        return _crash("protocol/replay", exc, cell, **known)
    return Outcome(RAN, "", "", "", **known)  # type: ignore[arg-type]


def _route_problems(cell: Cell, wid: int, part: object, program: int | None) -> list[str]:
    """The operations done to a part that left, as the plant recorded them (its "tag"), against
    the task: every operation once, in task order, by machines the operation lists, with the
    operation's program; and the last program is the one the part left with."""
    problems: list[str] = []
    route = getattr(part, "route", None)
    if route is not None:
        done = [step.operation for step in route]
        task = [op.name for op in cell.operations]
        if done != task:
            problems.append(f"workpiece {wid} had {', '.join(done) or 'nothing'} done, "
                            f"the task is {', '.join(task)}")
        ops = {op.name: op for op in cell.operations}
        for step in route:
            op = ops.get(step.operation)
            if op is None:
                continue
            strangers = [m for m in step.machines if m not in op.machines]
            if strangers:
                problems.append(f"workpiece {wid}: {step.operation} done by {', '.join(strangers)}, "
                                f"which it does not list")
            if op.subtask == "process" and step.program != int(dict(op.params).get("program", 0)):
                problems.append(f"workpiece {wid}: {step.operation} ran program {step.program}")
    processed, last = getattr(part, "processed", None), getattr(part, "program", None)
    if program is not None and (processed is False or last != program):
        problems.append(f"workpiece {wid} left processed={processed} program={last}, "
                        f"the last process runs program {program}")
    return problems


def _failed(stage: str, problems: list[str], cell: Cell, known: dict[str, object]) -> Outcome:
    return Outcome(FAILED, reason_class(f"{stage}: {problems[0]}", cell), "\n".join(problems), stage,
                   **known)  # type: ignore[arg-type]


def _run(
    cell: Cell, plan: CellPlan, workpieces: int, record: Path, known: dict[str, object]
) -> Outcome | None:
    """The recorded run and what it must show; None when it showed it."""
    limit = time_limit(cell, workpieces)
    started = time.perf_counter()
    bus = private_bus()
    with CellRun(plan, bus=bus, clock="sim", retry_s=RETRY_S) as run:
        with open_recording(run, record, bus, "sim") as recording:
            run.start()
            run.run(workpieces=workpieces, until=limit, stop=lambda: run.holding)
            run.hold_and_stop()
            if recording is not None:
                recording.finish(run)
        known["run_s"] = time.perf_counter() - started
        known["simulated_s"] = run.scheduler.now()
        known["workpieces"] = run.workpieces_out
        problems = interlock_problems(run)
        system = run.system
        if system is not None and system.hold_reason:
            problems.insert(0, f"hold: {system.hold_reason}")
        if problems:
            return _failed("run", problems, cell, known)
        assert run.emulator is not None
        plant = run.emulator.plant
        if run.workpieces_out < workpieces:
            where = ", ".join(f"{wid} at {loc}" for wid, loc in sorted(plant.where().items()))
            stuck = (f"stuck: {run.workpieces_out} of {workpieces} workpieces out after "
                     f"{run.scheduler.now():.1f} s (workpieces {where or 'none'})")
            return _failed("run", [stuck], cell, known)
        route = expected_route(cell)
        program = last_program(cell)
        problems = []
        for wid, path in workpiece_paths(plant).items():
            if path != route:
                problems.append(f"workpiece {wid} went {' -> '.join(path)}, "
                                f"the task says {' -> '.join(route)}")
            problems += _route_problems(cell, wid, plant.retired[wid], program)
        if not plant.check_conservation():
            problems.append(f"conservation: {plant.created} made, {len(plant.parts)} in the cell, "
                            f"{len(plant.exited)} out")
        if problems:
            return _failed("route", problems, cell, known)
    return None
