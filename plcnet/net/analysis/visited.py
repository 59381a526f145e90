"""Array building blocks of the vectorised search: a growable row store, sorted-run visited sets,
and a sort-based grouping of candidate keys. No per-state Python work anywhere.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


class GrowableArray:
    """A numpy array that grows by doubling, so appending n rows costs O(n) amortised."""

    def __init__(
        self, dtype: np.dtype | type, width: int | None = None, capacity: int = 1024, reserve: int = 0
    ) -> None:
        """`reserve`: the capacity of the first growth (room the array is expected to need)."""
        shape = (capacity,) if width is None else (capacity, width)
        self._data = np.empty(shape, dtype=dtype)
        self._size = 0
        self._reserve = reserve

    def __len__(self) -> int:
        return self._size

    def append(self, values: np.ndarray) -> None:
        need = self._size + len(values)
        if need > len(self._data):
            capacity = max(need, 2 * len(self._data), self._reserve)
            grown = np.empty((capacity, *self._data.shape[1:]), dtype=self._data.dtype)
            grown[: self._size] = self._data[: self._size]
            self._data = grown
        self._data[self._size : need] = values
        self._size = need

    @property
    def view(self) -> np.ndarray:
        """The filled part (a view: valid until the next append)."""
        return self._data[: self._size]

    def finish(self, compact: bool = True) -> np.ndarray:
        """The filled part as a compact array of its own, or (`compact=False`) as a view of the
        buffer: an allocation this large is mapped, and its unwritten tail never touched."""
        return self._data[: self._size].copy() if compact else self._data[: self._size]


BLOCK_BYTES = 1 << 27  # a block of a BlockArray after its first: mapped on its own, touched as written
FIRST_BLOCK = 1 << 16  # elements of the first block, enough for a small net's whole graph


class BlockArray:
    """An append-only array written into blocks that never move: no regrowth copies.

    Past a small first block, blocks are large: the allocator maps each on its own (in huge
    pages where the kernel gives them), where many small pieces would cost a page fault every
    few kilobytes, and only the part written is ever backed by memory. `finish` returns the one
    block as it is, or joins several, freeing each once copied.
    """

    def __init__(self, dtype: np.dtype | type) -> None:
        self._dtype = np.dtype(dtype)
        self._full: list[np.ndarray] = []
        self._block = np.empty(FIRST_BLOCK, dtype=self._dtype)
        self._used = 0
        self._size = 0

    def __len__(self) -> int:
        return self._size

    def append(self, values: np.ndarray) -> None:
        done = 0
        while done < len(values):
            if self._used == len(self._block):
                self._next_block()
            take = min(len(values) - done, len(self._block) - self._used)
            self._block[self._used : self._used + take] = values[done : done + take]
            self._used += take
            done += take
        self._size += len(values)

    def _next_block(self) -> None:
        """A new large block for a full current one; the first, small block moves into it."""
        large = np.empty(max(2 * FIRST_BLOCK, BLOCK_BYTES // self._dtype.itemsize), dtype=self._dtype)
        if self._full or len(self._block) > FIRST_BLOCK:
            self._full.append(self._block)
            self._used = 0
        else:
            large[: self._used] = self._block
        self._block = large

    def finish(self) -> np.ndarray:
        """The values as one array (a view of the only block, or a joined copy); empties this."""
        if not self._full:
            out = self._block[: self._used]
            out = out.copy() if len(self._block) == FIRST_BLOCK else out
        else:
            out = np.empty(self._size, dtype=self._dtype)
            at = 0
            self._full.reverse()
            while self._full:
                block = self._full.pop()
                out[at : at + len(block)] = block
                at += len(block)
            out[at:] = self._block[: self._used]
        self._block = np.empty(0, dtype=self._dtype)
        self._used = self._size = 0
        return out


@dataclass(frozen=True)
class Groups:
    """Candidate keys grouped: unique sorted keys, the first candidate of each, candidate->group."""

    keys: np.ndarray
    first: np.ndarray
    inverse: np.ndarray


def group_keys(keys: np.ndarray) -> Groups:
    """Like np.unique(return_index, return_inverse) but with the fast unstable sort.

    The first occurrence of each key is recovered with a minimum per group, so the result keeps
    discovery order without paying for a stable sort.
    """
    order = np.argsort(keys)
    ordered = keys[order]
    starts_flag = np.empty(len(keys), dtype=bool)
    if len(keys):
        starts_flag[0] = True
        starts_flag[1:] = ordered[1:] != ordered[:-1]
    starts = np.flatnonzero(starts_flag)
    first = np.minimum.reduceat(order, starts) if len(keys) else order
    inverse = np.empty(len(keys), dtype=np.int64)
    inverse[order] = np.cumsum(starts_flag) - 1
    return Groups(ordered[starts], first, inverse)


class VisitedSet:
    """Keys of visited states in sorted runs of geometrically growing size (a log-structured
    merge): lookups are a few `searchsorted` calls and inserting N keys costs O(N log N) overall.
    """

    def __init__(self) -> None:
        self._runs: list[tuple[np.ndarray, np.ndarray]] = []

    def lookup(self, keys: np.ndarray) -> tuple[np.ndarray, np.ndarray, None]:
        """For sorted unique `keys`: (found mask, state id or -1, None: no slots, as in
        `hashed.HashedVisited`)."""
        ids = np.full(len(keys), -1, dtype=np.int64)
        for run_keys, run_ids in self._runs:
            pos = np.searchsorted(run_keys, keys)
            np.minimum(pos, len(run_keys) - 1, out=pos)
            hit = run_keys[pos] == keys
            ids[hit] = run_ids[pos[hit]]
        return ids >= 0, ids, None

    def add(self, keys: np.ndarray, ids: np.ndarray, slots: None = None) -> None:
        """Insert sorted unique keys not yet present, with their state ids."""
        if not len(keys):
            return
        self._runs.append((keys, ids.astype(np.int64, copy=False)))
        while len(self._runs) > 1 and len(self._runs[-2][0]) <= 2 * len(self._runs[-1][0]):
            b_keys, b_ids = self._runs.pop()
            a_keys, a_ids = self._runs.pop()
            self._runs.append(_merge(a_keys, a_ids, b_keys, b_ids))


def _merge(a_keys, a_ids, b_keys, b_ids) -> tuple[np.ndarray, np.ndarray]:
    """Merge two sorted disjoint runs in linear time (positions by searchsorted, no sort)."""
    total = len(a_keys) + len(b_keys)
    pos = np.searchsorted(a_keys, b_keys) + np.arange(len(b_keys))
    from_a = np.ones(total, dtype=bool)
    from_a[pos] = False
    keys = np.empty(total, dtype=a_keys.dtype)
    ids = np.empty(total, dtype=np.int64)
    keys[pos], ids[pos] = b_keys, b_ids
    keys[from_a], ids[from_a] = a_keys, a_ids
    return keys, ids


_M1 = np.uint64(0xFF51AFD7ED558CCD)
_M2 = np.uint64(0xC4CEB9FE1A85EC53)
_SALT = np.uint64(0x9E3779B97F4A7C15)


def _fmix(x: np.ndarray) -> np.ndarray:
    """MurmurHash3's 64-bit finaliser: a bijection that spreads every input bit."""
    x = x ^ (x >> np.uint64(33))
    x *= _M1
    x ^= x >> np.uint64(33)
    x *= _M2
    x ^= x >> np.uint64(33)
    return x


def row_keys(rows: np.ndarray, exact: bool) -> tuple[np.ndarray, bool]:
    """One sortable key per row of uint64 words, and whether equal keys imply equal rows.

    One word is its own key. Wider rows get a 64-bit hash (the caller verifies matches and falls
    back to `exact`, whole rows as opaque byte strings, on the rare collision).
    """
    if rows.shape[1] == 1:
        return rows[:, 0], True
    if exact:
        return np.ascontiguousarray(rows).view(np.dtype((np.void, 8 * rows.shape[1])))[:, 0], True
    with np.errstate(over="ignore"):
        h = _fmix(rows[:, 0] + _SALT)
        for w in range(1, rows.shape[1]):
            h = _fmix(h ^ rows[:, w] ^ (_SALT * np.uint64(w + 1)))
    return h, False
