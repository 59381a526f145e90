"""The token game of the paper's axioms (§2), evaluated incrementally as §3 asks.

A PLC scan must cost what changed, not what the net is: re-testing every transition each time a
gate or a place changes makes a large controller slow and its gate events slower still as the net
grows. So, as in the paper's four steps, a change re-evaluates only the transitions that touch it:

- a marking is a Python int, bit i = place i, so a firing is one XOR and a snapshot costs nothing;
- each transition keeps two counters: `blocked` counts what axiom 1 holds against it (an empty
  input place, a marked output-only place, an internal gate that stops it) and `external` what
  axiom 2 holds against it (an external gate that stops it); enabled means `blocked == 0`,
  fireable means both are 0;
- per transition, the counter changes its firing causes are precomputed; per place, the changes
  a token put or taken causes; per signal, the gates it drives. A gate event is O(its gates).

The enabled and fireable sets are kept as sets of transition indices and turned into names only
when asked for. `Firing.marking` is decoded from the marking bits on first use, so a scan allocates
nothing per firing beyond its `Firing`.

Safe nets only: the output-empty rule of axiom 1 and one token a place. A self-loop place (input
and output of the same transition) must be marked and stays marked.
"""

from __future__ import annotations

from collections.abc import Collection, Iterable, Mapping
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any

from plcnet.errors import NetError
from plcnet.net.arbitration import Arbiter
from plcnet.net.model import Command, Net

__all__ = ["Engine", "Firing", "decode_marking"]


def decode_marking(bits: int, names: tuple[str, ...]) -> frozenset[str]:
    """The names of the places whose bits are set (bit i is `names[i]`)."""
    marked = []
    while bits:
        low = bits & -bits
        marked.append(names[low.bit_length() - 1])
        bits ^= low
    return frozenset(marked)


@dataclass(frozen=True)
class Firing:
    """One transition's firing: the places it emptied and marked (net place order), the commands
    of the output arcs of the places it marked, and the marking after it."""

    transition: str
    emptied: tuple[str, ...]
    marked: tuple[str, ...]
    commands: tuple[Command, ...]
    marking_bits: int
    place_names: tuple[str, ...] = field(repr=False, compare=False)

    @cached_property
    def marking(self) -> frozenset[str]:
        """The marked places after the firing."""
        return decode_marking(self.marking_bits, self.place_names)

    def __repr__(self) -> str:
        marking = ",".join(name for name in self.place_names if name in self.marking)
        return f"Firing({self.transition!r} -> {{{marking}}})"


_new = object.__new__


def _firing(template: dict[str, Any], bits: int) -> Firing:
    """A `Firing` from a transition's constant fields and the marking after it.

    Equivalent to `Firing(**template, marking_bits=bits)` at a third of the cost: a scan of a
    large net makes hundreds of these, and the generated frozen `__init__` dominates otherwise.
    """
    firing = _new(Firing)
    fields = firing.__dict__
    fields.update(template)
    fields["marking_bits"] = bits
    return firing


