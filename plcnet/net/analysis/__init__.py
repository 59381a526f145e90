"""Analysis of nets (paper §3, last paragraphs): reachability graph with gates as free inputs,
safeness (contacts on guard places, such as a busy place, apart), deadlocks, liveness,
reversibility, invariants, conservativeness, capacity control.

The reachability search is vectorised over whole frontiers with numpy (`reachability.py`); the
plain one-state-at-a-time search in `plain.py` is the reference it is tested and measured against.
"""

from plcnet.net.analysis.capacity import add_capacity_place
from plcnet.net.analysis.conservation import is_conservative
from plcnet.net.analysis.invariants import (
    Invariant,
    InvariantLimit,
    place_invariants,
    transition_invariants,
)
from plcnet.net.analysis.reachability import (
    DEFAULT_STATE_LIMIT,
    ReachabilityGraph,
    StateLimitReached,
    explore,
    reachable_markings,
)
from plcnet.net.analysis.report import Contact, Report, Unsafe, analyse

__all__ = [
    "DEFAULT_STATE_LIMIT",
    "Contact",
    "Invariant",
    "InvariantLimit",
    "ReachabilityGraph",
    "Report",
    "StateLimitReached",
    "Unsafe",
    "add_capacity_place",
    "analyse",
    "explore",
    "is_conservative",
    "place_invariants",
    "reachable_markings",
    "transition_invariants",
]
