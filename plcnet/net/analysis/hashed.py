"""A visited set of 64-bit keys as an open-addressing hash table, probed a whole batch at a time.

Membership costs about one random memory access per key (linear probing at most half full),
where the sorted runs of `visited.VisitedSet` cost a binary search per key and run. Keys are
raw uint64 words (one-word markings) or 64-bit hashes of wider ones; any value is a valid key.
"""

from __future__ import annotations

import numpy as np

_EMPTY = np.uint64(0xFFFFFFFFFFFFFFFF)  # marks a free slot; a key of this value is kept aside
_M1 = np.uint64(0xFF51AFD7ED558CCD)
_M2 = np.uint64(0xC4CEB9FE1A85EC53)
MIN_BITS = 10


class HashedVisited:
    """Keys and their state ids in two parallel arrays of a power-of-two size, grown by doubling
    so that at most half the slots are used (short probe runs)."""

    def __init__(self, bits: int = MIN_BITS) -> None:
        self._allocate(max(MIN_BITS, bits))
        self._size = 0
        self._empty_id = -1  # the id of the key equal to the free-slot marker, if it is stored

    def __len__(self) -> int:
        return self._size + (self._empty_id >= 0)

    def _allocate(self, bits: int) -> None:
        self._bits = bits
        self._mask = (1 << bits) - 1
        self._keys = np.full(1 << bits, _EMPTY, dtype=np.uint64)
        self._ids = np.empty(1 << bits, dtype=np.int32)

    def _home(self, keys: np.ndarray) -> np.ndarray:
        """The first slot of each key: the top bits of a mixed key (every key bit matters)."""
        with np.errstate(over="ignore"):
            x = keys ^ (keys >> np.uint64(33))
            x *= _M1
            x ^= x >> np.uint64(29)
            x *= _M2
        return (x >> np.uint64(64 - self._bits)).astype(np.int64)

    def lookup(self, keys: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """For unique `keys`: (found mask, state id or -1, slot where a missing key would go).

        The slots are valid for `add` until the table changes.
        """
        n = len(keys)
        ids = np.full(n, -1, dtype=np.int64)
        free = np.zeros(n, dtype=np.int64)
        pending = np.arange(n)
        slot = self._home(keys)
        probe = keys
        while len(pending):
            at = self._keys[slot]
            hit = at == probe
            if hit.any():
                ids[pending[hit]] = self._ids[slot[hit]]
            empty = at == _EMPTY
            free[pending[empty]] = slot[empty]
            go = ~(hit | empty)
            pending, slot, probe = pending[go], (slot[go] + 1) & self._mask, probe[go]
        special = keys == _EMPTY
        if special.any():
            ids[special] = self._empty_id
        return ids >= 0, ids, free

    def add(self, keys: np.ndarray, ids: np.ndarray, slots: np.ndarray | None = None) -> None:
        """Insert unique keys not yet present with their ids, from `slots` of the last `lookup`
        when given (the first free slot of each key's probe run)."""
        special = keys == _EMPTY
        if special.any():
            self._empty_id = int(ids[special][0])
            keep = ~special
            keys, ids = keys[keep], ids[keep]
            slots = None if slots is None else slots[keep]
        if not len(keys):
            return
        need = self._size + len(keys)
        if 2 * need > len(self._keys):
            self._grow(need)
            slots = None
        self._place(keys, ids, self._home(keys) if slots is None else slots)
        self._size = need

    def _grow(self, need: int) -> None:
        used = self._keys != _EMPTY
        old_keys, old_ids = self._keys[used], self._ids[used]
        self._allocate(max(self._bits + 1, (2 * need - 1).bit_length()))
        self._place(old_keys, old_ids, self._home(old_keys))

    def _place(self, keys: np.ndarray, ids: np.ndarray, slot: np.ndarray) -> None:
        """Write keys known to be absent: on a free slot one of the keys aiming at it wins (the one
        read back), the others and those on a used slot move on to the next slot."""
        pending = np.arange(len(keys))
        while len(pending):
            free = self._keys[slot] == _EMPTY
            aim, where = pending[free], slot[free]
            self._keys[where] = keys[aim]
            won = self._keys[where] == keys[aim]
            self._ids[where[won]] = ids[aim[won]]
            moved = np.ones(len(pending), dtype=bool)
            moved[np.flatnonzero(free)[won]] = False
            pending, slot = pending[moved], (slot[moved] + 1) & self._mask
