"""The reachability graph by whole-frontier vectorised breadth-first search.

States get ids in discovery order, so the frontier is always the next slice of the row store and
a chunk of it is expanded with a handful of numpy operations. The ids, edges and parents equal
those of the plain one-state-at-a-time search (`plain.py`), which the tests check.
"""

from __future__ import annotations

from collections.abc import Collection, Iterator
from dataclasses import dataclass

import numpy as np

from plcnet.net.analysis.compiled import CompiledNet
from plcnet.net.analysis.contacts import ContactTally, GuardContact
from plcnet.net.analysis.encodings import BitEncoding, CountEncoding, NeedCounting, NeedWider
from plcnet.net.analysis.hashed import HashedVisited
from plcnet.net.analysis.visited import BlockArray, GrowableArray, VisitedSet, group_keys, row_keys
from plcnet.net.model import Net

DEFAULT_STATE_LIMIT = 5_000_000
ROW_RESERVE_BYTES = 1 << 28  # address space reserved for the markings (touched only as written)
COMPACT_ROWS = 1 << 16  # up to here the markings are copied out of their reserve at the end


class HashCollision(Exception):
    """Two different markings had the same 64-bit key: redo the search with exact keys."""


class StateLimitReached(Exception):
    """Raised where a complete state space is required and the limit cut it short."""


@dataclass(frozen=True)
class Overflow:
    """Where a second token appears: firing `transition` at `state` puts it into `place`.

    For P/T nets whose initial marking already has two tokens somewhere, `transition` is None.
    """

    state: int
    transition: int | None
    place: int


@dataclass(frozen=True, eq=False)
class ReachabilityGraph:
    """States as rows of words, edges as CSR arrays (indptr over sources, dst, transition)."""

    compiled: CompiledNet
    encoding: BitEncoding | CountEncoding
    rows: np.ndarray  # (states, width) uint64
    indptr: np.ndarray  # (expanded + 1,) int64: edges of state i are indptr[i]:indptr[i+1]
    dst: np.ndarray  # (edges,) int32, -1 for a target cut off by the state limit
    transition: np.ndarray  # (edges,) the narrowest int type for the net (`transition_dtype`)
    parent: np.ndarray  # (states,) int32, -1 for the initial state
    parent_transition: np.ndarray  # (states,) as `transition`, -1 for the initial state
    complete: bool
    overflow: Overflow | None
    contacts: tuple[GuardContact, ...] = ()  # per guard place that blocked some transition

    @property
    def states(self) -> int:
        return len(self.rows)

    @property
    def edges(self) -> int:
        return len(self.dst)

    @property
    def expanded(self) -> int:
        return len(self.indptr) - 1

    @property
    def out_degree(self) -> np.ndarray:
        return np.diff(self.indptr)

    @property
    def src(self) -> np.ndarray:
        """The source state of every edge (derived from the CSR offsets)."""
        return np.repeat(np.arange(self.expanded, dtype=np.int32), self.out_degree)

    def tokens(self, states: np.ndarray | None = None) -> np.ndarray:
        """Token counts, (states, places) int64."""
        rows = self.rows if states is None else self.rows[states]
        return self.encoding.tokens(rows)

    def marked(self, state: int) -> frozenset[str]:
        names = self.compiled.place_names()
        return frozenset(names[p] for p in np.flatnonzero(self.tokens(np.array([state]))[0]))

    def path(self, state: int) -> list[int]:
        """Transition indices of the discovery path from the initial marking to `state`."""
        steps: list[int] = []
        while state > 0:
            steps.append(int(self.parent_transition[state]))
            state = int(self.parent[state])
        return steps[::-1]

    def bound(self) -> int:
        """The largest number of tokens any place holds in any stored marking."""
        if isinstance(self.encoding, BitEncoding):
            return int(np.any(self.rows))
        return int(self.tokens().max(initial=0))