class Engine:
    """A safe net being played: marking, gate signals, and the enabled and fireable sets."""

    def __init__(
        self, net: Net, signals: Mapping[str, bool] | None = None, gates_free: bool = False
    ) -> None:
        if not net.is_ordinary:
            raise NetError(
                "the engine plays safe nets only: arc weights and initial tokens above one "
                "belong to a P/T net",
                where=f"net {net.name}",
            )
        self.net = net
        self.gates_free = gates_free
        self._arbiter = Arbiter(net)
        places = net.places
        self._place_names: tuple[str, ...] = tuple(p.name for p in places)
        self._names: tuple[str, ...] = tuple(t.name for t in net.transitions)
        pindex = net.place_index
        self._signals: dict[str, bool] = {}

        # Masks per transition: pre (must be marked, self-loops included), post, self-loop,
        # output-only (must be empty), flip (what firing toggles), touch (every place it names).
        self._pre: list[int] = []
        self._post: list[int] = []
        self._loop: list[int] = []
        self._out_only: list[int] = []
        self._flip: list[int] = []
        self._touch: list[int] = []
        need_marked: list[list[int]] = [[] for _ in places]
        need_empty: list[list[int]] = [[] for _ in places]
        for j, transition in enumerate(net.transitions):
            pre = sum(1 << pindex[p] for p in transition.input_places)
            post = sum(1 << pindex[p] for p in transition.output_places)
            self._pre.append(pre)
            self._post.append(post)
            self._loop.append(pre & post)
            self._out_only.append(post & ~pre)
            self._flip.append(pre ^ post)
            self._touch.append(pre | post)
            for p in transition.input_places:
                need_marked[pindex[p]].append(j)
            for p in transition.output_places:
                if not pre >> pindex[p] & 1:
                    need_empty[pindex[p]].append(j)

        # Place -> transitions touching it, and the counter changes a token arriving causes.
        self._touching: tuple[frozenset[str], ...] = tuple(
            frozenset(self._names[j] for j in (*need_marked[i], *need_empty[i]))
            for i in range(len(places))
        )
        self._on_mark: tuple[tuple[tuple[int, int], ...], ...] = tuple(
            _net_changes([(j, -1) for j in need_marked[i]] + [(j, 1) for j in need_empty[i]])
            for i in range(len(places))
        )
        self._on_unmark: tuple[tuple[tuple[int, int], ...], ...] = tuple(
            tuple((j, -d) for j, d in changes) for changes in self._on_mark
        )
        # Transition -> the counter changes its own firing causes (emptied and marked places).
        self._on_fire: list[tuple[tuple[int, int], ...]] = []
        self._templates: list[dict[str, Any]] = []
        for j, transition in enumerate(net.transitions):
            changes: list[tuple[int, int]] = []
            emptied, marked = [], []
            for i, place in enumerate(places):
                if self._flip[j] >> i & 1:
                    if self._pre[j] >> i & 1:
                        changes += self._on_unmark[i]
                        emptied.append(place.name)
                    else:
                        changes += self._on_mark[i]
                        marked.append(place)
            self._on_fire.append(_net_changes(changes))
            self._templates.append(
                {
                    "transition": transition.name,
                    "emptied": tuple(emptied),
                    "marked": tuple(p.name for p in marked),
                    "commands": tuple(c for p in marked for c in p.commands),
                    "place_names": self._place_names,
                }
            )

        # Signal -> its gates as (transition, internal, reads-blocking-when), and who it gates.
        self._gates: dict[str, list[tuple[int, bool, bool]]] = {}
        if not gates_free:
            for j, transition in enumerate(net.transitions):
                for gate in transition.gates:
                    entry = (j, gate.kind.internal, not gate.kind.permissive)
                    self._gates.setdefault(gate.signal, []).append(entry)
        self._gated: dict[str, frozenset[str]] = {
            signal: frozenset(self._names[j] for j, _, _ in gates)
            for signal, gates in self._gates.items()
        }

        self._marking = sum(1 << pindex[p] for p in net.initial_marking)
        for name, value in (signals or {}).items():
            self._signals[name] = bool(value)
        self._blocked: list[int] = []
        self._external: list[int] = []
        self._enabled: set[int] = set()
        self._fireable: set[int] = set()
        self._evaluate_all()

    # -- reading ---------------------------------------------------------------------------

    @property
    def marking_bits(self) -> int:
        """The marking as a bitset: bit i set when `net.places[i]` holds a token."""
        return self._marking

    @property
    def marking(self) -> frozenset[str]:
        return decode_marking(self._marking, self._place_names)

    @property
    def enabled(self) -> frozenset[str]:
        """Transitions enabled by axiom 1."""
        return frozenset(self._names[j] for j in self._enabled)

    @property
    def fireable(self) -> frozenset[str]:
        """Enabled transitions that axiom 2 also lets fire."""
        return frozenset(self._names[j] for j in self._fireable)

    def is_enabled(self, name: str) -> bool:
        return self._index(name) in self._enabled

    def is_fireable(self, name: str) -> bool:
        return self._index(name) in self._fireable

    def signal(self, name: str) -> bool:
        """The signal's value in the input image; a signal never set reads 0."""
        return self._signals.get(name, False)

    def places_in_order(self, marking: Iterable[str]) -> list[str]:
        """The given places sorted in net order (how markings are printed)."""
        marked = set(marking)
        return [name for name in self._place_names if name in marked]

    def why_not(self, name: str) -> tuple[str, ...]:
        """Why the transition is not fireable now, one reason per broken condition."""
        j = self._index(name)
        transition = self.net.transitions[j]
        reasons = []
        for i, place in enumerate(self._place_names):
            if self._pre[j] >> i & 1 and not self._marking >> i & 1:
                reasons.append(f"input place {place!r} is empty")
            elif self._out_only[j] >> i & 1 and self._marking >> i & 1:
                reasons.append(f"output place {place!r} is marked")
        if not self.gates_free:
            for gate in transition.gates:
                value = self.signal(gate.signal)
                if not gate.allows(value):
                    reasons.append(f"{gate.kind.value} gate {gate.signal!r} reads {int(value)}")
        return tuple(reasons)

    def format_marking(self, marking: Iterable[str] | None = None) -> str:
        """`{1,8,9}`: the marked places in net order."""
        return "{" + ",".join(self.places_in_order(self.marking if marking is None else marking)) + "}"

    # -- input image -----------------------------------------------------------------------

    def set_signal(self, name: str, value: bool) -> frozenset[str]:
        """Change one signal; returns the transitions re-evaluated (those it gates, if it changed)."""
        value = bool(value)
        if self._signals.get(name, False) is value:
            self._signals[name] = value
            return frozenset()
        self._signals[name] = value
        gates = self._gates.get(name)
        if not gates:
            return frozenset()
        for j, internal, blocks_when in gates:
            change = 1 if value is blocks_when else -1
            if internal:
                self._bump_blocked(j, change)
            else:
                self._bump_external(j, change)
        return self._gated[name]

    def set_signals(self, signals: Mapping[str, bool]) -> frozenset[str]:
        """Change several signals; returns every transition re-evaluated."""
        touched: set[str] = set()
        for name, value in signals.items():
            touched |= self.set_signal(name, value)
        return frozenset(touched)

    # -- marking changes -------------------------------------------------------------------

    def put(self, place: str) -> frozenset[str]:
        """Put a token in an empty place (a coordinator's external change); returns the
        transitions re-evaluated."""
        i = self._place(place)
        if self._marking >> i & 1:
            raise NetError(
                f"place {place!r} is already marked: the marking never holds two tokens in a place",
                where=f"net {self.net.name}",
            )
        self._marking |= 1 << i
        self._apply(self._on_mark[i])
        return self._touching[i]

    def take(self, place: str) -> frozenset[str]:
        """Take the token from a marked place; returns the transitions re-evaluated."""
        i = self._place(place)
        if not self._marking >> i & 1:
            raise NetError(f"place {place!r} holds no token to take", where=f"net {self.net.name}")
        self._marking &= ~(1 << i)
        self._apply(self._on_unmark[i])
        return self._touching[i]

    # -- firing ----------------------------------------------------------------------------

    def fire(self, name: str) -> Firing:
        """Fire one fireable transition (axiom 3); anything else is a `NetError` saying why."""
        j = self._index(name)
        if j not in self._fireable:
            raise NetError(
                f"transition {name!r} is not fireable in marking {self.format_marking()}: "
                + "; ".join(self.why_not(name)),
                where=f"net {self.net.name}",
            )
        self._marking ^= self._flip[j]
        self._apply(self._on_fire[j])
        self._arbiter.fired(j)
        return _firing(self._templates[j], self._marking)

    def choose(self, candidates: Iterable[str]) -> str | None:
        """The arbitration decision alone: which of `candidates` the net's rules prefer."""
        winner = self._arbiter.choose(self._index(name) for name in candidates)
        return None if winner is None else self._names[winner]

    def scan(self, exclude: Collection[str] = (), reserved: Collection[str] = ()) -> list[Firing]:
        """One PLC scan step: fire a maximal set of transitions, fireable at the start of the
        scan, that share no place, preferred in arbitration order.

        A place marked in this scan is touched by the transition that marked it, so nothing
        else consumes it before the next scan (a token moves one step a scan). `exclude` names
        transitions that must not fire here (global ones waiting for the coordinator);
        `reserved` ones do not fire either and also hold their places, so no conflicting
        transition takes their tokens while the coordinator decides. The firings are returned
        in the order they fire, an interleaving: each is fireable after the ones before it.
        """
        fireable = self._fireable
        if not fireable:
            return []
        candidates = sorted(fireable, key=self._arbiter.rank.__getitem__)
        skip = {self._index(name) for name in exclude}
        used = 0
        for name in reserved:
            j = self._index(name)
            skip.add(j)
            used |= self._touch[j]
        touch, flip, on_fire, templates = self._touch, self._flip, self._on_fire, self._templates
        blocked, external, enabled = self._blocked, self._external, self._enabled
        marking = self._marking
        firings: list[Firing] = []
        fired: list[int] = []
        for j in candidates:
            if skip and j in skip:
                continue
            places = touch[j]
            if places & used:
                continue
            used |= places
            marking ^= flip[j]
            for t, change in on_fire[j]:
                count = blocked[t] + change
                blocked[t] = count
                if count == 0:
                    enabled.add(t)
                    if not external[t]:
                        fireable.add(t)
                elif count == change:
                    enabled.discard(t)
                    fireable.discard(t)
            firings.append(_firing(templates[j], marking))
            fired.append(j)
        self._marking = marking
        if self._arbiter.rotates:
            self._arbiter.scan_fired(fired)
        return firings

    # -- internals -------------------------------------------------------------------------

    def _evaluate_all(self) -> None:
        """Axioms 1 and 2 for every transition, from scratch (construction only)."""
        marking = self._marking
        self._blocked = []
        self._external = []
        for j, transition in enumerate(self.net.transitions):
            blocked = (~marking & self._pre[j]).bit_count() + (marking & self._out_only[j]).bit_count()
            external = 0
            if not self.gates_free:
                for gate in transition.gates:
                    if not gate.allows(self.signal(gate.signal)):
                        if gate.kind.internal:
                            blocked += 1
                        else:
                            external += 1
            self._blocked.append(blocked)
            self._external.append(external)
        self._enabled = {j for j, b in enumerate(self._blocked) if not b}
        self._fireable = {j for j in self._enabled if not self._external[j]}

    def _apply(self, changes: tuple[tuple[int, int], ...]) -> None:
        for j, change in changes:
            self._bump_blocked(j, change)

    def _bump_blocked(self, j: int, change: int) -> None:
        count = self._blocked[j] + change
        self._blocked[j] = count
        if count == 0:
            self._enabled.add(j)
            if not self._external[j]:
                self._fireable.add(j)
        elif count == change:
            self._enabled.discard(j)
            self._fireable.discard(j)

    def _bump_external(self, j: int, change: int) -> None:
        count = self._external[j] + change
        self._external[j] = count
        if self._blocked[j]:
            return
        if count == 0:
            self._fireable.add(j)
        elif count == change:
            self._fireable.discard(j)

    def _index(self, name: str) -> int:
        try:
            return self.net.transition_index[name]
        except KeyError:
            raise NetError(f"unknown transition {name!r}", where=f"net {self.net.name}") from None

    def _place(self, name: str) -> int:
        try:
            return self.net.place_index[name]
        except KeyError:
            raise NetError(f"unknown place {name!r}", where=f"net {self.net.name}") from None


def _net_changes(changes: Iterable[tuple[int, int]]) -> tuple[tuple[int, int], ...]:
    """Sum counter changes per transition, dropping those that cancel, in first-seen order."""
    total: dict[int, int] = {}
    for j, change in changes:
        total[j] = total.get(j, 0) + change
    return tuple((j, change) for j, change in total.items() if change)
