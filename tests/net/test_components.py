"""Strongly connected components in Python (small graphs) agree with scipy's (large graphs).

The analysis answers small nets without loading scipy; both must partition every graph alike.
"""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import connected_components

from plcnet.net.analysis.properties import tarjan_components

graphs = st.integers(min_value=1, max_value=40).flatmap(
    lambda n: st.tuples(st.just(n), st.lists(st.tuples(st.integers(0, n - 1), st.integers(0, n - 1)),
                                             max_size=3 * n))
)


def _csr(n: int, edges: list[tuple[int, int]]) -> tuple[list[int], list[int]]:
    ordered = sorted(edges)
    indptr = [0] * (n + 1)
    for src, _ in ordered:
        indptr[src + 1] += 1
    for v in range(n):
        indptr[v + 1] += indptr[v]
    return indptr, [dst for _, dst in ordered]


def _partition(labels: list[int] | np.ndarray) -> set[frozenset[int]]:
    groups: dict[int, set[int]] = {}
    for vertex, label in enumerate(labels):
        groups.setdefault(int(label), set()).add(vertex)
    return {frozenset(g) for g in groups.values()}


@settings(max_examples=300, derandomize=True, deadline=None)
@given(graphs)
def test_tarjan_partitions_every_graph_as_scipy_does(graph: tuple[int, list[tuple[int, int]]]) -> None:
    n, edges = graph
    indptr, dst = _csr(n, edges)
    count, labels = tarjan_components(n, indptr, dst)
    matrix = csr_matrix((np.ones(len(dst), dtype=np.int8), dst, indptr), shape=(n, n))
    expected_count, expected = connected_components(matrix, directed=True, connection="strong")
    assert count == expected_count
    assert _partition(labels) == _partition(expected)


def test_a_long_cycle_needs_no_recursion() -> None:
    n = 50_000
    count, labels = tarjan_components(n, list(range(n + 1)), [(v + 1) % n for v in range(n)])
    assert count == 1 and set(labels) == {0}
    count, labels = tarjan_components(n, [*range(n), n - 1], list(range(1, n)))
    assert count == n and len(set(labels)) == n
