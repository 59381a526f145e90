"""The shortcuts of the large-graph analysis against plain references on generated inputs: the
backward search that stands in for the strongly connected components (liveness, reversibility),
the reversed CSR it runs on, the hash table of visited markings and the block-wise edge store."""

from __future__ import annotations

from unittest import mock

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from test_analysis_crosscheck import random_nets

from plcnet.net.analysis import analyse
from plcnet.net.analysis.backward import reaches_back, reverse_csr
from plcnet.net.analysis.hashed import HashedVisited
from plcnet.net.analysis.plain import PlainGraph, plain_reachability
from plcnet.net.analysis.visited import BlockArray
from plcnet.net.model import Arc, Net, Place, Transition

LIMIT = 400


def plain_live_reversible(n_transitions: int, plain: PlainGraph) -> tuple[bool, bool]:
    """Liveness and reversibility from their definitions, by a search from every marking."""
    successors: dict[int, list[tuple[int, int]]] = {s: [] for s in range(len(plain.markings))}
    for src, t, dst in plain.edges:
        successors[src].append((t, dst))

    def closure(state: int) -> tuple[set[int], set[int]]:
        seen, fired, stack = {state}, set(), [state]
        while stack:
            for t, dst in successors[stack.pop()]:
                fired.add(t)
                if dst not in seen:
                    seen.add(dst)
                    stack.append(dst)
        return seen, fired

    live = reversible = True
    for state in successors:
        seen, fired = closure(state)
        live &= len(fired) == n_transitions  # every transition can still fire from here
        reversible &= 0 in seen
    return live, reversible


@settings(max_examples=200, deadline=None)
@given(random_nets(), st.booleans())
def test_liveness_and_reversibility_equal_their_definitions(net: Net, large: bool) -> None:
    plain = plain_reachability(net, LIMIT)
    # As a large graph (backward search first, components only when it fails) and as a small one.
    with mock.patch("plcnet.net.analysis.properties.SMALL_GRAPH_STATES", 0 if large else 10**9):
        report = analyse(net, LIMIT, invariants=False)
    if not plain.complete:
        return
    assert (report.live, report.reversible) == plain_live_reversible(len(net.transitions), plain)


def rings(count: int, length: int) -> tuple[list[Place], list[Transition]]:
    """`count` independent rings of `length` places, one token each: length**count markings."""
    places, transitions = [], []
    for r in range(count):
        names = [f"r{r}p{i}" for i in range(length)]
        places += [Place(name, int(i == 0)) for i, name in enumerate(names)]
        transitions += [
            Transition(f"r{r}t{i}", (Arc(names[i]),), (Arc(names[(i + 1) % length]),))
            for i in range(length)
        ]
    return places, transitions


def test_a_large_reversible_graph_is_answered_by_the_backward_search_alone() -> None:
    net = Net.build("rings", *rings(3, 30))  # 27000 markings, above the small-graph size
    with mock.patch("plcnet.net.analysis.properties.strong_components", side_effect=AssertionError):
        report = analyse(net, invariants=False)
    assert report.states == 27_000 and report.live and report.reversible


def test_a_large_graph_with_no_way_back_still_gets_its_components() -> None:
    # The first ring's token can leave for a place that feeds nothing; the others go on turning.
    places, transitions = rings(3, 30)
    exit_ = Transition("exit", (Arc("r0p0"),), (Arc("gone"),))
    report = analyse(Net.build("exit", [*places, Place("gone")], [*transitions, exit_]), invariants=False)
    assert report.states == 27_000 + 900 and report.deadlocks == 0
    assert report.live is False and report.reversible is False


graphs = st.integers(min_value=1, max_value=30).flatmap(
    lambda n: st.tuples(
        st.just(n), st.lists(st.tuples(st.integers(0, n - 1), st.integers(0, n - 1)), max_size=4 * n)
    )
)


def csr(n: int, edges: list[tuple[int, int]]) -> tuple[np.ndarray, np.ndarray]:
    ordered = sorted(edges, key=lambda e: e[0])  # sources grouped, targets in any order
    indptr = np.zeros(n + 1, dtype=np.int64)
    np.cumsum(np.bincount([s for s, _ in ordered], minlength=n), out=indptr[1:])
    return indptr, np.array([d for _, d in ordered], dtype=np.int32)


@settings(max_examples=300, deadline=None)
@given(graphs)
def test_reverse_csr_lists_the_edges_into_every_state(graph: tuple[int, list[tuple[int, int]]]) -> None:
    n, edges = graph
    indptr, dst = csr(n, edges)
    offsets, sources = reverse_csr(n, indptr, dst)
    for target in range(n):
        into = sorted(s for s, d in edges if d == target)
        assert sorted(sources[offsets[target] : offsets[target + 1]].tolist()) == into


