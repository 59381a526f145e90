"""What every emulated machine's firmware does with a command, whatever the kind.

A `Firmware` is a state machine on the plant and a scheduler, with no bus: `command(signals)` takes
one decoded Command (signal names as in the kind DBC, enumerations as names) and `status()` gives
the Status signals. A kind says, per code, whether the command may start (`plan`): refused with an
error, a latched fault (an interlock the firmware will not break), or an `Action` that starts now
and finishes after its duration. All physical effects happen at `finish`; `start` and `abort` only
raise and lower the "in motion" flags other machines see. Injected stalls, slow-downs and failures
are applied here, so every kind gets them the same way.

Whatever the firmware cannot do (an exception in a command, in a finishing action or in its
status) latches State=fault with Error=internal, as real firmware goes to a safe state on an
internal error: its controller sees a fault and the cell holds. `failure` keeps what failed and
`failure_listeners` hear it with the traceback (the recording's hook); only a reset clears it.
"""

from __future__ import annotations

import traceback
from collections import Counter
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any, ClassVar

from plcnet.cell.model import Cell, Machine, MachineKind
from plcnet.clock import Scheduler, Task
from plcnet.devices.faults import FaultPlan, check_timings
from plcnet.devices.plant import Plant, Workpiece
from plcnet.devices.vocabulary import CODES, DEFAULT_TIMINGS, NONE, RESET, Error, State
from plcnet.errors import InputError


def _nothing() -> None:
    return None


