"""The extended Petri net of the paper (§2): places, transitions, gate arcs and output arcs.

A `Net` is an immutable value. Names are strings (the paper's numbered nets use "1", "2", ...).
Arc weights and initial markings above one exist only for P/T nets imported from other tools;
the nets plcnet designs and runs are safe (every weight 1, at most one token per place).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from enum import Enum
from functools import cached_property
from typing import Any

from plcnet.errors import NetError

# Tokens in a place, an arc's weight: what the analysis' int64 arrays hold with room to add.
MAX_COUNT = 2**31 - 1


class GateKind(Enum):
    """The four gate arcs of §2: permissive or inhibitive, internal (enabling) or external (firing)."""

    INTERNAL_PERMISSIVE = "internal-permissive"
    INTERNAL_INHIBITIVE = "internal-inhibitive"
    EXTERNAL_PERMISSIVE = "external-permissive"
    EXTERNAL_INHIBITIVE = "external-inhibitive"

    @property
    def internal(self) -> bool:
        return self in (GateKind.INTERNAL_PERMISSIVE, GateKind.INTERNAL_INHIBITIVE)

    @property
    def permissive(self) -> bool:
        return self in (GateKind.INTERNAL_PERMISSIVE, GateKind.EXTERNAL_PERMISSIVE)


@dataclass(frozen=True)
class Gate:
    """A gate arc binding a transition to a named status signal."""

    signal: str
    kind: GateKind = GateKind.INTERNAL_PERMISSIVE

    def allows(self, value: bool) -> bool:
        """True when this gate does not stop its transition for the given signal value."""
        return value if self.kind.permissive else not value


@dataclass(frozen=True)
class Command:
    """What an output arc sends when a token enters its place: machine, subtask code, parameters."""

    machine: str
    code: str
    params: tuple[tuple[str, Any], ...] = ()

    @staticmethod
    def of(machine: str, code: str, params: Mapping[str, Any] | None = None) -> Command:
        return Command(machine, code, tuple(sorted((params or {}).items())))

    @property
    def param_dict(self) -> dict[str, Any]:
        return dict(self.params)


@dataclass(frozen=True)
class Place:
    """A condition. `tokens` is the initial marking; `commands` are its output arcs."""

    name: str
    tokens: int = 0
    label: str = ""
    commands: tuple[Command, ...] = ()


@dataclass(frozen=True)
class Arc:
    """A weighted arc between a place and a transition (weight 1 in every safe net)."""

    place: str
    weight: int = 1


@dataclass(frozen=True)
class Transition:
    """An event: input and output arcs, gate arcs and a priority for arbitration."""

    name: str
    inputs: tuple[Arc, ...] = ()
    outputs: tuple[Arc, ...] = ()
    gates: tuple[Gate, ...] = ()
    priority: int = 0
    label: str = ""

    @property
    def input_places(self) -> tuple[str, ...]:
        return tuple(arc.place for arc in self.inputs)

    @property
    def output_places(self) -> tuple[str, ...]:
        return tuple(arc.place for arc in self.outputs)

    @property
    def is_source(self) -> bool:
        return not self.inputs

    @property
    def is_sink(self) -> bool:
        return not self.outputs


class Arbitration(Enum):
    """How a conflict set picks one transition among several enabled ones."""

    ORDER = "order"  # the first in the listed order
    PRIORITY = "priority"  # the highest `Transition.priority`, ties by listed order
    ROTATION = "rotation"  # fair: the one after the one that fired last, cyclically


@dataclass(frozen=True)
class ConflictRule:
    """An arbitration rule for a named set of transitions that compete for places."""

    transitions: tuple[str, ...]
    rule: Arbitration = Arbitration.ORDER


class Semantics(Enum):
    """The firing rule the net is meant for."""

    SAFE = "safe"  # the paper's axioms: output places must be empty
    PT = "pt"  # standard place/transition nets with weights (imported nets)


@dataclass(frozen=True)
class Net:
    """An immutable extended Petri net. Construct with `Net.build` to have it validated."""

    name: str
    places: tuple[Place, ...]
    transitions: tuple[Transition, ...]
    arbitration: tuple[ConflictRule, ...] = ()
    semantics: Semantics = Semantics.SAFE
    label: str = ""

    @staticmethod
    def build(
        name: str,
        places: Iterable[Place],
        transitions: Iterable[Transition],
        arbitration: Iterable[ConflictRule] = (),
        semantics: Semantics = Semantics.SAFE,
        label: str = "",
    ) -> Net:
        net = Net(name, tuple(places), tuple(transitions), tuple(arbitration), semantics, label)
        net.validate()
        return net

    def validate(self) -> None:
        """Raise `NetError` naming the first broken rule: unknown or duplicate names, bad weights."""
        seen: set[str] = set()
        for place in self.places:
            if place.name in seen:
                raise NetError(f"duplicate place {place.name!r}", where=f"place {place.name}")
            seen.add(place.name)
            if place.tokens < 0:
                raise NetError("negative initial marking", where=f"place {place.name}")
            if place.tokens > MAX_COUNT:
                raise NetError(f"{place.tokens} tokens: at most {MAX_COUNT} in a place",
                               where=f"place {place.name}")
            if self.semantics is Semantics.SAFE and place.tokens > 1:
                raise NetError(
                    f"{place.tokens} tokens in a safe net: a place holds at most one",
                    where=f"place {place.name}",
                )
        names: set[str] = set()
        for transition in self.transitions:
            where = f"transition {transition.name}"
            if transition.name in names:
                raise NetError(f"duplicate transition {transition.name!r}", where=where)
            names.add(transition.name)
            for side in (transition.inputs, transition.outputs):
                arc_places = [arc.place for arc in side]
                if len(set(arc_places)) != len(arc_places):
                    raise NetError("the same place twice on one side", where=where)
                for arc in side:
                    if arc.place not in seen:
                        raise NetError(f"unknown place {arc.place!r}", where=where)
                    if not 1 <= arc.weight <= MAX_COUNT:
                        raise NetError(f"arc weight {arc.weight} to {arc.place!r} (1 to {MAX_COUNT})",
                                       where=where)
                    if self.semantics is Semantics.SAFE and arc.weight != 1:
                        raise NetError(
                            f"arc weight {arc.weight} to {arc.place!r} in a safe net", where=where
                        )
        for rule in self.arbitration:
            for name in rule.transitions:
                if name not in names:
                    raise NetError(f"unknown transition {name!r} in an arbitration rule")

    @cached_property
    def place_index(self) -> dict[str, int]:
        return {place.name: i for i, place in enumerate(self.places)}

    @cached_property
    def transition_index(self) -> dict[str, int]:
        return {transition.name: i for i, transition in enumerate(self.transitions)}

    def place(self, name: str) -> Place:
        try:
            return self.places[self.place_index[name]]
        except KeyError:
            raise NetError(f"unknown place {name!r}", where=f"net {self.name}") from None

    def transition(self, name: str) -> Transition:
        try:
            return self.transitions[self.transition_index[name]]
        except KeyError:
            raise NetError(f"unknown transition {name!r}", where=f"net {self.name}") from None

    @property
    def initial_marking(self) -> frozenset[str]:
        """The marked places (for P/T nets: the places with at least one token)."""
        return frozenset(place.name for place in self.places if place.tokens)

    @property
    def initial_tokens(self) -> dict[str, int]:
        return {place.name: place.tokens for place in self.places if place.tokens}

    @property
    def is_ordinary(self) -> bool:
        """Every arc weight is 1 and no place starts with more than one token."""
        return all(p.tokens <= 1 for p in self.places) and all(
            arc.weight == 1 for t in self.transitions for arc in (*t.inputs, *t.outputs)
        )

    @property
    def signals(self) -> tuple[str, ...]:
        """Every gate signal, in first-use order."""
        return tuple(dict.fromkeys(g.signal for t in self.transitions for g in t.gates))

    def with_marking(self, marked: Iterable[str]) -> Net:
        """The same net with another initial marking (safe nets)."""
        marked = frozenset(marked)
        for name in marked:
            self.place(name)
        places = tuple(
            Place(p.name, 1 if p.name in marked else 0, p.label, p.commands) for p in self.places
        )
        return Net(self.name, places, self.transitions, self.arbitration, self.semantics, self.label)
