"""Fault injection for emulated machines: what can go wrong, read from the cell file or given by a test.

A machine's `faults:` mapping in the cell file (all keys optional)::

    faults:
      stall: [grip]              # accepted (busy) and never completes; {grip: 2}: only the 2nd grip
      slow: 2.5                  # every duration × 2.5; {process: 3}: only that command's
      fail: {process: no_part}   # completes after its duration with State=error, Error=no_part
                                 # ({process: {error: injected, nth: 2}}: only the 2nd process;
                                 #  a list [process] fails with Error=injected)
      drop: 0.05                 # probability an outgoing frame is lost
      corrupt: 0.05              # probability one data byte of an outgoing frame is flipped
      duplicate: 0.05            # probability an outgoing frame is sent twice
      delay: {p: 0.1, s: 0.02}   # probability an outgoing frame is held back s seconds
      burst: {start_s: 2, stop_s: 2.5}  # drop, corrupt, duplicate and delay only then (a burst);
                                 # without it they are a steady rate throughout
      crash: 12.5                # at t = 12.5 s (scheduler time) the node falls silent for good
      babble: {period_s: 0.005, start_s: 0, stop_s: 1}  # garbage frames (a number: the period)
      seed: 3                    # mixed into the device's random stream

Every random choice of a device comes from its own `random.Random`, seeded from the cell's seed,
the machine's name and `seed` (`device_random`), so a run is reproducible and devices do not
disturb each other's streams.
"""

from __future__ import annotations

import dataclasses
import math
import random
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from functools import cached_property
from typing import Any

from plcnet.cell.model import Cell, Machine
from plcnet.devices.vocabulary import CODES, NONE, RESET, Error
from plcnet.errors import InputError
from plcnet.yamldoc import parse, read_text

FAULT_KEYS = ("stall", "slow", "fail", "drop", "corrupt", "duplicate", "delay", "burst", "crash", "babble",
              "seed")


@dataclass(frozen=True)
class CommandFault:
    """A fault of one command code: every time it runs (`nth` None) or only its n-th run (from 1)."""

    code: str
    nth: int | None = None
    error: str = Error.INJECTED.value

    def hits(self, code: str, run: int) -> bool:
        return code == self.code and (self.nth is None or self.nth == run)


@dataclass(frozen=True)
class FaultPlan:
    """All faults of one device; the default plan injects nothing."""

    stall: tuple[CommandFault, ...] = ()
    fail: tuple[CommandFault, ...] = ()
    slow: tuple[tuple[str, float], ...] = ()  # (code or "*", factor)
    drop: float = 0.0
    corrupt: float = 0.0
    duplicate: float = 0.0
    delay: float = 0.0
    delay_s: float = 0.0
    burst_start_s: float = 0.0  # the frame faults above from here...
    burst_stop_s: float | None = None  # ...to here (None: to the end)
    crash_at: float | None = None
    babble_period_s: float | None = None
    babble_start_s: float = 0.0
    babble_stop_s: float | None = None
    seed: int = 0

    def stalls(self, code: str, run: int) -> bool:
        return any(fault.hits(code, run) for fault in self.stall)

    def failure(self, code: str, run: int) -> str | None:
        for fault in self.fail:
            if fault.hits(code, run):
                return fault.error
        return None

    def slow_factor(self, code: str) -> float:
        factor = 1.0
        for name, k in self.slow:
            if name in ("*", code):
                factor *= k
        return factor

    @cached_property  # asked at every frame a device sends
    def touches_frames(self) -> bool:
        return any(p > 0 for p in (self.drop, self.corrupt, self.duplicate, self.delay))

    def frames_at(self, now: float) -> bool:
        """Whether the frame faults act on a frame sent at `now` (inside the burst, if one)."""
        return self.burst_start_s <= now and (self.burst_stop_s is None or now < self.burst_stop_s)

    def to_json(self) -> dict[str, Any]:
        """The plan as JSON (every field), so a recording keeps the plan as it ran."""
        data = dataclasses.asdict(self)
        for key in ("stall", "fail"):
            data[key] = [[f["code"], f["nth"], f["error"]] for f in data[key]]
        data["slow"] = [list(pair) for pair in self.slow]
        return data

    @classmethod
    def from_json(cls, data: Mapping[str, Any]) -> FaultPlan:
        """The plan `to_json` gave; a field it does not know is a ValueError."""
        fields = dict(data)
        unknown = set(fields) - {f.name for f in dataclasses.fields(cls)}
        if unknown:
            raise ValueError(f"unknown fault plan field(s) {', '.join(sorted(unknown))}")
        for key in ("stall", "fail"):
            if key in fields:
                fields[key] = tuple(CommandFault(str(c), None if n is None else int(n), str(e))
                                    for c, n, e in fields[key])
        if "slow" in fields:
            fields["slow"] = tuple((str(code), float(k)) for code, k in fields["slow"])
        return cls(**fields)