@settings(max_examples=300, deadline=None)
@given(graphs, st.sampled_from([1, 2, 1 << 14]))
def test_reaches_back_equals_a_plain_search(graph: tuple[int, list[tuple[int, int]]], block: int) -> None:
    n, edges = graph
    indptr, dst = csr(n, edges)
    back: dict[int, set[int]] = {v: set() for v in range(n)}
    for s, d in edges:
        back[d].add(s)
    seen, stack = {0}, [0]
    while stack:
        for s in back[stack.pop()] - seen:
            seen.add(s)
            stack.append(s)
    with mock.patch.multiple("plcnet.net.analysis.backward", _BLOCK=block):  # frontier slices
        assert reaches_back(n, indptr, dst) == (len(seen) == n)


keys64 = st.integers(0, 2**64 - 1)


@settings(max_examples=200, deadline=None)
@given(st.lists(st.lists(keys64 | st.sampled_from([0, 1, 2**64 - 1]), max_size=60), max_size=40))
def test_hash_table_answers_as_a_dict(batches: list[list[int]]) -> None:
    table, reference = HashedVisited(), {}
    for batch in batches:
        keys = np.array(sorted(set(batch)), dtype=np.uint64)  # unique keys, as the search gives them
        found, ids, slots = table.lookup(keys)
        expected = [reference.get(int(k), -1) for k in keys]
        assert ids.tolist() == expected and found.tolist() == [e >= 0 for e in expected]
        new = ~found
        new_ids = len(reference) + np.arange(int(new.sum()), dtype=np.int64)
        table.add(keys[new], new_ids, slots[new])
        reference.update(zip(keys[new].tolist(), new_ids.tolist(), strict=True))
        assert len(table) == len(reference)
    every = np.array(sorted(reference), dtype=np.uint64)
    assert table.lookup(every)[1].tolist() == [reference[k] for k in every.tolist()]


def test_hash_table_keeps_colliding_keys_apart_through_growth() -> None:
    # Keys that share their home slot in a small table, inserted in batches that make it grow.
    table = HashedVisited()
    keys = np.arange(1, 20_001, dtype=np.uint64) << np.uint64(40)
    for start in range(0, len(keys), 1000):
        batch = keys[start : start + 1000]
        found, _, slots = table.lookup(batch)
        assert not found.any()
        table.add(batch, np.arange(start, start + len(batch), dtype=np.int64), slots)
    found, ids, _ = table.lookup(keys)
    assert found.all() and ids.tolist() == list(range(len(keys)))


def test_hash_table_grows_with_keys_that_wrap_round_its_end() -> None:
    # Keys whose home is the last slot at 10, 11 and 12 bits: moved to a larger table, their
    # run goes past the end and must go on at slot 0, where keys of their own live too.
    candidates = np.random.default_rng(7).integers(1, 2**63, 400_000, dtype=np.uint64)
    homes = HashedVisited(bits=12)._home(candidates)
    last, first = candidates[homes == 4095][:30], candidates[homes == 0][:10]
    others = candidates[(homes > 0) & (homes < 4095)]
    table, every = HashedVisited(), []
    for batch in (np.concatenate([last, first, others[:300]]), others[300:700], others[700:3000]):
        batch = np.unique(batch)
        found, _, slots = table.lookup(batch)
        assert not found.any()
        table.add(batch, np.arange(len(every), len(every) + len(batch), dtype=np.int64), slots)
        every += batch.tolist()
    found, ids, _ = table.lookup(np.array(every, dtype=np.uint64))
    assert len(last) == 30 and found.all() and ids.tolist() == list(range(len(every)))


@given(st.lists(st.lists(st.integers(-(2**31), 2**31 - 1), max_size=20), max_size=20))
def test_block_array_joins_what_was_appended_in_order(pieces: list[list[int]]) -> None:
    # Blocks of 4 and 16 elements, so that appends cross blocks and the first block moves.
    with mock.patch.multiple("plcnet.net.analysis.visited", FIRST_BLOCK=4, BLOCK_BYTES=64):
        store = BlockArray(np.int32)
        for piece in pieces:
            store.append(np.array(piece, dtype=np.int32))
        assert len(store) == sum(map(len, pieces))
        joined = store.finish()
    assert joined.dtype == np.int32 and joined.tolist() == [v for piece in pieces for v in piece]
