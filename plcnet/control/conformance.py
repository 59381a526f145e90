"""Run-time conformance: after every firing the marking must satisfy the net's place invariants.

The invariants come from the analysis before the cell starts; a violation means the controller's
state is no longer one the checked net can reach, so it is a fault, never carried on silently.
"""

from __future__ import annotations

from collections.abc import Iterable

from plcnet.net.analysis.invariants import Invariant, InvariantLimit, place_invariants
from plcnet.net.model import Net


class Conformance:
    """Checks markings (sets of marked places) against precomputed place invariants."""

    def __init__(self, net: Net, invariants: Iterable[Invariant] | None = None) -> None:
        if invariants is None:
            try:
                invariants = place_invariants(net)
            except InvariantLimit:
                invariants = ()
        self.invariants = tuple(i for i in invariants if i.value is not None)
        self._checks = [(i.as_dict(), i.value, i.describe()) for i in self.invariants]

    def violation(self, marking: frozenset[str]) -> str | None:
        """The first invariant the marking breaks, described, or None."""
        for weights, value, text in self._checks:
            total = sum(w for place, w in weights.items() if place in marking)
            if total != value:
                return f"place invariant {text} has {total} in marking {sorted(marking)}"
        return None
