"""How long a global transition takes to fire once its last participant said it was ready.

A coordinated global transition fires when the coordinator has every participant's Report and
sends Fire; a direct one when the two machines' Sync request and reply have crossed. For each
participant's firing of a global transition, the time since the last Report (or Sync) of that
transition before it is what the bus and the scans cost the round: the figure that says whether
a slower bus or a longer cycle would hold the cell up.
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Iterable, Mapping
from dataclasses import dataclass

from plcnet.trace.records import NS_PER_S


@dataclass(frozen=True)
class RoundLatency:
    """From the last Report/Sync of a global transition to each participant's firing of it."""

    gid: str
    firings: int
    p50_s: float
    max_s: float
    by_node_max_s: dict[str, float]


def round_latencies(
    announcements: Iterable[tuple[int, int]],
    firings: Iterable[tuple[int, str, str]],
    gids: Mapping[int, str],
) -> dict[str, RoundLatency]:
    """`announcements`: (time ns, global number) of every Report and Sync frame; `firings`:
    (time ns, node, gid) of every part of a global transition fired; `gids`: number -> gid.
    Both in time order. A firing with no announcement before it (a recording cut in a round) is
    left out."""
    last: dict[str, int] = {}
    samples: defaultdict[str, list[tuple[int, str]]] = defaultdict(list)
    pending = iter(announcements)
    upcoming = next(pending, None)
    for time_ns, node, gid in firings:
        while upcoming is not None and upcoming[0] <= time_ns:
            name = gids.get(upcoming[1])
            if name is not None:
                last[name] = upcoming[0]
            upcoming = next(pending, None)
        since = last.get(gid)
        if since is not None:
            samples[gid].append((time_ns - since, node))
    result = {}
    for gid, values in sorted(samples.items()):
        ordered = sorted(delay for delay, _ in values)
        worst: dict[str, float] = {}
        for delay, node in values:
            worst[node] = max(worst.get(node, 0.0), delay / NS_PER_S)
        result[gid] = RoundLatency(gid, len(values), ordered[(len(ordered) - 1) // 2] / NS_PER_S,
                                   ordered[-1] / NS_PER_S, dict(sorted(worst.items())))
    return result
