"""Conservativeness of a set of places: is the weighted token sum over it constant?"""

from __future__ import annotations

from collections.abc import Iterable, Mapping

import numpy as np

from plcnet.errors import NetError
from plcnet.net.analysis.compiled import CompiledNet
from plcnet.net.analysis.reachability import StateLimitReached
from plcnet.net.model import Net


def is_conservative(
    net: Net, places: Iterable[str] | Mapping[str, int], report: object | None = None
) -> bool:
    """True when sum(weight * tokens) over `places` is the same in every reachable marking.

    `places` is a collection of names (weight 1 each) or a name -> weight mapping. A P-invariant
    proves it without exploring; otherwise the reachable markings decide (those of `report`, a
    `Report` of this net, when given). Raises `StateLimitReached` when the structure does not
    prove it and the reachable set is incomplete with no counterexample in the part seen.
    """
    weights = dict(places) if isinstance(places, Mapping) else dict.fromkeys(places, 1)
    compiled = CompiledNet.of(net)
    vector = np.zeros(compiled.n_places, dtype=np.int64)
    for name, weight in weights.items():
        if name not in net.place_index:
            raise NetError(f"unknown place {name!r}", where=f"net {net.name}")
        vector[net.place_index[name]] = int(weight)
    if not np.any(compiled.incidence[compiled.fireable] @ vector):
        return True
    graph = getattr(report, "graph", None)
    if graph is None:
        from plcnet.net.analysis.reachability import explore

        graph = explore(compiled)
    sums = graph.tokens() @ vector
    if np.any(sums != sums[0]):
        return False
    if not graph.complete:
        raise StateLimitReached(
            f"net {net.name}: no invariant proves it and the state limit cut the search short"
        )
    return True
