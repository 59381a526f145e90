"""Behavioural properties read off a reachability graph: deadlocks, dead transitions, liveness and
reversibility, all on the CSR edge arrays (strongly connected components by scipy).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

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


def strong_components(graph: ReachabilityGraph) -> tuple[int, np.ndarray]:
    """(number of strongly connected components, component label of every state)."""
    n = graph.states
    # scipy loads on first use: controllers import the analysis for invariants and never need it.
    from scipy.sparse import csr_matrix
    from scipy.sparse.csgraph import connected_components

    matrix = csr_matrix((np.ones(graph.edges, dtype=np.int8), graph.dst, graph.indptr), shape=(n, n))
    count, labels = connected_components(matrix, directed=True, connection="strong")
    return int(count), labels