def explore(
    net: Net | CompiledNet, state_limit: int = DEFAULT_STATE_LIMIT, guards: Collection[str] = ()
) -> ReachabilityGraph:
    """Build the reachability graph (gates free), choosing and switching encodings as needed.

    `guards` names places of a safe net that block on purpose (a busy place): a transition
    a marked guard blocks is a contact (`graph.contacts`), not an overflow. The graph
    itself does not depend on them.
    """
    compiled = net if isinstance(net, CompiledNet) else CompiledNet.of(net)
    if state_limit < 1:
        raise ValueError("the state limit must be at least 1")
    guard = guard_mask(compiled, guards)
    encoding: BitEncoding | CountEncoding
    encoding = BitEncoding(compiled, guard) if compiled.ordinary else CountEncoding(compiled)
    exact = False
    while True:
        try:
            return _search(compiled, encoding, state_limit, exact, guard)
        except NeedCounting:
            encoding = CountEncoding(compiled)
        except NeedWider:
            encoding = encoding.wider()
        except HashCollision:
            exact = True


def guard_mask(compiled: CompiledNet, guards: Collection[str]) -> np.ndarray:
    """One bool per place; a name that is no place, or guards on a P/T net, is a ValueError."""
    mask = np.zeros(compiled.n_places, dtype=bool)
    if not guards:
        return mask
    if not compiled.safe_semantics:
        raise ValueError(f"guard places need the paper's rule; net {compiled.net.name} has P/T semantics")
    index = compiled.net.place_index
    for name in guards:
        if name not in index:
            raise ValueError(f"guard place {name!r} is not a place of net {compiled.net.name}")
        mask[index[name]] = True
    return mask