def device_random(cell: Cell, machine: Machine, plan: FaultPlan) -> random.Random:
    """The device's own random stream: the same cell, machine and plan give the same stream."""
    return random.Random(f"plcnet/{cell.seed}/{machine.name}/{plan.seed}")


def machine_faults(cell: Cell, machine: Machine) -> FaultPlan:
    """The plan the cell file gives the machine (its `faults:` mapping)."""
    return parse_faults(cell, machine, {key: _thaw(value) for key, value in machine.faults})


def parse_faults(cell: Cell, machine: Machine, raw: Mapping[str, Any]) -> FaultPlan:
    """A plan from a `faults:` mapping (cell file or test); mistakes are InputErrors at their line."""

    def error(key: str, message: str) -> InputError:
        return _located(cell, machine, key, f"machine {machine.name!r} faults: {message}")

    codes = tuple(c for c in CODES[machine.kind] if c not in (NONE, RESET))
    fields: dict[str, Any] = {}
    for key, value in raw.items():
        if key not in FAULT_KEYS:
            raise error(key, f"unknown key {key!r} (expected one of {', '.join(FAULT_KEYS)})")
        try:
            fields.update(_PARSERS[key](_thaw(value), codes))
        except _Bad as bad:
            raise error(key, f"{key}: {bad}") from None
    return FaultPlan(**fields)


class _Bad(Exception):
    pass


def _commands(value: Any, codes: tuple[str, ...], with_error: bool) -> tuple[CommandFault, ...]:
    if isinstance(value, str):
        value = [value]
    if isinstance(value, list | tuple):
        value = {code: None for code in value}
    if not isinstance(value, dict):
        raise _Bad("expected a command, a list of commands or a mapping")
    faults = []
    for code, spec in value.items():
        if code not in codes:
            raise _Bad(f"unknown command {code!r} (expected one of {', '.join(codes)})")
        nth: int | None = None
        error = Error.INJECTED.value
        if isinstance(spec, dict):
            unknown = set(spec) - {"nth", "error"}
            if unknown or (not with_error and "error" in spec):
                raise _Bad(f"{code}: unknown key(s) {', '.join(sorted(unknown or {'error'}))}")
            nth = spec.get("nth")
            error = spec.get("error", error)
        elif isinstance(spec, int) and not isinstance(spec, bool) and not with_error:
            nth = spec
        elif isinstance(spec, str) and with_error:
            error = spec
        elif spec is not None:
            raise _Bad(f"{code}: unexpected {spec!r}")
        if nth is not None and (isinstance(nth, bool) or not isinstance(nth, int) or nth < 1):
            raise _Bad(f"{code}: nth must be an integer ≥ 1")
        if error not in {e.value for e in Error} or error == Error.NONE:
            raise _Bad(f"{code}: unknown error {error!r}")
        faults.append(CommandFault(code, nth, error))
    return tuple(faults)


def _number(value: Any, low: float, high: float | None = None) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise _Bad(f"expected a number, got {value!r}")
    try:
        number = float(value)
    except OverflowError:  # an integer no float holds
        number = math.inf
    if math.isinf(number) or not low <= number <= (math.inf if high is None else high):  # nan fails `<=`
        raise _Bad(f"{value} outside [{low}, {'∞)' if high is None else f'{high}]'}")
    return number


def _probability(name: str) -> Callable[[Any, tuple[str, ...]], dict[str, Any]]:
    return lambda value, codes: {name: _number(value, 0.0, 1.0)}


