"""A visited set of 64-bit keys as an open-addressing hash table, probed a whole batch at a time.

Membership costs about one random memory access per key (linear probing at most half full),
where the sorted runs of `visited.VisitedSet` cost a binary search per key and run. Keys are
raw uint64 words (one-word markings) or 64-bit hashes of wider ones; any value is a valid key.

A slot is two words, key then state id, so that a probe reads both from one cache line: the
table is too large for any cache, and these random reads are most of the search's time.
"""

from __future__ import annotations

import numpy as np

# Marks a free slot; a key of this value (the empty marking) is kept aside. Zero, so that a new
# table is calloc's lazily zeroed memory rather than a pass writing a marker into every slot.
_EMPTY = np.uint64(0)
_M1 = np.uint64(0xFF51AFD7ED558CCD)
_M2 = np.uint64(0xC4CEB9FE1A85EC53)
MIN_BITS = 10
_BLOCK = 1 << 16  # keys a growing table moves at once (temporaries well within the allocator's heap)


class HashedVisited:
    """Keys and their state ids in a (2^bits, 2) word table, grown by doubling so that at most
    half the slots are used (short probe runs)."""

    def __init__(self, bits: int = MIN_BITS) -> None:
        self._allocate(max(MIN_BITS, bits))
        self._size = 0
        self._empty_id = -1  # the id of the key equal to the free-slot marker, if it is stored

    def __len__(self) -> int:
        return self._size + (self._empty_id >= 0)

    def _allocate(self, bits: int) -> None:
        self._bits = bits
        self._mask = (1 << bits) - 1
        self._table = np.zeros((1 << bits, 2), dtype=np.uint64)
        self._flat = self._table.reshape(-1)  # key of slot s at 2s, its id at 2s + 1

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

        The slots are valid for `add` until the table changes; a found key's slot is meaningless.
        """
        slot = self._home(keys)
        # Most keys end at their home slot (a hit or a free slot): one pass over all of them,
        # then a probe loop over the few that met another key.
        at = np.take(self._table, slot, axis=0)
        hit = at[:, 0] == keys
        ids = np.where(hit, at[:, 1].view(np.int64), -1)
        pending = np.flatnonzero(~hit & (at[:, 0] != _EMPTY))
        step = (slot[pending] + 1) & self._mask
        probe = keys[pending]
        while len(pending):
            at = np.take(self._table, step, axis=0)
            hit = at[:, 0] == probe
            empty = at[:, 0] == _EMPTY
            ids[pending[hit]] = at[hit, 1].view(np.int64)
            slot[pending[empty]] = step[empty]
            go = ~(hit | empty)
            pending, step, probe = pending[go], (step[go] + 1) & self._mask, probe[go]
        special = keys == _EMPTY
        if special.any():
            ids[special] = self._empty_id
        return ids >= 0, ids, slot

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
        if 2 * need > len(self._table):
            self._grow(need)
            slots = None
        self._place(keys, ids.astype(np.uint64), self._home(keys) if slots is None else slots)
        self._size = need

    def _grow(self, need: int) -> None:
        old = self._table[self._table[:, 0] != _EMPTY]
        del self._table, self._flat  # freed before the larger table is made
        self._allocate(max(self._bits + 1, (2 * need - 1).bit_length()))
        self._build(old[:, 0], old[:, 1])

    def _build(self, keys: np.ndarray, ids: np.ndarray) -> None:
        """Write keys into an empty table in one pass, where inserting them one by one would put
        them: taken in order of their home slot, each goes to its home or just after the one
        before, whichever is later (a running maximum); those run past the end wrap round.

        One sort of plain integers orders them (home in the high half, index in the low); the rest
        goes a block at a time, so that no temporary is as large as the keys.
        """
        n = len(keys)
        packed = np.empty(n, dtype=np.int64)
        for lo in range(0, n, _BLOCK):
            hi = min(n, lo + _BLOCK)
            packed[lo:hi] = (self._home(keys[lo:hi]) << 32) | np.arange(lo, hi, dtype=np.int64)
        packed.sort()
        carry = -1  # the slot of the last key placed, minus its rank
        wrapped: list[tuple[np.ndarray, np.ndarray]] = []
        for lo in range(0, n, _BLOCK):
            block = packed[lo : lo + _BLOCK]
            order = block & 0xFFFFFFFF
            rank = np.arange(lo, lo + len(block), dtype=np.int64)
            room = (block >> 32) - rank
            room[0] = max(int(room[0]), carry)
            np.maximum.accumulate(room, out=room)
            carry = int(room[-1])
            at = room + rank
            inside = at <= self._mask
            if not inside.all():
                wrapped.append((order[~inside], at[~inside] & self._mask))
                order, at = order[inside], at[inside]
            self._flat[2 * at] = keys[order]
            self._flat[2 * at + 1] = ids[order]
        for order, at in wrapped:  # past the end: from slot 0 on, after the keys placed there
            self._place(keys[order], ids[order], at)

    def _place(self, keys: np.ndarray, ids: np.ndarray, slot: np.ndarray) -> None:
        """Write keys known to be absent: on a free slot one of the keys aiming at it wins (the one
        read back), the others and those on a used slot move on to the next slot."""
        flat = self._flat
        pending = np.arange(len(keys))
        while len(pending):
            where = 2 * slot
            free = flat[where] == _EMPTY
            aim, where = pending[free], where[free]
            flat[where] = keys[aim]
            won = flat[where] == keys[aim]
            flat[where[won] + 1] = ids[aim[won]]
            moved = np.ones(len(pending), dtype=bool)
            moved[np.flatnonzero(free)[won]] = False
            pending, slot = pending[moved], (slot[moved] + 1) & self._mask