def _search(
    compiled: CompiledNet,
    encoding: BitEncoding | CountEncoding,
    state_limit: int,
    exact: bool,
    guard: np.ndarray,
) -> ReachabilityGraph:
    start = encoding.encode(compiled.initial)
    # Past its first 1024 rows, room for every state up to the limit (or ROW_RESERVE_BYTES): only
    # the rows written are backed by memory, and the store does not move again while it grows.
    reserve = min(state_limit, ROW_RESERVE_BYTES // (8 * encoding.width))
    rows = GrowableArray(np.uint64, encoding.width, reserve=reserve)
    rows.append(start)
    # Written once and read only at the end: kept in blocks (no regrowth copies).
    parent = BlockArray(np.int32)
    parent.append(np.array([-1], dtype=np.int32))
    label = encoding.transitions.dtype
    parent_t = BlockArray(label)
    parent_t.append(np.array([-1], dtype=label))
    degree = BlockArray(np.int32)
    dst = BlockArray(np.int32)
    via = BlockArray(label)
    start_key, _ = row_keys(start, exact)
    # 64-bit keys (one-word markings, or hashes of wider ones) go in a hash table; exact keys of
    # wider markings are byte strings, kept in sorted runs.
    visited = HashedVisited() if start_key.dtype == np.uint64 else VisitedSet()
    visited.add(start_key, np.zeros(1, dtype=np.int64))
    overflow = _initial_overflow(compiled, encoding)
    tally = ContactTally(guard)
    complete = True
    lo = 0
    while lo < len(rows) and complete:
        hi = min(len(rows), lo + encoding.chunk)
        frontier = rows.view[lo:hi]
        expansion = encoding.expand(frontier, want_witness=overflow is None)
        if overflow is None and expansion.would_overflow is not None:
            row, transition, place = expansion.would_overflow
            overflow = Overflow(lo + row, transition, place)
        if expansion.contacts is not None:
            tally.add(lo, expansion.contacts, encoding.tokens)
        successors = expansion.successors
        targets, new_first, complete = _resolve(successors, rows, visited, exact, state_limit)
        if len(new_first):
            new_rows = successors[new_first]
            rows.append(new_rows)
            new_parent = (lo + expansion.source[new_first]).astype(np.int32)
            new_parent_t = expansion.transition[new_first]
            parent.append(new_parent)
            parent_t.append(new_parent_t)
            if overflow is None and isinstance(encoding, CountEncoding):
                overflow = _counted_overflow(encoding, new_rows, new_parent, new_parent_t)
        degree.append(np.bincount(expansion.source, minlength=hi - lo).astype(np.int32))
        dst.append(targets)
        via.append(expansion.transition)
        lo = hi
    indptr = np.zeros(len(degree) + 1, dtype=np.int64)
    np.cumsum(degree.finish(), dtype=np.int64, out=indptr[1:])
    return ReachabilityGraph(
        compiled=compiled,
        encoding=encoding,
        rows=rows.finish(compact=len(rows) <= COMPACT_ROWS),
        indptr=indptr,
        dst=dst.finish(),
        transition=via.finish(),
        parent=parent.finish(),
        parent_transition=parent_t.finish(),
        complete=complete,
        overflow=overflow,
        contacts=tally.finish(),
    )


def _resolve(
    successors: np.ndarray,
    rows: GrowableArray,
    visited: HashedVisited | VisitedSet,
    exact: bool,
    state_limit: int,
) -> tuple[np.ndarray, np.ndarray, bool]:
    """Give every successor a state id, adding the new ones to `visited`.

    Returns (target id per successor, index of the first successor of each new state in
    discovery order, whether the state limit left every new state in).
    """
    keys, keys_exact = row_keys(successors, exact)
    # Every successor is looked up as it comes (repeats and all): only the misses, a fraction
    # of the successors, are then grouped by a sort.
    found, ids, slots = visited.lookup(keys)
    if not keys_exact and found.any() and np.any(rows.view[ids[found]] != successors[found]):
        raise HashCollision
    miss = np.flatnonzero(~found)
    groups = group_keys(keys[miss])
    first = miss[groups.first]
    if not keys_exact and np.any(successors[miss] != successors[first[groups.inverse]]):
        raise HashCollision
    order = np.argsort(first)  # the new states in discovery order (first occurrences differ)
    room = state_limit - len(rows)
    complete = len(order) <= room
    if not complete:
        order = order[:room]
    new_id = np.full(len(first), -1, dtype=np.int64)
    new_id[order] = len(rows) + np.arange(len(order))
    ids[miss] = new_id[groups.inverse]
    keep = np.sort(order) if not complete else np.arange(len(first))
    visited.add(groups.keys[keep], new_id[keep], None if slots is None else slots[first[keep]])
    return ids.astype(np.int32), first[order], complete


def _initial_overflow(compiled: CompiledNet, encoding: BitEncoding | CountEncoding) -> Overflow | None:
    if isinstance(encoding, CountEncoding) and compiled.initial.max(initial=0) >= 2:
        return Overflow(0, None, int(np.argmax(compiled.initial >= 2)))
    return None


def _counted_overflow(
    encoding: CountEncoding, new_rows: np.ndarray, parent: np.ndarray, parent_t: np.ndarray
) -> Overflow | None:
    """The first new marking with two tokens in a place, as the firing that produced it (the
    parents are those of the new rows)."""
    counts = encoding.tokens(new_rows)
    over = np.flatnonzero(counts.max(axis=1) >= 2)
    if not len(over):
        return None
    row = int(over[0])
    place = int(np.argmax(counts[row] >= 2))
    return Overflow(int(parent[row]), int(parent_t[row]), place)


def reachable_markings(net: Net, state_limit: int = 100_000) -> Iterator[frozenset[str]]:
    """Every reachable marking as the set of its marked places, for small nets.

    Raises `StateLimitReached` rather than yield a part of the state space.
    """
    graph = explore(net, state_limit)
    if not graph.complete:
        raise StateLimitReached(f"more than {state_limit} reachable markings in net {net.name}")
    names = np.array(graph.compiled.place_names(), dtype=object)
    marked = graph.tokens() > 0
    for row in marked:
        yield frozenset(names[row])
