"""How markings are held as rows of uint64 words and expanded a whole frontier at a time.

`BitEncoding`: one bit per place (safe nets, and ordinary P/T nets while they stay 1-bounded);
a transition is tested on every frontier row with two mask operations and fired with two more.
`CountEncoding`: one small unsigned integer per place packed into the words (P/T nets with
weights or several tokens); it widens its integer type when a count outgrows it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from plcnet.net.analysis.compiled import CompiledNet

# Elements of one (frontier rows x transitions) temporary: bounds the memory of a chunk, but a
# chunk has at least MIN_CHUNK rows so that per-call overhead stays small on wide nets.
CHUNK_ELEMENTS = 1 << 18
MIN_CHUNK = 2048


class NeedCounting(Exception):
    """A P/T net expanded with bits reached a second token: redo it with counts."""


class NeedWider(Exception):
    """A token count outgrew the integer type: redo it with a wider one."""


@dataclass(frozen=True)
class Expansion:
    """The successors of a chunk of frontier rows, in (row, transition) order."""

    source: np.ndarray  # row index within the chunk
    transition: np.ndarray  # transition index
    successors: np.ndarray  # (edges, width) uint64
    would_overflow: tuple[int, int, int] | None = None  # (row, transition, place), safe nets
    # Pairs a marked guard place blocks: (rows, transitions, (pairs, width) marked output places).
    contacts: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None


def _pack_bits(vectors: np.ndarray, width: int) -> np.ndarray:
    """(n, P) 0/1 -> (n, width) uint64, place p at bit p % 64 of word p // 64."""
    n, n_places = vectors.shape
    words = np.zeros((n, width), dtype=np.uint64)
    for p in range(n_places):
        bit = np.uint64(1) << np.uint64(p % 64)
        words[:, p // 64] |= np.where(vectors[:, p] > 0, bit, np.uint64(0))
    return words


def transition_dtype(n_transitions: int) -> np.dtype:
    """The narrowest signed integer holding every transition index and -1 (no transition): the
    edge labels are one per edge, a large part of a big graph's memory."""
    for dtype in (np.int8, np.int16):
        if n_transitions <= np.iinfo(dtype).max:
            return np.dtype(dtype)
    return np.dtype(np.int32)


def _pairs(enabled: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(row, column) of every True of a C-ordered 2-D bool array, in row-major order: like
    np.nonzero, from the flat positions, which numpy finds about twice as fast."""
    flat = np.flatnonzero(enabled)
    return np.divmod(flat, max(1, enabled.shape[1]))


class BitEncoding:
    """Markings as bitsets. Safe nets use the paper's rule, P/T nets the standard one.

    `guards` (one bool per place, safe nets only) marks the places whose being marked is meant
    to block a transition: a pair a marked guard blocks is a contact, not an overflow.
    """

    name = "bits"

    def __init__(self, compiled: CompiledNet, guards: np.ndarray | None = None) -> None:
        self.compiled = compiled
        self.n_places = compiled.n_places
        self.width = max(1, (self.n_places + 63) // 64)
        pre = (compiled.pre > 0).astype(np.int64)
        post = (compiled.post > 0).astype(np.int64)
        pure_post = post * (1 - pre)
        keep = compiled.fireable
        self.transitions = np.flatnonzero(keep).astype(transition_dtype(compiled.n_transitions))
        self.pre = _pack_bits(pre[keep], self.width)
        self.post = _pack_bits(post[keep], self.width)
        self.pure_post = _pack_bits(pure_post[keep], self.width)
        self.not_pre = ~self.pre
        self.paper_rule = compiled.safe_semantics
        guard = np.zeros(self.n_places, dtype=bool) if guards is None else np.asarray(guards, dtype=bool)
        self.guarded = bool(guard.any())
        self.not_guard = ~_pack_bits(guard[None, :], self.width)[0]
        self.chunk = max(
            min(MIN_CHUNK, CHUNK_ELEMENTS),
            CHUNK_ELEMENTS // max(1, len(self.transitions) * self.width),
        )

    def encode(self, tokens: np.ndarray) -> np.ndarray:
        return _pack_bits(np.atleast_2d(tokens), self.width)

    def tokens(self, rows: np.ndarray) -> np.ndarray:
        """(n, width) words -> (n, P) token counts (0/1)."""
        bits = np.unpackbits(rows.astype("<u8").view(np.uint8), axis=1, bitorder="little")
        return bits[:, : self.n_places].astype(np.int64)

    def expand(self, rows: np.ndarray, want_witness: bool) -> Expansion:
        # One mask test per transition over the whole chunk finds the (row, transition) pairs
        # with every input marked; the pure outputs are then tested on those pairs only.
        source, column_index = _pairs(self._test(rows, self.pre, self.pre))
        marked = rows[source]
        blocked = np.any(marked & self.pure_post[column_index], axis=1)
        witness = contacts = None
        if blocked.any():
            if not self.paper_rule:
                raise NeedCounting
            overflowing = blocked
            if self.guarded:
                overflowing, contacts = self._split(source, column_index, marked, blocked)
            if want_witness and overflowing.any():
                first = int(np.argmax(overflowing))
                column = int(column_index[first])
                hit = marked[first : first + 1] & self.pure_post[column : column + 1] & self.not_guard
                place = int(np.flatnonzero(self.tokens(hit)[0])[0])
                witness = (int(source[first]), int(self.transitions[column]), place)
            free = ~blocked
            source, column_index, marked = source[free], column_index[free], marked[free]
        successors = (marked & self.not_pre[column_index]) | self.post[column_index]
        return Expansion(source, self.transitions[column_index], successors, witness, contacts)

    def _split(
        self, source: np.ndarray, column_index: np.ndarray, marked: np.ndarray, blocked: np.ndarray
    ) -> tuple[np.ndarray, tuple[np.ndarray, np.ndarray, np.ndarray] | None]:
        """The blocked pairs a marked guard blocks (contacts), and the others (overflows).

        A marked guard is the design saying "not now": the pair is blocked on purpose whatever
        else is marked. A place it guards that would overflow once the guard clears is still found,
        in the marking where the guard is clear.
        """
        at = np.flatnonzero(blocked)
        hits = marked[at] & self.pure_post[column_index[at]]
        on_guard = np.any(hits & ~self.not_guard, axis=1)
        guarded = at[on_guard]
        if not len(guarded):
            return blocked, None
        overflowing = blocked.copy()
        overflowing[guarded] = False
        contacts = (source[guarded], self.transitions[column_index[guarded]], hits[on_guard])
        return overflowing, contacts

    def _test(self, rows: np.ndarray, mask: np.ndarray, expect: np.ndarray) -> np.ndarray:
        """(rows x transitions) bool: row & mask == expect in every word."""
        result = (rows[:, 0:1] & mask[:, 0]) == expect[:, 0]
        for w in range(1, self.width):
            result &= (rows[:, w : w + 1] & mask[:, w]) == expect[:, w]
        return result


_WIDER = {np.uint8: np.uint16, np.uint16: np.uint32}


class CountEncoding:
    """Markings as vectors of token counts, standard P/T firing with arc weights."""

    def __init__(self, compiled: CompiledNet, dtype: type = np.uint8) -> None:
        self.compiled = compiled
        self.dtype = np.dtype(dtype)
        self.name = f"counts({self.dtype.name})"
        self.n_places = compiled.n_places
        item = self.dtype.itemsize
        self.width = max(1, (self.n_places * item + 7) // 8)
        self.padded = self.width * 8 // item
        keep = compiled.fireable
        self.transitions = np.flatnonzero(keep).astype(transition_dtype(compiled.n_transitions))
        self.pre = compiled.pre[keep]
        self.delta = (compiled.post - compiled.pre)[keep]
        self.inputs = [np.flatnonzero(row) for row in self.pre]
        self.maximum = int(np.iinfo(self.dtype).max)
        self.chunk = max(
            min(MIN_CHUNK, CHUNK_ELEMENTS),
            CHUNK_ELEMENTS // max(1, len(self.transitions) + self.n_places),
        )

    def wider(self) -> CountEncoding:
        wider = _WIDER.get(self.dtype.type)
        if wider is None:
            raise OverflowError(f"a place holds more than {self.maximum} tokens")
        return CountEncoding(self.compiled, wider)

    def encode(self, tokens: np.ndarray) -> np.ndarray:
        tokens = np.atleast_2d(tokens)
        if tokens.max(initial=0) > self.maximum:
            raise NeedWider
        counts = np.zeros((len(tokens), self.padded), dtype=self.dtype)
        counts[:, : self.n_places] = tokens
        return counts.view(np.uint64)

    def tokens(self, rows: np.ndarray) -> np.ndarray:
        return np.ascontiguousarray(rows).view(self.dtype)[:, : self.n_places].astype(np.int64)

    def expand(self, rows: np.ndarray, want_witness: bool) -> Expansion:
        counts = np.ascontiguousarray(rows).view(self.dtype)[:, : self.n_places]
        enabled = np.ones((len(rows), len(self.transitions)), dtype=bool)
        for column, places in enumerate(self.inputs):
            if len(places):
                need = self.pre[column, places]
                enabled[:, column] = np.all(counts[:, places] >= need, axis=1)
        source, column_index = _pairs(enabled)
        successors = counts[source].astype(np.int64) + self.delta[column_index]
        if successors.size and successors.max() > self.maximum:
            raise NeedWider
        packed = np.zeros((len(source), self.padded), dtype=self.dtype)
        packed[:, : self.n_places] = successors
        return Expansion(source, self.transitions[column_index], packed.view(np.uint64))
