"""Property: the engine's incremental enabled and fireable sets equal a full re-evaluation.

Random safe nets (self-loops, sources, sinks, gates of all four kinds, arbitration rules, random
initial marking) and random sequences of gate changes, firings, scans, puts and takes. The
reference below is written from the paper's axioms alone, on frozensets of place names, and keeps
its own marking; after every operation the engine must agree with it.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from hypothesis import given, settings
from hypothesis import strategies as st

from plcnet.errors import EngineError
from plcnet.net.engine import Engine
from plcnet.net.model import Arbitration, Arc, ConflictRule, Gate, GateKind, Net, Place, Transition

SIGNALS = ("s0", "s1", "s2")


@dataclass
class Reference:
    """The axioms of §2, evaluated from scratch every time."""

    net: Net
    marking: set[str]
    signals: dict[str, bool] = field(default_factory=dict)
    gates_free: bool = False

    def places_allow(self, t: Transition) -> bool:
        inputs, outputs = set(t.input_places), set(t.output_places)
        return inputs <= self.marking and not (outputs - inputs) & self.marking

    def gates_allow(self, t: Transition, internal: bool) -> bool:
        if self.gates_free:
            return True
        for gate in t.gates:
            if gate.kind.internal is not internal:
                continue
            value = self.signals.get(gate.signal, False)
            if gate.kind.permissive and not value:
                return False
            if not gate.kind.permissive and value:
                return False
        return True

    def enabled(self) -> set[str]:
        return {t.name for t in self.net.transitions if self.places_allow(t) and self.gates_allow(t, True)}

    def fireable(self) -> set[str]:
        enabled = self.enabled()
        return {t.name for t in self.net.transitions if t.name in enabled and self.gates_allow(t, False)}

    def fire(self, name: str) -> None:
        t = self.net.transition(name)
        assert name in self.fireable()
        self.marking -= set(t.input_places)
        self.marking |= set(t.output_places)


@st.composite
def nets(draw: st.DrawFn) -> Net:
    n_places = draw(st.integers(1, 7))
    places = [f"p{i}" for i in range(n_places)]
    subsets = st.lists(st.sampled_from(places), unique=True, max_size=3)
    transitions = []
    for k in range(draw(st.integers(1, 7))):
        gates = draw(
            st.lists(st.builds(Gate, st.sampled_from(SIGNALS), st.sampled_from(list(GateKind))), max_size=2)
        )
        transitions.append(
            Transition(
                f"t{k}",
                tuple(map(Arc, draw(subsets))),
                tuple(map(Arc, draw(subsets))),
                tuple(gates),
                draw(st.integers(0, 2)),
            )
        )
    names = [t.name for t in transitions]
    rules = draw(
        st.lists(
            st.builds(
                ConflictRule,
                st.lists(st.sampled_from(names), unique=True, min_size=1).map(tuple),
                st.sampled_from(list(Arbitration)),
            ),
            max_size=2,
        )
    )
    marked = draw(st.sets(st.sampled_from(places)))
    return Net.build("random", [Place(p, int(p in marked)) for p in places], transitions, rules)


def operations(net: Net) -> st.SearchStrategy:
    names = [t.name for t in net.transitions]
    places = [p.name for p in net.places]
    return st.lists(
        st.one_of(
            st.tuples(st.just("signal"), st.sampled_from(SIGNALS), st.booleans()),
            st.tuples(st.just("fire"), st.sampled_from(names)),
            st.tuples(st.just("scan"), st.lists(st.sampled_from(names), unique=True, max_size=2)),
            st.tuples(st.just("put"), st.sampled_from(places)),
            st.tuples(st.just("take"), st.sampled_from(places)),
        ),
        max_size=25,
    )


def check_scan(engine: Engine, ref: Reference, exclude: list[str]) -> None:
    """The scan's firings: fireable at its start, not excluded, pairwise sharing no place,
    maximal, and an interleaving the axioms accept one firing at a time."""
    at_start = ref.fireable()
    firings = engine.scan(exclude=exclude)
    fired = [f.transition for f in firings]
    touched: set[str] = set()
    for name in fired:
        t = ref.net.transition(name)
        places = {*t.input_places, *t.output_places}
        assert name in at_start and name not in exclude
        assert not places & touched, f"{name} shares a place with an earlier firing of the scan"
        touched |= places
    for name in at_start - set(fired) - set(exclude):
        t = ref.net.transition(name)
        assert {*t.input_places, *t.output_places} & touched, f"{name} could have fired too"
    for firing in firings:
        ref.fire(firing.transition)
        assert firing.marking == ref.marking


def agree(engine: Engine, ref: Reference) -> None:
    assert engine.marking == ref.marking
    assert engine.enabled == ref.enabled()
    assert engine.fireable == ref.fireable()
    for name in SIGNALS:
        assert engine.signal(name) is ref.signals.get(name, False)


@settings(max_examples=300, deadline=None)
@given(data=st.data())
def test_incremental_sets_equal_a_full_re_evaluation(data: st.DataObject) -> None:
    net = data.draw(nets(), label="net")
    signals = data.draw(st.dictionaries(st.sampled_from(SIGNALS), st.booleans()), label="signals")
    gates_free = data.draw(st.sampled_from([False, False, True]), label="gates_free")
    engine = Engine(net, signals, gates_free=gates_free)
    ref = Reference(net, set(net.initial_marking), dict(signals), gates_free)
    agree(engine, ref)
    for op in data.draw(operations(net), label="operations"):
        kind = op[0]
        if kind == "signal":
            _, name, value = op
            changed = ref.signals.get(name, False) is not value
            ref.signals[name] = value
            gated = {t.name for t in net.transitions if any(g.signal == name for g in t.gates)}
            assert engine.set_signal(name, value) == (gated if changed and not gates_free else set())
        elif kind == "fire":
            name = op[1]
            if name in ref.fireable():
                firing = engine.fire(name)
                t = net.transition(name)
                ref.fire(name)
                assert firing.marking == ref.marking
                assert set(firing.emptied) == set(t.input_places) - set(t.output_places)
                assert set(firing.marked) == set(t.output_places) - set(t.input_places)
            else:
                try:
                    engine.fire(name)
                except EngineError as exc:
                    assert name in str(exc)
                else:
                    raise AssertionError(f"{name} fired though the axioms forbid it")
        elif kind == "scan":
            check_scan(engine, ref, op[1])
        elif kind == "put":
            place = op[1]
            if place in ref.marking:
                try:
                    engine.put(place)
                except EngineError as exc:
                    assert place in str(exc)
                else:
                    raise AssertionError("a second token was put in a place")
            else:
                engine.put(place)
                ref.marking.add(place)
        else:
            place = op[1]
            if place in ref.marking:
                engine.take(place)
                ref.marking.discard(place)
            else:
                try:
                    engine.take(place)
                except EngineError:
                    pass
                else:
                    raise AssertionError("a token was taken from an empty place")
        agree(engine, ref)
