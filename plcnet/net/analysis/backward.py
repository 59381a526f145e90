"""Whether the initial marking is reached back from every marking: one breadth-first search from
it over the reversed edges.

For a complete graph (every state reached from the initial one) that is reversibility, and it
also means the whole graph is one strongly connected component, so liveness is "no dead
transition". It answers the common case (a cell's net is meant to be reversible) without
computing the components, which costs several times more. The reversed edges come from one
integer sort (`reverse_csr`), not from scipy, whose import alone costs more than this search.
"""

from __future__ import annotations

import numpy as np

_LOW = 0 if np.little_endian else 1  # the int32 half of an int64 that holds its low bits
_BLOCK = 1 << 14  # states whose edge sources are written at once


def reverse_csr(n: int, indptr: np.ndarray, dst: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The reversed graph in CSR form: (offsets over the targets, source of each edge).

    Each edge is one int64 word, target in the high half and source in the low half, so one
    in-place sort of plain integers (vectorised in numpy, far faster than an argsort) groups the
    edges by target; the sources are then read in place as the low halves.
    """
    edges = np.empty(len(dst), dtype=np.int64)
    halves = edges.view(np.int32).reshape(-1, 2)
    halves[:, 1 - _LOW] = dst
    # The sources, a block of states at a time (no temporary as large as the edges).
    for first in range(0, n, _BLOCK):
        last = min(n, first + _BLOCK)
        sources = np.repeat(np.arange(first, last, dtype=np.int32), np.diff(indptr[first : last + 1]))
        halves[indptr[first] : indptr[last], _LOW] = sources
    edges.sort()
    # Where each target's edges begin: the first word at or above (target, source 0).
    offsets = np.searchsorted(edges, np.arange(n + 1, dtype=np.int64) << 32)
    return offsets, edges.view(np.int32)[_LOW::2]


def reaches_back(n: int, indptr: np.ndarray, dst: np.ndarray) -> bool:
    """True when state 0 is reached from each of the `n` states of a CSR graph (`indptr` over the
    sources, `dst` the targets, every target a valid state)."""
    offsets, sources = reverse_csr(n, indptr, dst)
    seen = np.zeros(n, dtype=bool)
    seen[0] = True
    stamp = np.empty(n, dtype=np.int32)
    frontier = np.zeros(1, dtype=np.int64)
    reached = 1
    while len(frontier):
        # A slice of the frontier at a time, so that no temporary is large.
        found = [_predecessors(frontier[lo : lo + _BLOCK], offsets, sources, seen, stamp)
                 for lo in range(0, len(frontier), _BLOCK)]  # fmt: skip
        frontier = np.concatenate(found) if len(found) > 1 else found[0]
        reached += len(frontier)
    return reached == n


def _predecessors(
    frontier: np.ndarray, offsets: np.ndarray, sources: np.ndarray, seen: np.ndarray, stamp: np.ndarray
) -> np.ndarray:
    """The states not yet seen with an edge into `frontier`, once each; they are marked seen."""
    starts = offsets[frontier]
    lengths = offsets[frontier + 1] - starts
    total = int(lengths.sum())
    # The edges into the frontier, their ranges concatenated without a Python loop.
    shift = np.repeat(starts - (np.cumsum(lengths) - lengths), lengths)
    found = sources[np.arange(total, dtype=np.int64) + shift]
    found = found[~seen[found]]
    seen[found] = True
    # One copy of each newly seen state: the position written last for it wins the stamp.
    order = np.arange(len(found), dtype=np.int32)
    stamp[found] = order
    return found[stamp[found] == order].astype(np.int64)
