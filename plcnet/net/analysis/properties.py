"""Behavioural properties read off a reachability graph: deadlocks, dead transitions, liveness and
reversibility, all on the CSR edge arrays.

Strongly connected components: scipy's for a large graph; for a small one (the nets a cell is made
of, a few thousand markings) Tarjan's algorithm in plain Python, which answers before scipy has
even loaded. A large graph is first searched backwards from the initial marking
(`backward.reaches_back`): when every marking reaches it, the graph is one component and the
components are not needed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from plcnet.net.analysis.backward import reaches_back
from plcnet.net.analysis.reachability import ReachabilityGraph


@dataclass(frozen=True)
class Behaviour:
    """What the graph says; None where an incomplete graph cannot tell."""

    deadlock_states: np.ndarray  # ids of markings that enable nothing (among expanded ones)
    dead_transitions: tuple[int, ...] | None  # never enabled (None: graph incomplete)
    live: bool | None
    reversible: bool | None
    components: int | None  # strongly connected components
    bottom_components: int | None


def behaviour(graph: ReachabilityGraph) -> Behaviour:
    deadlocks = np.flatnonzero(graph.out_degree == 0)
    n_transitions = graph.compiled.n_transitions
    if not graph.complete:
        # A deadlock found is real: it is a bottom component without transitions, and the
        # initial marking cannot be reached back from it unless it is the initial marking.
        live = False if len(deadlocks) and n_transitions else None
        reversible = False if len(deadlocks) and graph.states > 1 else None
        return Behaviour(deadlocks, None, live, reversible, None, None)
    fired = np.bincount(graph.transition, minlength=n_transitions) > 0
    dead = tuple(int(t) for t in np.flatnonzero(~fired))
    if graph.states > SMALL_GRAPH_STATES and reaches_back(graph.states, graph.indptr, graph.dst):
        # One strongly connected component, bottom and all: live iff every transition fires in it.
        return Behaviour(deadlocks, dead, not dead, True, 1, 1)
    count, labels = strong_components(graph)
    src_label = labels[graph.src]
    dst_label = labels[graph.dst]
    leaves = src_label != dst_label
    bottom = np.ones(count, dtype=bool)
    bottom[src_label[leaves]] = False
    inside = bottom[src_label]
    pairs = np.unique(src_label[inside].astype(np.int64) * max(1, n_transitions) + graph.transition[inside])
    per_component = np.bincount(pairs // max(1, n_transitions), minlength=count)
    live = bool(np.all(per_component[bottom] == n_transitions))
    return Behaviour(deadlocks, dead, live, count == 1, int(count), int(bottom.sum()))


SMALL_GRAPH_STATES = 20_000  # up to here components are found in Python, without loading scipy


def strong_components(graph: ReachabilityGraph) -> tuple[int, np.ndarray]:
    """(number of strongly connected components, component label of every state)."""
    if graph.states <= SMALL_GRAPH_STATES:
        count, labels = tarjan_components(graph.states, graph.indptr.tolist(), graph.dst.tolist())
        return count, np.asarray(labels, dtype=np.int64)
    n = graph.states
    # scipy loads on first use: controllers import the analysis for invariants and never need it.
    from scipy.sparse import csr_matrix
    from scipy.sparse.csgraph import connected_components

    matrix = csr_matrix((np.ones(graph.edges, dtype=np.int8), graph.dst, graph.indptr), shape=(n, n))
    count, labels = connected_components(matrix, directed=True, connection="strong")
    return int(count), labels


def tarjan_components(n: int, indptr: list[int], dst: list[int]) -> tuple[int, list[int]]:
    """Strongly connected components of a CSR graph by Tarjan's algorithm, iterative (no recursion
    limit): (count, component of every vertex)."""
    index = [-1] * n
    low = [0] * n
    label = [-1] * n
    stack: list[int] = []
    on_stack = [False] * n
    counter = count = 0
    for root in range(n):
        if index[root] >= 0:
            continue
        work = [(root, indptr[root])]
        index[root] = low[root] = counter
        counter += 1
        stack.append(root)
        on_stack[root] = True
        while work:
            v, edge = work[-1]
            end = indptr[v + 1]
            while edge < end:
                w = dst[edge]
                edge += 1
                if index[w] < 0:
                    work[-1] = (v, edge)
                    index[w] = low[w] = counter
                    counter += 1
                    stack.append(w)
                    on_stack[w] = True
                    work.append((w, indptr[w]))
                    break
                if on_stack[w] and index[w] < low[v]:
                    low[v] = index[w]
            else:
                work.pop()
                if work:
                    parent = work[-1][0]
                    if low[v] < low[parent]:
                        low[parent] = low[v]
                if low[v] == index[v]:
                    while True:
                        w = stack.pop()
                        on_stack[w] = False
                        label[w] = count
                        if w == v:
                            break
                    count += 1
    return count, label
