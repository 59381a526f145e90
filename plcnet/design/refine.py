"""Design by refinement (paper §3–§4): cell file → task net → conceptual net → detailed net, one
substitution level at a time, each level re-checked for safeness and liveness → local nets and the
coordinator table.

`refine(cell)` is what the runtime calls; it returns a frozen `Design`.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from types import MappingProxyType

from plcnet.cell import SYSTEM, library_folder
from plcnet.cell.model import Cell, Operation
from plcnet.design.checks import LevelCheck, check_net, guard_places
from plcnet.design.conceptual import arbitration_of, conceptual_draft
from plcnet.design.coordinator import GlobalTransition
from plcnet.design.draft import Draft, DraftPlace, MachineRole, close
from plcnet.design.instantiate import Instance, instantiate, spots
from plcnet.design.library import Library, LibraryNet
from plcnet.design.params import check_meeting, check_value
from plcnet.design.partition import partition
from plcnet.design.roles import bind_roles, operation_where
from plcnet.design.substitute import substitute
from plcnet.design.task import task_net
from plcnet.errors import DesignCheckFailed, InputError
from plcnet.net.model import Net

MAX_DEPTH = 32


@dataclass(frozen=True)
class Substitution:
    """One place replaced by one library net."""

    place: str
    owner: str
    library: str
    file: str


@dataclass(frozen=True)
class Step:
    """One level of substitution and the analysis of the net it gave."""

    number: int
    substitutions: tuple[Substitution, ...]
    check: LevelCheck

    @property
    def name(self) -> str:
        libraries = ", ".join(dict.fromkeys(s.library for s in self.substitutions))
        return f"step {self.number} (substituting {libraries})"


class RefinementError(DesignCheckFailed):
    """A substitution broke safeness or liveness: names the step, the place and the subnet."""

    def __init__(self, step: int, substitution: Substitution, check: LevelCheck) -> None:
        self.step = step
        self.substitution = substitution
        self.check = check
        super().__init__(
            f"step {step}: substituting place {substitution.place!r} ({substitution.owner}) by library "
            f"subnet {substitution.library!r} ({substitution.file}): {check.problem()}"
        )


@dataclass(frozen=True)
class Design:
    """Every level of a refined cell; `local` maps "system" and each machine to its net."""

    cell: Cell
    task: Net
    conceptual: Net
    detailed: Net
    local: Mapping[str, Net]
    globals: tuple[GlobalTransition, ...]
    steps: tuple[Step, ...]
    owners: Mapping[str, str]  # detailed place -> "system" or the machine that owns it
    # detailed place -> the operation it belongs to ("" for the machines' idle and rest places)
    operations: Mapping[str, str] = field(default_factory=lambda: MappingProxyType({}))

    def global_transition(self, gid: str) -> GlobalTransition:
        for g in self.globals:
            if g.gid == gid:
                return g
        raise KeyError(gid)

    def tags(self, level: str, participant: str | None = None) -> dict[str, str]:
        """Transition name -> gid in the net of `level` ("conceptual", "detailed" or "local")."""
        if level == "conceptual":
            return {g.part(SYSTEM): g.gid for g in self.globals if SYSTEM in g.participants}
        if level == "detailed":
            return {g.detailed: g.gid for g in self.globals}
        who = participant or SYSTEM
        return {g.part(who): g.gid for g in self.globals if who in g.participants}


def refine(cell: Cell, library_dir: str | Path | None = None) -> Design:
    """Refine a cell; bad input is an `InputError`, a broken property a `RefinementError`.

    The rules a cell must follow beyond what refining it needs are `plcnet.rulebook`'s: load a cell
    with `plcnet.rulebook.load` to have them all.
    """
    library = Library(Path(library_dir) if library_dir else library_folder(cell))
    vocabulary = library.vocabulary
    task = task_net(cell)
    draft = conceptual_draft(cell)
    conceptual = draft.to_net()
    machines = []
    for machine in cell.machines:
        rule, order = arbitration_of(cell, machine.name)
        machines.append(MachineRole(machine.name, vocabulary.of(machine.kind.value).rest, rule, order))
        if not any(machine.name in op.machines for op in cell.operations):
            raise InputError(f"machine {machine.name!r} takes part in no operation", cell.file, machine.where)
    draft = replace(draft, machines=tuple(machines))
    steps: list[Step] = []
    number = 0
    guards = guard_places(cell)  # busy resource places block by design: contacts, not unsafeness
    while pending := [p for p in draft.places if p.refinement]:
        number += 1
        if number > MAX_DEPTH:
            raise InputError(f"the library nests deeper than {MAX_DEPTH} levels", str(library.directory))
        before = draft
        done: list[tuple[Substitution, str, Instance]] = []
        for place in pending:
            instance = _instance(place, cell, library)
            done.append((Substitution(place.name, place.owner, instance.net.name, instance.net.file),
                         place.name, instance))
            draft = substitute(draft, place.name, instance)
        check = check_net(f"step {number}", close(draft).to_net(), guards=guards)
        if not check.safe_and_live:
            _blame(number, before, done, guards)
        steps.append(Step(number, tuple(s for s, _, _ in done), check))
    closed = close(draft)
    detailed = replace(closed, name=f"{cell.name}-detailed", label=f"{cell.name}: detailed net").to_net()
    split = partition(closed, detailed, conceptual, cell)
    return Design(
        cell=cell,
        task=task,
        conceptual=conceptual,
        detailed=detailed,
        local=MappingProxyType(dict(split.local)),
        globals=split.globals,
        steps=tuple(steps),
        owners=MappingProxyType(closed.owners),
        operations=MappingProxyType({p.name: p.operation for p in closed.places}),
    )


def _instance(place: DraftPlace, cell: Cell, library: Library) -> Instance:
    request = place.refinement
    assert request is not None
    if request.library in request.chain:
        cycle = " -> ".join((*request.chain[request.chain.index(request.library):], request.library))
        raise InputError(f"a cycle in the library: {cycle}", request.file, request.where)
    net = library.get(request.library, request.file, request.where)
    operation = next(op for op in cell.operations if op.name == request.operation)
    if place.owner == SYSTEM:
        _check_params(operation, net, cell)
        bindings = bind_roles(operation, net, cell)
        where = spots(cell)
        context = {"from": where[operation.source], "to": where[operation.target],
                   "operation": operation.name, **dict(operation.params)}
        prefix = operation.name
    else:
        if len(net.roles) != 1:
            raise InputError(
                f"library net {net.name!r} refines a place of one machine, so it needs exactly one role",
                net.file,
            )
        bindings = {net.roles[0].name: place.owner}
        context = request.context_dict
        prefix = place.name
    try:
        return instantiate(net, bindings, context, prefix, request.operation, cell, library,
                           request.chain)
    except InputError as exc:
        if exc.file is not None:
            raise  # a broken library file: its own line says it
        # The library net is fine, this cell's use of it is not: the user's line says it, with the
        # library's line and the chain of nets as context.
        chain = " → ".join((*request.chain, net.name))
        prefix = f"operation {operation.name!r} ({chain}): "
        raise exc.relocated(*operation_where(operation, cell), prefix=prefix) from None


def _check_params(operation: Operation, net: LibraryNet, cell: Cell) -> None:
    """An operation's params are parameters its subtask takes (a typo would be silently unused),
    each of its declared type; the error is at the parameter's own line."""
    known = set(net.param_names) | {name for name, _ in net.defaults}
    params = dict(operation.params)
    file = cell.file or None
    for name, value in operation.params:
        where = operation.where_of(name)
        if name not in known:
            takes = ", ".join(sorted(known)) or "no parameters"
            raise InputError(
                f"operation {operation.name!r}: {net.name!r} has no parameter {name!r} (it takes {takes})",
                file, where, rule="operation-param",
            )
        spec = net.param(name)
        try:
            if spec is not None:
                check_value(name, spec.type, value, cell)
                if spec.meets is not None and spec.meets in params:
                    check_meeting(name, spec.meets, params, cell)
        except InputError as exc:
            raise exc.relocated(file, where, prefix=f"operation {operation.name!r}: ") from None


def _blame(number: int, before: Draft, done: list[tuple[Substitution, str, Instance]],
           guards: Mapping[str, str]) -> None:
    """Redo the step one substitution at a time; raise at the first that breaks the net."""
    draft = before
    last: tuple[Substitution, LevelCheck] | None = None
    for substitution, name, instance in done:
        draft = substitute(draft, name, instance)
        check = check_net(f"step {number}", close(draft).to_net(), guards=guards)
        last = (substitution, check)
        if not check.safe_and_live:
            raise RefinementError(number, substitution, check)
    assert last is not None
    raise RefinementError(number, *last)