def _slow(value: Any, codes: tuple[str, ...]) -> dict[str, Any]:
    if not isinstance(value, dict):
        return {"slow": (("*", _number(value, 0.0)),)}
    for code in value:
        if code not in codes:
            raise _Bad(f"unknown command {code!r}")
    return {"slow": tuple((code, _number(k, 0.0)) for code, k in value.items())}


def _delay(value: Any, codes: tuple[str, ...]) -> dict[str, Any]:
    if not isinstance(value, dict) or set(value) - {"p", "s"} or "p" not in value:
        raise _Bad("expected {p: PROBABILITY, s: SECONDS}")
    return {"delay": _number(value["p"], 0.0, 1.0), "delay_s": _number(value.get("s", 0.01), 0.0)}


def _burst(value: Any, codes: tuple[str, ...]) -> dict[str, Any]:
    if not isinstance(value, dict) or set(value) - {"start_s", "stop_s"} or not value:
        raise _Bad("expected {start_s: SECONDS, stop_s: SECONDS}")
    start = _number(value.get("start_s", 0.0), 0.0)
    stop = value.get("stop_s")
    if stop is not None and _number(stop, 0.0) <= start:
        raise _Bad(f"stop_s {stop} is not after start_s {start:g}")
    return {"burst_start_s": start, "burst_stop_s": None if stop is None else float(stop)}


def _babble(value: Any, codes: tuple[str, ...]) -> dict[str, Any]:
    if not isinstance(value, dict):
        value = {"period_s": value}
    if set(value) - {"period_s", "start_s", "stop_s"} or "period_s" not in value:
        raise _Bad("expected a period or {period_s, start_s, stop_s}")
    period = _number(value["period_s"], 0.0)
    if period <= 0:
        raise _Bad("period_s must be positive")
    stop = value.get("stop_s")
    return {
        "babble_period_s": period,
        "babble_start_s": _number(value.get("start_s", 0.0), 0.0),
        "babble_stop_s": None if stop is None else _number(stop, 0.0),
    }


def _seed(value: Any, codes: tuple[str, ...]) -> dict[str, Any]:
    if isinstance(value, bool) or not isinstance(value, int):
        raise _Bad(f"expected an integer, got {value!r}")
    return {"seed": value}


_PARSERS: dict[str, Callable[[Any, tuple[str, ...]], dict[str, Any]]] = {
    "stall": lambda v, codes: {"stall": _commands(v, codes, with_error=False)},
    "fail": lambda v, codes: {"fail": _commands(v, codes, with_error=True)},
    "slow": _slow,
    "drop": _probability("drop"),
    "corrupt": _probability("corrupt"),
    "duplicate": _probability("duplicate"),
    "delay": _delay,
    "burst": _burst,
    "crash": lambda v, codes: {"crash_at": _number(v, 0.0)},
    "babble": _babble,
    "seed": _seed,
}


def _thaw(value: Any) -> Any:
    """Undo the cell loader's freezing (mappings became sorted tuples of pairs)."""
    if isinstance(value, tuple):
        if value and all(isinstance(v, tuple) and len(v) == 2 and isinstance(v[0], str) for v in value):
            return {k: _thaw(v) for k, v in value}
        return [_thaw(v) for v in value]
    return value


def _located(cell: Cell, machine: Machine, key: str, message: str, section: str = "faults") -> InputError:
    """The error at the line of `machines.<M>.<section>.<key>` in the cell file if it can be found."""
    if not cell.file:
        return InputError(message)
    try:
        node = parse(read_text(cell.file), cell.file)
        for step in ("machines", machine.name, section):
            node = dict(node.items())[step]
        node = dict(node.items()).get(key, node)
    except (InputError, KeyError):
        return InputError(message, cell.file)
    return node.error(message)


def check_timings(cell: Cell, machine: Machine, known: Mapping[str, float]) -> None:
    """A timing the firmware does not have is a typo in the cell file: say so at its line."""
    for key in machine.timing_dict:
        if key not in known:
            expected = ", ".join(known)
            raise _located(
                cell, machine, key,
                f"machine {machine.name!r}: unknown timing {key!r} for a {machine.kind.value} "
                f"(expected {expected})",
                "timings",
            )
