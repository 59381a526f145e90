"""Minimal semi-positive place and transition invariants (semiflows) by the Farkas algorithm
with the Martinez–Silva minimal-support pruning, in exact integer arithmetic.

Each step eliminates one column of the incidence matrix by combining rows of opposite sign, then
keeps only rows of minimal support: those are the extreme rays of the cone built so far, so
nothing is lost and the row count stays as small as the problem allows. A size limit on the rows
(and on the coefficients, to stay exact in int64) stops hopeless cases with a clear message.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from plcnet.net.analysis.compiled import CompiledNet
from plcnet.net.model import Net

DEFAULT_ROW_LIMIT = 5_000
_COEFFICIENT_LIMIT = 1 << 30


class InvariantLimit(Exception):
    """The computation outgrew the size limit; the message says which and how far."""


@dataclass(frozen=True)
class Invariant:
    """A semi-positive vector over place (or transition) names; only the support is listed."""

    weights: tuple[tuple[str, int], ...]
    value: int | None = None  # for place invariants: the constant weighted token sum

    @property
    def support(self) -> frozenset[str]:
        return frozenset(name for name, _ in self.weights)

    def as_dict(self) -> dict[str, int]:
        return dict(self.weights)

    def describe(self) -> str:
        """`2·p1 + p3 = 4` (place invariants) or `t1 + t2` (transition invariants)."""
        terms = " + ".join(name if w == 1 else f"{w}·{name}" for name, w in self.weights)
        return terms if self.value is None else f"{terms} = {self.value}"

    def to_json(self) -> dict:
        data: dict = {"weights": self.as_dict()}
        if self.value is not None:
            data["value"] = self.value
        return data


def place_invariants(net: Net | CompiledNet, row_limit: int = DEFAULT_ROW_LIMIT) -> tuple[Invariant, ...]:
    """Minimal semi-positive y with y·C = 0: weighted token sums no firing changes."""
    compiled = net if isinstance(net, CompiledNet) else CompiledNet.of(net)
    rays = semiflows(compiled.incidence.T, row_limit, "place invariants")
    names = compiled.place_names()
    return tuple(Invariant(_weights(names, ray), int(ray @ compiled.initial)) for ray in rays)


def transition_invariants(
    net: Net | CompiledNet, row_limit: int = DEFAULT_ROW_LIMIT
) -> tuple[Invariant, ...]:
    """Minimal semi-positive x with C·x = 0: firing counts that reproduce a marking."""
    compiled = net if isinstance(net, CompiledNet) else CompiledNet.of(net)
    rays = semiflows(compiled.incidence, row_limit, "transition invariants")
    names = compiled.transition_names()
    return tuple(Invariant(_weights(names, ray)) for ray in rays)


def _weights(names: list[str], ray: np.ndarray) -> tuple[tuple[str, int], ...]:
    return tuple((names[i], int(ray[i])) for i in np.flatnonzero(ray))


def semiflows(matrix: np.ndarray, row_limit: int, what: str = "invariants") -> np.ndarray:
    """Minimal-support semi-positive integer y (rows of the result) with y @ matrix = 0."""
    n_rows, n_columns = matrix.shape
    rest = matrix.astype(np.int64).copy()  # the columns still to eliminate
    basis = np.eye(n_rows, dtype=np.int64)  # the identity part: the combination so far
    remaining = list(range(n_columns))
    while remaining:
        column = _cheapest(rest, remaining)
        remaining.remove(column)
        values = rest[:, column]
        positive, negative = np.flatnonzero(values > 0), np.flatnonzero(values < 0)
        zero = np.flatnonzero(values == 0)
        produced = len(zero) + len(positive) * len(negative)
        if produced > row_limit:
            raise InvariantLimit(
                f"{what}: {produced} candidate rows exceed the limit of {row_limit} "
                f"({n_columns - len(remaining)} of {n_columns} columns eliminated)"
            )
        old_rest, old_basis = rest[zero], basis[zero]
        if len(positive) and len(negative):
            _check_size(rest, basis, what)
            p, q = np.meshgrid(positive, negative, indexing="ij")
            p, q = p.ravel(), q.ravel()
            scale_p = -values[q][:, None]
            scale_q = values[p][:, None]
            new_rest, new_basis = _normalise(
                scale_p * rest[p] + scale_q * rest[q], scale_p * basis[p] + scale_q * basis[q]
            )
            keep = _extreme(new_basis != 0, old_basis != 0)
            rest = np.concatenate([old_rest, new_rest[keep]])
            basis = np.concatenate([old_basis, new_basis[keep]])
        else:
            rest, basis = old_rest, old_basis
    if n_rows == 0:  # no places (or no transitions): nothing to combine, and lexsort needs a key
        return basis
    order = np.lexsort(basis.T[::-1] == 0)
    return basis[order]


def _cheapest(rest: np.ndarray, remaining: list[int]) -> int:
    """The column whose elimination creates the fewest rows (a standard heuristic)."""
    block = rest[:, remaining]
    positives = (block > 0).sum(axis=0)
    negatives = (block < 0).sum(axis=0)
    growth = positives * negatives - positives - negatives
    return remaining[int(np.argmin(growth))]


def _check_size(rest: np.ndarray, basis: np.ndarray, what: str) -> None:
    largest = max(int(np.abs(rest).max(initial=0)), int(basis.max(initial=0)))
    if largest >= _COEFFICIENT_LIMIT:
        raise InvariantLimit(f"{what}: coefficients above {_COEFFICIENT_LIMIT} (size limit)")


def _normalise(rest: np.ndarray, basis: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Divide every row by the gcd of its entries."""
    if not len(basis):
        return rest, basis
    divisor = np.gcd.reduce(np.concatenate([basis, np.abs(rest)], axis=1), axis=1)
    divisor[divisor == 0] = 1
    return rest // divisor[:, None], basis // divisor[:, None]


def _pack(support: np.ndarray) -> np.ndarray:
    """Bool rows -> rows of uint64 words (padding bits zero)."""
    n, width = support.shape
    padded = np.zeros((n, ((width + 63) // 64) * 64), dtype=bool)
    padded[:, :width] = support
    return np.packbits(padded, axis=1, bitorder="little").view(np.uint64)


def _extreme(new: np.ndarray, old: np.ndarray) -> np.ndarray:
    """Indices of the new rows to keep: one per support, and only where no other row's support
    (old or new) lies inside it. Old rows that survive an elimination step stay extreme rays, so
    only the new ones need testing.
    """
    if not len(new):
        return np.arange(0)
    packed_new = _pack(new)
    keys = np.ascontiguousarray(packed_new).view(np.dtype((np.void, packed_new.shape[1] * 8)))
    _, first = np.unique(keys[:, 0], return_index=True)
    first = np.sort(first)
    packed_new = packed_new[first]
    others = np.concatenate([_pack(old), packed_new]) if len(old) else packed_new
    own = len(old) + np.arange(len(first))
    keep = np.ones(len(first), dtype=bool)
    words = others.shape[1]
    chunk = max(1, (1 << 23) // max(1, len(others) * words))
    for lo in range(0, len(first), chunk):
        block = packed_new[lo : lo + chunk]
        # others[k] inside block[i]  <=>  others[k] & ~block[i] == 0 in every word
        inside = np.ones((len(block), len(others)), dtype=bool)
        for w in range(words):
            inside &= (others[None, :, w] & ~block[:, None, w]) == 0
        inside[np.arange(len(block)), own[lo : lo + chunk]] = False
        keep[lo : lo + chunk] = ~inside.any(axis=1)
    return first[keep]
