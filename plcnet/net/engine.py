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

Transitions are numbered internally in arbitration order (see `plcnet.net.arbitration`), and the
enabled and fireable sets are sets of those numbers, turned into names only when asked for.
`Firing.marking` is decoded from the marking bits on first use, so a scan allocates nothing per
firing beyond its `Firing`.

Safe nets only: the output-empty rule of axiom 1 and one token a place. A self-loop place (input
and output of the same transition) must be marked and stays marked.
"""

from __future__ import annotations

from collections.abc import Collection, Iterable, Mapping
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any

from plcnet.errors import EngineError, NetError
from plcnet.net.arbitration import Arbiter
from plcnet.net.model import Command, Net, Place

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

    def __init__(self, net: Net, signals: Mapping[str, bool] | None = None, gates_free: bool = False) -> None:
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
        pindex = net.place_index
        # Transition number k is net.transitions[order[k]] (arbitration order).
        transitions = [net.transitions[j] for j in self._arbiter.order]
        self._transitions = transitions
        self._names: tuple[str, ...] = tuple(t.name for t in transitions)
        self._number: dict[str, int] = {name: k for k, name in enumerate(self._names)}
        self._place_names: tuple[str, ...] = tuple(p.name for p in places)

        # Masks per transition: `pre` input places (self-loops included: they must be marked),
        # `out_only` output places that are not inputs (they must be empty), `touch` every place
        # it names, `flip` what firing toggles (inputs emptied, output-only places marked).
        self._pre: list[int] = []
        self._out_only: list[int] = []
        self._loop: list[int] = []
        self._touch: list[int] = []
        self._flip: list[int] = []
        needs_marked: list[list[int]] = [[] for _ in places]
        needs_empty: list[list[int]] = [[] for _ in places]
        for k, transition in enumerate(transitions):
            pre = sum(1 << pindex[p] for p in transition.input_places)
            post = sum(1 << pindex[p] for p in transition.output_places)
            self._pre.append(pre)
            self._out_only.append(post & ~pre)
            self._loop.append(pre & post)
            self._touch.append(pre | post)
            self._flip.append(pre ^ post)
            for p in transition.input_places:
                needs_marked[pindex[p]].append(k)
            for p in transition.output_places:
                if not pre >> pindex[p] & 1:
                    needs_empty[pindex[p]].append(k)

        # Place -> the transitions touching it, and the counter changes a token arriving causes
        # (a token leaving causes the opposite ones).
        self._touching: tuple[frozenset[str], ...] = tuple(
            frozenset(self._names[k] for k in (*needs_marked[i], *needs_empty[i])) for i in range(len(places))
        )
        on_mark = [
            [(k, -1) for k in needs_marked[i]] + [(k, 1) for k in needs_empty[i]] for i in range(len(places))
        ]
        self._on_mark = [_split(changes) for changes in on_mark]
        self._on_unmark = [(up, down) for down, up in self._on_mark]
        # Transition -> the counter changes its own firing causes (as transitions whose counter
        # goes down by one and up by one, repeated for larger steps), and its Firing's fields.
        self._down: list[tuple[int, ...]] = []
        self._up: list[tuple[int, ...]] = []
        self._templates: list[dict[str, Any]] = []
        for k, transition in enumerate(transitions):
            changes: list[tuple[int, int]] = []
            emptied: list[Place] = []
            marked: list[Place] = []
            for i, place in enumerate(places):
                if self._flip[k] >> i & 1:
                    if self._pre[k] >> i & 1:
                        changes += [(t, -change) for t, change in on_mark[i]]
                        emptied.append(place)
                    else:
                        changes += on_mark[i]
                        marked.append(place)
            down, up = _split(changes)
            self._down.append(down)
            self._up.append(up)
            self._templates.append(
                {
                    "transition": transition.name,
                    "emptied": tuple(p.name for p in emptied),
                    "marked": tuple(p.name for p in marked),
                    "commands": tuple(c for p in marked for c in p.commands),
                    "place_names": self._place_names,
                }
            )

        # Signal -> its gates as (transition, internal, the value that stops it), and who it gates.
        self._gates: dict[str, list[tuple[int, bool, bool]]] = {}
        if not gates_free:
            for k, transition in enumerate(transitions):
                for gate in transition.gates:
                    entry = (k, gate.kind.internal, not gate.kind.permissive)
                    self._gates.setdefault(gate.signal, []).append(entry)
        self._gated: dict[str, frozenset[str]] = {
            signal: frozenset(self._names[k] for k, _, _ in gates) for signal, gates in self._gates.items()
        }
        self._signals: dict[str, bool] = {name: bool(value) for name, value in (signals or {}).items()}
        self._marking = sum(1 << pindex[p] for p in net.initial_marking)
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
        return frozenset(self._names[k] for k in self._enabled)

    @property
    def fireable(self) -> frozenset[str]:
        """Enabled transitions that axiom 2 also lets fire."""
        return frozenset(self._names[k] for k in self._fireable)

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

    def format_marking(self, marking: Iterable[str] | None = None) -> str:
        """`{1,8,9}`: the marked places in net order."""
        shown = self.places_in_order(self.marking if marking is None else marking)
        return "{" + ",".join(shown) + "}"

    def why_not(self, name: str) -> tuple[str, ...]:
        """Why the transition is not fireable now, one reason per broken condition."""
        k = self._index(name)
        reasons = []
        for i, place in enumerate(self._place_names):
            if self._pre[k] >> i & 1 and not self._marking >> i & 1:
                role = "self-loop" if self._loop[k] >> i & 1 else "input"
                reasons.append(f"{role} place {place!r} is empty")
            elif self._out_only[k] >> i & 1 and self._marking >> i & 1:
                reasons.append(f"output place {place!r} is marked")
        if not self.gates_free:
            for gate in self._transitions[k].gates:
                value = self.signal(gate.signal)
                if not gate.allows(value):
                    reasons.append(f"{gate.kind.value} gate {gate.signal!r} reads {int(value)}")
        return tuple(reasons)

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
        for k, internal, stopping in gates:
            change = 1 if value is stopping else -1
            if internal:
                self._bump_blocked(k, change)
            else:
                self._bump_external(k, change)
        return self._gated[name]

    def set_signals(self, signals: Mapping[str, bool]) -> frozenset[str]:
        """Change several signals; returns every transition re-evaluated."""
        touched: set[str] = set()
        for name, value in signals.items():
            touched |= self.set_signal(name, value)
        return frozenset(touched)

    # -- retained state --------------------------------------------------------------------

    @property
    def arbitration_state(self) -> tuple[int, ...]:
        """What the arbitration remembers (each rotation's last winner); with the marking, all
        a restarted controller needs to go on exactly as before."""
        return self._arbiter.winners

    def restore(self, marking: Iterable[str], arbitration: Iterable[int] = ()) -> None:
        """Continue from a retained marking and arbitration state (gate signals stay as they are:
        they are inputs, read again from the bus)."""
        bits = 0
        for place in marking:
            bits |= 1 << self._place(place)
        arbitration = tuple(arbitration)
        if arbitration or self._arbiter.winners:
            self._arbiter.restore(arbitration)
        self._marking = bits
        self._evaluate_all()

    # -- marking changes -------------------------------------------------------------------

    def put(self, place: str) -> frozenset[str]:
        """Put a token in an empty place (a coordinator's external change); returns the
        transitions re-evaluated."""
        i = self._place(place)
        if self._marking >> i & 1:
            raise EngineError(
                f"net {self.net.name}: place {place!r} is already marked: the marking never holds "
                "two tokens in a place"
            )
        self._marking |= 1 << i
        self._apply(*self._on_mark[i])
        return self._touching[i]

    def take(self, place: str) -> frozenset[str]:
        """Take the token from a marked place; returns the transitions re-evaluated."""
        i = self._place(place)
        if not self._marking >> i & 1:
            raise EngineError(f"net {self.net.name}: place {place!r} holds no token to take")
        self._marking &= ~(1 << i)
        self._apply(*self._on_unmark[i])
        return self._touching[i]

    # -- firing ----------------------------------------------------------------------------

    def fire(self, name: str) -> Firing:
        """Fire one fireable transition (axiom 3); anything else is an `EngineError` saying why
        (ask `is_fireable` first: firing what is not fireable is the caller's bug)."""
        k = self._index(name)
        if k not in self._fireable:
            raise EngineError(
                f"net {self.net.name}: transition {name!r} is not fireable in marking "
                f"{self.format_marking()}: " + "; ".join(self.why_not(name))
            )
        self._marking ^= self._flip[k]
        self._apply(self._down[k], self._up[k])
        self._arbiter.fired(k)
        return _firing(self._templates[k], self._marking)

    def fire_promised(self, name: str) -> Firing:
        """Fire a transition whose places allow it (axiom 1's place conditions), whatever its gates
        read now: a part of a global transition that was reported enabled and reserved, whose
        gates may have moved before the decision came (firing only some parts would be worse).
        Places that do not allow it are an `EngineError`: a broken reservation."""
        k = self._index(name)
        marking = self._marking
        if marking & self._pre[k] != self._pre[k] or marking & self._out_only[k]:
            inputs = set(self._transitions[k].input_places)
            missing = sorted(p for p in inputs if p not in self.marking)
            occupied = sorted(p for p in self._transitions[k].output_places
                              if p not in inputs and p in self.marking)
            raise EngineError(
                f"net {self.net.name}: promised part {name!r} lost its places: empty {missing}, "
                f"marked {occupied}"
            )
        self._marking ^= self._flip[k]
        self._apply(self._down[k], self._up[k])
        self._arbiter.fired(k)
        return _firing(self._templates[k], self._marking)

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
        arbiter = self._arbiter
        candidates = sorted(fireable, key=arbiter.rank.__getitem__) if arbiter.rotates else sorted(fireable)
        used = 0
        if exclude or reserved:
            skip = {self._index(name) for name in exclude}
            for name in reserved:
                k = self._index(name)
                skip.add(k)
                used |= self._touch[k]
            candidates = [k for k in candidates if k not in skip]
        touch, flip, downs, ups = self._touch, self._flip, self._down, self._up
        templates = self._templates
        blocked, external, enabled = self._blocked, self._external, self._enabled
        marking = self._marking
        firings: list[Firing] = []
        append = firings.append
        for k in candidates:
            places = touch[k]
            if places & used:
                continue
            used |= places
            marking ^= flip[k]
            # _apply(downs[k], ups[k]), inlined like the rest of this loop: the hot path.
            for t in downs[k]:
                count = blocked[t] - 1
                blocked[t] = count
                if not count:
                    enabled.add(t)
                    if not external[t]:
                        fireable.add(t)
            for t in ups[k]:
                count = blocked[t]
                blocked[t] = count + 1
                if not count:
                    enabled.discard(t)
                    fireable.discard(t)
            # _firing(templates[k], marking), inlined.
            firing = _new(Firing)
            fields = firing.__dict__
            fields.update(templates[k])
            fields["marking_bits"] = marking
            append(firing)
        self._marking = marking
        if arbiter.rotates:
            number = self._number
            arbiter.scan_fired(number[f.transition] for f in firings)
        return firings

    # -- internals -------------------------------------------------------------------------

    def _evaluate_all(self) -> None:
        """Axioms 1 and 2 for every transition, from scratch (construction only)."""
        marking = self._marking
        self._blocked: list[int] = []
        self._external: list[int] = []
        for k, transition in enumerate(self._transitions):
            blocked = (~marking & self._pre[k]).bit_count() + (marking & self._out_only[k]).bit_count()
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
        self._enabled: set[int] = {k for k, b in enumerate(self._blocked) if not b}
        self._fireable: set[int] = {k for k in self._enabled if not self._external[k]}

    def _apply(self, down: tuple[int, ...], up: tuple[int, ...]) -> None:
        for k in down:
            self._bump_blocked(k, -1)
        for k in up:
            self._bump_blocked(k, 1)

    def _bump_blocked(self, k: int, change: int) -> None:
        count = self._blocked[k] + change
        self._blocked[k] = count
        if count == 0:
            self._enabled.add(k)
            if not self._external[k]:
                self._fireable.add(k)
        elif count == change:  # it was 0
            self._enabled.discard(k)
            self._fireable.discard(k)

    def _bump_external(self, k: int, change: int) -> None:
        count = self._external[k] + change
        self._external[k] = count
        if self._blocked[k]:
            return
        if count == 0:
            self._fireable.add(k)
        elif count == change:  # it was 0
            self._fireable.discard(k)

    def _index(self, name: str) -> int:
        try:
            return self._number[name]
        except KeyError:
            raise NetError(f"unknown transition {name!r}", where=f"net {self.net.name}") from None

    def _place(self, name: str) -> int:
        try:
            return self.net.place_index[name]
        except KeyError:
            raise NetError(f"unknown place {name!r}", where=f"net {self.net.name}") from None


def _split(changes: Iterable[tuple[int, int]]) -> tuple[tuple[int, ...], tuple[int, ...]]:
    """Sum counter changes per transition (dropping those that cancel) and list the transitions
    going down and up, one entry per unit of change."""
    total: dict[int, int] = {}
    for k, change in changes:
        total[k] = total.get(k, 0) + change
    down = tuple(k for k, change in total.items() for _ in range(-change))
    up = tuple(k for k, change in total.items() for _ in range(change))
    return down, up
