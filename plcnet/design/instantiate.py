"""A library net made concrete for one use: roles bound to machines, templates filled in, the
elements whose `when` does not hold for the bound machines left out, output arcs and gates
checked against the machine kinds' vocabulary.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from plcnet.cell.model import Cell
from plcnet.design.draft import DraftPlace, DraftTransition, OwnedGate, Refinement
from plcnet.design.library import BEGIN, END, Condition, LibPlace, Library, LibraryNet, LibTransition
from plcnet.design.params import RULE, check_meeting, check_value, value_problem
from plcnet.design.template import Spot, render
from plcnet.errors import InputError
from plcnet.net.model import Command, Gate, GateKind


@dataclass(frozen=True)
class Instance:
    """What replaces one place: its places and internal transitions, the places the transitions
    before it now mark (entry) and the ones the transitions after it now take (exit), and the
    gates those outer transitions get."""

    net: LibraryNet
    places: tuple[DraftPlace, ...]
    transitions: tuple[DraftTransition, ...]
    entry: tuple[str, ...]
    exit: tuple[str, ...]
    begin_gates: tuple[OwnedGate, ...]
    end_gates: tuple[OwnedGate, ...]


def instantiate(
    net: LibraryNet,
    bindings: Mapping[str, str],
    context: Mapping[str, Any],
    prefix: str,
    operation: str,
    cell: Cell,
    library: Library,
    chain: tuple[str, ...],
) -> Instance:
    """Make `net` concrete; places and transitions are named `prefix.name` (a one-place net keeps
    `prefix`, the name of the place it replaces)."""
    ctx: dict[str, Any] = dict(net.defaults)
    ctx.update(context)
    ctx.update(bindings)
    for spec in net.params:
        if spec.name not in ctx:
            raise InputError(f"{net.name!r} needs the parameter {spec.name!r}", where=spec.where)
        check_value(spec.name, spec.type, ctx[spec.name], cell, spec.where)
    for spec in net.params:
        if spec.meets is not None:
            check_meeting(spec.name, spec.meets, ctx, cell, spec.where)
    kept = [p for p in net.places if _holds(p.when, ctx, cell, library, net)]
    single = len(kept) == 1
    names = {p.name: (prefix if single else f"{prefix}.{p.name}") for p in kept}
    owner = {p.name: bindings[p.role] for p in kept}

    places: list[DraftPlace] = []
    for lib_place in kept:
        where = f"{net.file}:{lib_place.where}"
        machine = owner[lib_place.name]
        local = {**ctx, "self": machine}
        places.append(
            DraftPlace(
                names[lib_place.name],
                machine,
                _label(lib_place, local, where, machine),
                commands=_commands(lib_place, machine, local, where, cell, library),
                refinement=_refinement(lib_place, local, where, net, operation, chain),
                operation=operation,
            )
        )

    all_transitions = [
        *net.transitions,
        LibTransition(BEGIN, (), net.entry, net.where),
        LibTransition(END, net.exit, (), net.where),
    ]
    sides: dict[str, tuple[tuple[str, ...], tuple[str, ...]]] = {}
    for t in all_transitions:
        inputs = tuple(p for p in t.inputs if p in names)
        outputs = tuple(p for p in t.outputs if p in names)
        if t.name not in (BEGIN, END) and (not inputs or not outputs):
            raise InputError(
                f"transition {t.name!r} has no {'input' if not inputs else 'output'} place "
                f"left for the machines of operation {operation!r}",
                net.file,
                t.where,
            )
        sides[t.name] = (inputs, outputs)

    gates: dict[str, list[OwnedGate]] = {name: [] for name in sides}
    for lib_place in kept:
        machine = owner[lib_place.name]
        local = {**ctx, "self": machine}
        where = f"{net.file}:{lib_place.where}"
        interlocks = [
            _interlock(spec.signal, spec.inhibit, machine, local, where, cell, library)
            for spec in lib_place.interlock
            if _holds(spec.when, local, cell, library, net)
        ]
        done = (
            [OwnedGate(Gate(f"{machine}.done", GateKind.EXTERNAL_PERMISSIVE), machine)]
            if lib_place.command
            else []
        )
        for name, (inputs, outputs) in sides.items():
            if lib_place.name in outputs:
                gates[name] += interlocks
            if lib_place.name in inputs:
                gates[name] += done

    transitions = []
    for t in net.transitions:
        inputs, outputs = sides[t.name]
        transitions.append(
            DraftTransition(
                f"{prefix}.{t.name}",
                tuple(names[p] for p in inputs),
                tuple(names[p] for p in outputs),
                tuple(gates[t.name]),
                render(t.label, ctx, f"{net.file}:{t.where}") if t.label else t.name.replace("_", " "),
                operation,
            )
        )
    return Instance(
        net,
        tuple(places),
        tuple(transitions),
        tuple(names[p] for p in sides[BEGIN][1]),
        tuple(names[p] for p in sides[END][0]),
        tuple(gates[BEGIN]),
        tuple(gates[END]),
    )


def _holds(condition: Condition | None, ctx: Mapping[str, Any], cell: Cell, library: Library,
           net: LibraryNet) -> bool:
    if condition is None:
        return True
    machine = str(render(condition.machine, ctx, condition.where))
    try:
        kind = cell.machine(machine).kind.value
    except KeyError:
        raise InputError(f"condition names {machine!r}, not a machine of the cell",
                         where=condition.where) from None
    return library.vocabulary.of(kind).accepts(condition.command) == condition.accepted


def _label(place: LibPlace, ctx: Mapping[str, Any], where: str, machine: str) -> str:
    if place.label:
        return str(render(place.label, ctx, where))
    return f"{machine}: {place.name.replace('_', ' ')}"


def _commands(place: LibPlace, machine: str, ctx: Mapping[str, Any], where: str, cell: Cell,
              library: Library) -> tuple[Command, ...]:
    if place.command is None:
        return ()
    code, raw_params = place.command
    kind = cell.machine(machine).kind.value
    vocabulary = library.vocabulary.of(kind)
    if not vocabulary.accepts(code):
        raise InputError(f"{kind} {machine} has no command {code!r}", where=where)
    params = {name: render(value, ctx, where) for name, value in raw_params}
    expected = set(vocabulary.params(code))
    if set(params) != expected:
        raise InputError(
            f"command {code!r} takes parameters {sorted(expected)}, not {sorted(params)}", where=where
        )
    for name, value in params.items():
        type_ = vocabulary.param_type(code, name)
        problem = value_problem(type_, value, cell)
        if problem:
            raise InputError(f"command {code!r} of {machine}: {name} {problem}", where=where, rule=RULE)
        if type_ in ("position", "workplace"):
            params[name] = str(value)
    return (Command.of(machine, code, params),)


def _interlock(signal: str, inhibit: bool, machine: str, ctx: Mapping[str, Any], where: str,
               cell: Cell, library: Library) -> OwnedGate:
    text = str(render(signal, ctx, where))
    device, _, status = text.partition(".")
    try:
        kind = cell.machine(device).kind.value
    except KeyError:
        message = f"interlock {text!r}: {device!r} is not a machine of the cell"
        raise InputError(message, where=where) from None
    positions = frozenset(cell.position_names) | {w.name for w in cell.workplaces}
    if not library.vocabulary.has_signal(kind, status, positions):
        raise InputError(f"interlock {text!r}: a {kind} reports no signal {status!r}", where=where)
    kind_ = GateKind.INTERNAL_INHIBITIVE if inhibit else GateKind.INTERNAL_PERMISSIVE
    return OwnedGate(Gate(text, kind_), machine)


def _refinement(place: LibPlace, ctx: Mapping[str, Any], where: str, net: LibraryNet, operation: str,
                chain: tuple[str, ...]) -> Refinement | None:
    if place.refine is None:
        return None
    child = dict(ctx)
    for key, value in place.with_:
        child[key] = render(value, ctx, where)
    return Refinement(place.refine, tuple(child.items()), (*chain, net.name), net.file, place.where,
                      operation)


def spots(cell: Cell) -> dict[str, Spot]:
    """Every positional state (workplaces, entry, exit) as a template value."""
    result = {w.name: Spot(w.name, w.approach, w.machine, w.label) for w in cell.workplaces}
    result.setdefault(cell.entry, Spot(cell.entry))
    result.setdefault(cell.exit, Spot(cell.exit))
    return result
