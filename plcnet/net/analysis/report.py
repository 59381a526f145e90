"""`analyse(net)`: every check the paper asks of a net before a cell starts, in one report.

Gates are free inputs. Safe nets are explored under the paper's rule (outputs must be empty) and
are unsafe when some reachable marking has a transition with its inputs marked but a pure output
already marked (the standard rule would put a second token there). P/T nets are explored under
the standard rule and are unsafe when a reachable marking has two tokens in a place.

Guard places (`guards=`, safe nets) are places marked to block on purpose, like a machine's busy
place: a transition a marked guard blocks is a contact, listed in `contacts`, and does
not make the net unsafe. A contact on any other place still does.

A state limit that cuts the search short gives `complete: False`: states, edges and deadlocks
are then lower bounds, properties the part seen cannot decide are None, and the report does not
pass.
"""

from __future__ import annotations

from collections.abc import Collection
from dataclasses import dataclass, field

from plcnet.net.analysis.compiled import CompiledNet
from plcnet.net.analysis.invariants import (
    DEFAULT_ROW_LIMIT,
    Invariant,
    InvariantLimit,
    place_invariants,
    transition_invariants,
)
from plcnet.net.analysis.properties import behaviour
from plcnet.net.analysis.reachability import DEFAULT_STATE_LIMIT, ReachabilityGraph, explore
from plcnet.net.model import Net


@dataclass(frozen=True)
class Unsafe:
    """Firing `transition` after `path` (from the initial marking) puts a second token in `place`.

    `transition` is None when the initial marking itself has two tokens in `place`.
    """

    path: tuple[str, ...]
    transition: str | None
    place: str

    def to_json(self) -> dict:
        return {"path": list(self.path), "transition": self.transition, "place": self.place}


@dataclass(frozen=True)
class Contact:
    """Guard place `place` blocked `count` distinct (marking, transition) pairs; the first found
    is `transition` after `path`. Blocked by design, so not unsafe.
    """

    place: str
    transition: str
    path: tuple[str, ...]
    count: int

    def to_json(self) -> dict:
        return {"place": self.place, "transition": self.transition, "path": list(self.path),
                "count": self.count}


@dataclass(frozen=True)
class Report:
    """The analysis of one net. `graph` holds the arrays for further questions (not in JSON)."""

    net: str
    semantics: str
    places: int
    transitions: int
    states: int
    edges: int
    complete: bool
    state_limit: int
    safe: bool | None
    unsafe: Unsafe | None
    bound: int
    deadlocks: int
    deadlock_path: tuple[str, ...] | None
    live: bool | None
    reversible: bool | None
    dead_transitions: tuple[str, ...] | None
    place_invariants: tuple[Invariant, ...] | None
    transition_invariants: tuple[Invariant, ...] | None
    notes: tuple[str, ...] = ()
    contacts: tuple[Contact, ...] = ()
    graph: ReachabilityGraph | None = field(default=None, compare=False, repr=False)

    @property
    def passed(self) -> bool:
        """Complete, safe, live and free of deadlocks: what `plcnet check` exits 0 for."""
        return bool(self.complete and self.safe and self.live and self.deadlocks == 0)

    def to_json(self) -> dict:
        def invariants(items: tuple[Invariant, ...] | None) -> list | None:
            return None if items is None else [item.to_json() for item in items]

        return {
            "net": self.net,
            "semantics": self.semantics,
            "places": self.places,
            "transitions": self.transitions,
            "states": self.states,
            "edges": self.edges,
            "complete": self.complete,
            "state_limit": self.state_limit,
            "safe": self.safe,
            "unsafe": None if self.unsafe is None else self.unsafe.to_json(),
            "contacts": [c.to_json() for c in self.contacts],
            "bound": self.bound,
            "deadlocks": self.deadlocks,
            "deadlock_path": None if self.deadlock_path is None else list(self.deadlock_path),
            "live": self.live,
            "reversible": self.reversible,
            "dead_transitions": (None if self.dead_transitions is None else list(self.dead_transitions)),
            "place_invariants": invariants(self.place_invariants),
            "transition_invariants": invariants(self.transition_invariants),
            "passed": self.passed,
            "notes": list(self.notes),
        }


def analyse(
    net: Net,
    state_limit: int = DEFAULT_STATE_LIMIT,
    invariants: bool = True,
    invariant_limit: int = DEFAULT_ROW_LIMIT,
    guards: Collection[str] = (),
) -> Report:
    """Reachability graph, safeness, deadlocks, liveness, reversibility and invariants.

    `guards`: places of a safe net whose contacts are blocked by design (see the module).
    """
    compiled = CompiledNet.of(net)
    graph = explore(compiled, state_limit, guards)
    found = behaviour(graph)
    t_names = compiled.transition_names()
    p_names = compiled.place_names()
    notes: list[str] = []
    if not graph.complete:
        notes.append(f"state limit {state_limit} reached: states, edges and deadlocks are lower bounds")
    blocked = [t_names[i] for i in range(compiled.n_transitions) if not compiled.fireable[i]]
    if blocked:
        notes.append("gates contradict each other, never fire: " + ", ".join(blocked))
    unsafe = None
    if graph.overflow is not None:
        o = graph.overflow
        unsafe = Unsafe(
            tuple(t_names[t] for t in graph.path(o.state)) if o.transition is not None else (),
            None if o.transition is None else t_names[o.transition],
            p_names[o.place],
        )
    safe = False if unsafe else (True if graph.complete else None)
    contacts = tuple(
        Contact(p_names[c.place], t_names[c.transition], tuple(t_names[t] for t in graph.path(c.state)),
                c.count)
        for c in graph.contacts
    )
    deadlock_path = None
    if len(found.deadlock_states):
        deadlock_path = tuple(t_names[t] for t in graph.path(int(found.deadlock_states[0])))
    p_invariants = t_invariants = None
    if invariants:
        try:
            p_invariants = place_invariants(compiled, invariant_limit)
        except InvariantLimit as exc:
            notes.append(f"{exc}; not computed")
        try:
            t_invariants = transition_invariants(compiled, invariant_limit)
        except InvariantLimit as exc:
            notes.append(f"{exc}; not computed")
    return Report(
        net=net.name,
        semantics=net.semantics.value,
        places=compiled.n_places,
        transitions=compiled.n_transitions,
        states=graph.states,
        edges=graph.edges,
        complete=graph.complete,
        state_limit=state_limit,
        safe=safe,
        unsafe=unsafe,
        bound=graph.bound(),
        deadlocks=len(found.deadlock_states),
        deadlock_path=deadlock_path,
        live=found.live,
        reversible=found.reversible,
        dead_transitions=(
            None if found.dead_transitions is None else tuple(t_names[t] for t in found.dead_transitions)
        ),
        place_invariants=p_invariants,
        transition_invariants=t_invariants,
        notes=tuple(notes),
        contacts=contacts,
        graph=graph,
    )