@dataclass(frozen=True)
class Action:
    """A command that may run: `start` now, `finish` after `duration`, `abort` on reset.

    `memo` is what the plan chose that the command's signals do not say (the part it acts on), as
    JSON, so the same action can be built again for a command already running (`Firmware.action`).
    """

    duration: float
    finish: Callable[[], None]
    start: Callable[[], None] = _nothing
    abort: Callable[[], None] = _nothing
    memo: Mapping[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class Refuse:
    """The command may not run in this state: State=error with `error`."""

    error: Error


@dataclass(frozen=True)
class Trip:
    """Running the command would break an interlock: State=fault with `error`, latched."""

    error: Error


Plan = Action | Refuse | Trip

# (firmware, what failed as "Type: message", the traceback)
FailureListener = Callable[["Firmware", str, str], None]

# A timer a restored device must schedule again: (due, scheduled at, schedule it). Tasks due at one
# instant run in the order they were scheduled, so a restore schedules them in (due, at) order.
Timer = tuple[float, float, Callable[[], None]]


class Firmware:
    """Common command handling; subclasses give `plan(code, signals)` and `flags()`."""

    kind: ClassVar[MachineKind]

    def __init__(
        self, cell: Cell, machine: Machine, plant: Plant, scheduler: Scheduler,
        faults: FaultPlan | None = None,
    ) -> None:
        if machine.kind is not self.kind:
            raise ValueError(f"{machine.name} is a {machine.kind.value}, not a {self.kind.value}")
        check_timings(cell, machine, DEFAULT_TIMINGS[self.kind])
        self.cell = cell
        self.machine = machine
        self.name = machine.name
        self.plant = plant
        self.scheduler = scheduler
        self.faults = faults or FaultPlan()
        self.codes = CODES[self.kind]
        self.state = State.IDLE
        self.code: str | int = NONE
        self.seq = 0
        self.error = Error.NONE
        self.running: tuple[str, int] | None = None  # (code, seq) of the action in progress
        self.runs: Counter[str] = Counter()  # accepted commands per code, for nth-run faults
        self.accepted = 0
        self.refused = 0
        self.repeats = 0  # frames repeating the last command, ignored
        self.listeners: list[Callable[[Firmware], None]] = []
        self.failure: str | None = None  # what failed inside the firmware, until a reset
        self.failure_listeners: list[FailureListener] = []
        self._last: tuple[Any, ...] | None = None
        self._task: Task | None = None
        self._action: Action | None = None
        self._signals: dict[str, Any] = {}  # the command of the action in progress
        self._began_at = 0.0  # when it began (its timer was scheduled then)

    # --- the kind's part ----------------------------------------------------------------------

    def own_workplace(self) -> str:
        """The workplace this machine owns (conveyors and machining centers have one)."""
        workplace = self.plant.workplace_of(self.name)
        if workplace is None:
            kind = self.kind.value.replace("_", " ")
            raise InputError(f"{kind} {self.name!r} owns no workplace", self.cell.file or None)
        return workplace.name
    def plan(self, code: str, signals: Mapping[str, Any]) -> Plan:
        raise NotImplementedError

    def flags(self) -> dict[str, Any]:
        """The kind's own Status signals, read from the plant."""
        raise NotImplementedError

    def params(self, signals: Mapping[str, Any]) -> tuple[Any, ...]:
        """The command's parameters that make two frames with the same Seq different commands."""
        return ()

    def action(self, code: str, signals: Mapping[str, Any], memo: Mapping[str, Any]) -> Action:
        """The action `plan` gives for a command it accepts, built again without the checks:
        what a restored device needs for the command it is running (`Action.memo`)."""
        raise NotImplementedError

    def part(self, part_id: int) -> Workpiece:
        """A part an action acts on, by id: in the cell, or one that left meanwhile."""
        part = self.plant.parts.get(part_id) or self.plant.retired.get(part_id)
        return part if part is not None else Workpiece(part_id, "gone", left=True)

    # --- timing -------------------------------------------------------------------------------
    def duration(self, key: str) -> float:
        return self.machine.timing(key, DEFAULT_TIMINGS[self.kind][key])

    # --- commands -----------------------------------------------------------------------------
    def command(self, signals: Mapping[str, Any]) -> None:
        """Execute one decoded Command (names for enumerations, as the cell DBC's value tables)."""
        try:
            self._command(signals)
        except Exception as exc:
            code, seq = signals.get("Code", NONE), signals.get("Seq", 0)
            self.internal(f"command {code} #{seq}", exc)

    def _command(self, signals: Mapping[str, Any]) -> None:
        raw = signals.get("Code", NONE)
        code = raw if isinstance(raw, str) else int(raw)  # a number the value table does not name
        seq = int(signals.get("Seq", 0))
        if code == NONE:
            return
        key = (seq, code, *self.params(signals))
        if key == self._last:
            self.repeats += 1
            return
        self._last = key
        if code == RESET:
            self._reset(seq)
            return
        if self.state is State.FAULT:
            self.refused += 1  # latched: only a reset is heard
            return
        if code not in self.codes:
            self._refuse(code, seq, Error.UNKNOWN_CODE)
            return
        if self.running is not None:
            self._refuse(code, seq, Error.BUSY)
            return
        plan = self.plan(code, signals)
        if isinstance(plan, Refuse):
            self._refuse(code, seq, plan.error)
        elif isinstance(plan, Trip):
            self.refused += 1
            self._set(State.FAULT, code, seq, plan.error)
        else:
            self._signals = {k: _json_value(v) for k, v in signals.items()}
            self._began_at = self.scheduler.now()
            self._begin(code, seq, plan)

    def _begin(self, code: str, seq: int, action: Action) -> None:
        self.accepted += 1
        self.runs[code] += 1
        run = self.runs[code]
        self.running = (code, seq)
        self._action = action
        action.start()
        self._set(State.BUSY, code, seq, Error.NONE)
        if self.faults.stalls(code, run):
            return  # accepted, busy for ever (until a reset)
        failure = self.faults.failure(code, run)
        delay = action.duration * self.faults.slow_factor(code)
        self._arm(code, self.scheduler.now() + max(0.0, delay), failure)

    def _arm(self, code: str, due: float, failure: str | None) -> None:
        if failure is not None:
            self._task = self.scheduler.at(
                due, lambda: self.guarded(f"{code} failing", lambda: self._fail(Error(failure))),
                f"{self.name}.fail",
            )
        else:
            self._task = self.scheduler.at(
                due, lambda: self.guarded(f"{code} finishing", self._finish), f"{self.name}.{code}"
            )

    def _finish(self) -> None:
        action, (code, seq) = self._end()
        action.finish()
        self._set(State.DONE, code, seq, Error.NONE)

    def _fail(self, error: Error) -> None:
        action, (code, seq) = self._end()
        action.abort()
        self._set(State.ERROR, code, seq, error)

    def _end(self) -> tuple[Action, tuple[str, int]]:
        assert self._action is not None and self.running is not None
        action, running = self._action, self.running
        self._action, self.running, self._task = None, None, None
        return action, running

    def _reset(self, seq: int) -> None:
        """Reset is heard in any state: abort what runs, clear a latched fault."""
        if self._task is not None:
            self._task.cancel()
        if self._action is not None:
            self._action.abort()
        self._action, self.running, self._task = None, None, None
        self.accepted += 1
        self.failure = None
        self._set(State.DONE, RESET, seq, Error.NONE)

    def guarded(self, what: str, action: Callable[[], object]) -> None:
        """Run `action`; an exception in it latches the internal fault naming `what`."""
        try:
            action()
        except Exception as exc:
            self.internal(what, exc)

    def internal(self, what: str, exc: BaseException) -> None:
        """The firmware itself failed: drop what runs, latch State=fault, Error=internal.

        Idempotent while latched, so a failure that repeats (the status that cannot be built)
        neither storms nor recurses.
        """
        if self.state is State.FAULT and self.error is Error.INTERNAL:
            return
        message = " ".join(str(exc).split())
        self.failure = f"{what}: {type(exc).__name__}" + (f": {message}" if message else "")
        if self._task is not None:
            self._task.cancel()
        self._action, self.running, self._task = None, None, None
        self.refused += 1
        trace = "".join(traceback.format_exception(exc))
        for listener in self.failure_listeners:
            listener(self, self.failure, trace)
        self._set(State.FAULT, self.code, self.seq, Error.INTERNAL)

    def halt(self) -> None:
        """The machine died (a crash): what runs never finishes, nothing more is heard."""
        if self._task is not None:
            self._task.cancel()
        self._task = None
        self.listeners.clear()

    def _refuse(self, code: str | int, seq: int, error: Error) -> None:
        self.refused += 1
        self._set(State.ERROR, code, seq, error)

    def _set(self, state: State, code: str | int, seq: int, error: Error) -> None:
        self.state, self.code, self.seq, self.error = state, code, seq, error
        self.changed()

    def changed(self) -> None:
        self.plant.version += 1
        for listener in self.listeners:
            listener(self)

    # --- saved state ----------------------------------------------------------------------------
    def saved(self) -> dict[str, Any]:
        """The state machine as JSON: state, counters, the command in progress and its timer."""
        running = None
        if self.running is not None and self._action is not None:
            task = self._task
            code = self.running[0]
            running = {
                "code": code, "seq": self.running[1], "signals": dict(self._signals),
                "memo": dict(self._action.memo), "began_at": self._began_at,
                "due": None if task is None or task.cancelled else task.origin,  # None: stalled
                "failure": self.faults.failure(code, self.runs[code]),
            }
        return {
            "state": self.state.value, "code": self.code, "seq": self.seq, "error": self.error.value,
            "runs": dict(self.runs), "accepted": self.accepted, "refused": self.refused,
            "repeats": self.repeats, "failure": self.failure,
            "last": None if self._last is None else list(self._last), "running": running,
        }

    def restore(self, state: Mapping[str, Any]) -> list[Timer]:
        """Take over `saved()` (the plant restored first); the timer of the command in progress,
        for the caller to schedule (it is not scheduled here)."""
        self.state, self.error = State(state["state"]), Error(state["error"])
        self.code, self.seq = state["code"], int(state["seq"])
        self.runs = Counter({str(k): int(v) for k, v in state["runs"].items()})
        self.accepted, self.refused = int(state["accepted"]), int(state["refused"])
        self.repeats, self.failure = int(state["repeats"]), state["failure"]
        self._last = None if state["last"] is None else tuple(state["last"])
        running = state["running"]
        self.running, self._action, self._task = None, None, None
        if running is None:
            return []
        code, seq = str(running["code"]), int(running["seq"])
        self.running = (code, seq)
        self._signals = dict(running["signals"])
        self._began_at = float(running["began_at"])
        self._action = self.action(code, self._signals, running["memo"])
        if running["due"] is None:
            return []
        due, failure = float(running["due"]), running["failure"]
        return [(due, self._began_at, lambda: self._arm(code, due, failure))]

    # --- status -------------------------------------------------------------------------------
    def status(self) -> dict[str, Any]:
        """The Status signals (without E2E), enumerations as names.

        Flags that cannot be read are an internal fault; the status then leaves them out."""
        try:
            flags = self.flags()
        except Exception as exc:
            self.internal("status", exc)
            flags = {}
        return {
            "State": self.state.value, "Code": self.code, "Seq": self.seq,
            "Error": self.error.value, **flags,
        }


def _json_value(value: Any) -> Any:
    """A decoded signal as JSON keeps it (a named value as its name)."""
    if isinstance(value, bool | int | float | str) or value is None:
        return value
    return str(value)
