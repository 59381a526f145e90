"""The vectorised search against the plain one-state-at-a-time search on random nets: the same
markings in the same order, the same edges, deadlocks and first unsafe firing, and with guard
places the same contacts."""

from __future__ import annotations

from unittest import mock

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

import plcnet.net.analysis.reachability as reachability
from plcnet.net.analysis import analyse, explore
from plcnet.net.analysis.plain import PlainGraph, plain_reachability
from plcnet.net.model import Arc, Net, Place, Semantics, Transition

LIMIT = 400


@st.composite
def random_nets(
    draw, max_places: int = 8, min_places: int = 1, max_transitions: int = 8, safe_only: bool = False
) -> Net:
    semantics = Semantics.SAFE if safe_only else draw(st.sampled_from([Semantics.SAFE, Semantics.PT]))
    n_places = draw(st.integers(min_places, max_places))
    names = [f"p{i}" for i in range(n_places)]
    top = 1 if semantics is Semantics.SAFE else 2
    weights = st.integers(1, top)
    places = [Place(name, draw(st.integers(0, top))) for name in names]
    transitions = []
    for t in range(draw(st.integers(0, max_transitions))):
        ins = draw(st.lists(st.sampled_from(names), max_size=3, unique=True))
        outs = draw(st.lists(st.sampled_from(names), max_size=3, unique=True))
        transitions.append(
            Transition(
                f"t{t}",
                tuple(Arc(p, draw(weights)) for p in ins),
                tuple(Arc(p, draw(weights)) for p in outs),
            )
        )
    return Net.build("random", places, transitions, semantics=semantics)


def plain_tokens(net: Net, plain: PlainGraph) -> np.ndarray:
    if net.semantics is Semantics.PT:
        return np.array(plain.markings, dtype=np.int64).reshape(len(plain.markings), -1)
    index = net.place_index
    out = np.zeros((len(plain.markings), len(net.places)), dtype=np.int64)
    for i, marking in enumerate(plain.markings):
        for name in marking:
            out[i, index[name]] = 1
    return out


def first_overflow(net: Net, plain: PlainGraph) -> tuple[int, int | None] | None:
    """The plain graph's first (state, transition) that makes a second token, found naively."""
    if net.semantics is Semantics.PT:
        for state, marking in enumerate(plain.markings):
            if max(marking, default=0) >= 2:
                if state == 0:
                    return 0, None
                return next((s, t) for s, t, d in plain.edges if d == state)
        return None
    for state, marking in enumerate(plain.markings):
        for i, t in enumerate(net.transitions):
            pure = set(t.output_places) - set(t.input_places)
            if set(t.input_places) <= marking and pure & marking:
                return state, i
    return None


def assert_same(net: Net) -> None:
    plain = plain_reachability(net, LIMIT)
    graph = explore(net, LIMIT)
    assert graph.complete == plain.complete
    assert graph.states == len(plain.markings)
    if not plain.complete:
        return
    assert np.array_equal(graph.tokens(), plain_tokens(net, plain))
    edges = list(zip(graph.src.tolist(), graph.transition.tolist(), graph.dst.tolist(), strict=True))
    assert edges == plain.edges
    assert int((graph.out_degree == 0).sum()) == plain.deadlocks
    expected = first_overflow(net, plain)
    got = None if graph.overflow is None else (graph.overflow.state, graph.overflow.transition)
    assert got == expected


@settings(max_examples=150, deadline=None)
@given(random_nets())
def test_vectorised_equals_plain_on_small_nets(net: Net) -> None:
    assert_same(net)


@settings(max_examples=40, deadline=None)
@given(random_nets(max_places=140, min_places=65, max_transitions=12))
def test_vectorised_equals_plain_on_multiword_markings(net: Net) -> None:
    assert_same(net)


@settings(max_examples=40, deadline=None)
@given(random_nets())
def test_small_chunks_change_nothing(net: Net) -> None:
    with mock.patch("plcnet.net.analysis.encodings.CHUNK_ELEMENTS", 3):
        assert_same(net)


def ring(n: int, tokens: int = 2) -> Net:
    places = [Place(f"p{i}", 1 if i < tokens else 0) for i in range(n)]
    transitions = [Transition(f"t{i}", (Arc(f"p{i}"),), (Arc(f"p{(i + 1) % n}"),)) for i in range(n)]
    return Net.build(f"ring{n}", places, transitions)


def test_hash_collisions_fall_back_to_exact_keys() -> None:
    net = ring(70)  # two words per marking: hashed keys
    real = reachability.row_keys
    calls = []

    def colliding(rows, exact):
        calls.append(exact)
        keys, is_exact = real(rows, exact)
        return (keys, is_exact) if exact else (np.zeros_like(keys), False)

    with mock.patch.object(reachability, "row_keys", colliding):
        assert_same(net)
        report = analyse(net, invariants=False)
    assert False in calls and True in calls
    # Two tokens chasing each other round 70 places: 70*69/2 pairs of positions.
    assert report.states == 70 * 69 // 2 and report.live and report.reversible


def naive_contacts(
    net: Net, plain: PlainGraph, guards: set[str]
) -> tuple[tuple[int, int] | None, dict[str, tuple[int, int, int]]]:
    """The first (state, transition) blocked with no guard marked among its blockers, and per guard
    place (first state, first transition, number of pairs it blocked), from every pair."""
    overflow = None
    contacts: dict[str, tuple[int, int, int]] = {}
    for state, marking in enumerate(plain.markings):
        for i, t in enumerate(net.transitions):
            hit = (set(t.output_places) - set(t.input_places)) & marking
            if not set(t.input_places) <= marking or not hit:
                continue
            if not hit & guards:
                overflow = overflow or (state, i)
                continue
            for place in hit & guards:
                first_state, first_t, count = contacts.get(place, (state, i, 0))
                contacts[place] = (first_state, first_t, count + 1)
    return overflow, contacts


@settings(max_examples=150, deadline=None)
@given(random_nets(safe_only=True), st.data())
def test_guard_contacts_equal_a_naive_count(net: Net, data) -> None:
    names = [p.name for p in net.places]
    guards = set(data.draw(st.lists(st.sampled_from(names), max_size=len(names), unique=True)))
    plain = plain_reachability(net, LIMIT)
    graph = explore(net, LIMIT, guards)
    unguarded = explore(net, LIMIT)
    assert np.array_equal(graph.rows, unguarded.rows) and np.array_equal(graph.dst, unguarded.dst)
    if not plain.complete:
        return
    overflow, contacts = naive_contacts(net, plain, guards)
    got = None if graph.overflow is None else (graph.overflow.state, graph.overflow.transition)
    assert got == overflow
    if graph.overflow is not None:
        assert net.places[graph.overflow.place].name not in guards
    found = {net.places[c.place].name: (c.state, c.transition, c.count) for c in graph.contacts}
    assert found == contacts


@settings(max_examples=40, deadline=None)
@given(random_nets(safe_only=True), st.data())
def test_guard_contacts_do_not_depend_on_the_chunk_size(net: Net, data) -> None:
    names = [p.name for p in net.places]
    guards = set(data.draw(st.lists(st.sampled_from(names), max_size=len(names), unique=True)))
    whole = explore(net, LIMIT, guards)
    with mock.patch("plcnet.net.analysis.encodings.CHUNK_ELEMENTS", 3):
        chunked = explore(net, LIMIT, guards)
    assert chunked.contacts == whole.contacts and chunked.overflow == whole.overflow
