"""How long a global transition takes to fire once its last participant said it was ready.

A coordinated global transition fires when the coordinator has every participant's Report and
sends Fire; a direct one when the two machines' Sync request and reply have crossed. For each
participant's firing of a global transition, the time since the last Report (or Sync) of that
transition before it is what the bus and the scans cost the round: the figure that says whether
a slower bus or a longer cycle would hold the cell up.

`RoundTimer` takes the recording in log-time order, a record at a time, and keeps a histogram
(microseconds) per transition, so its memory does not grow with the recording's length.
"""

from __future__ import annotations

from collections import Counter, defaultdict
from collections.abc import Callable, Iterable
from dataclasses import dataclass

US = 1_000  # ns per microsecond: the histogram's resolution


@dataclass(frozen=True)
class RoundLatency:
    """From the last Report/Sync of a global transition to each participant's firing of it."""

    gid: str
    firings: int
    p50_s: float
    max_s: float
    by_node_max_s: dict[str, float]

    def to_json(self) -> dict[str, object]:
        return {"firings": self.firings, "p50_s": self.p50_s, "max_s": self.max_s,
                "by_node_max_s": self.by_node_max_s}


@dataclass(frozen=True)
class Announcer:
    """Which 11-bit identifiers announce a global transition (Reports, Syncs) and the global
    number a frame of one carries (from the cell DBC: its `GlobalId` or `SyncId`)."""

    ids: frozenset[int]
    number: Callable[[int, bytes], int | None]


def global_number(gid: str) -> int | None:
    """The number a global transition has on the bus: G7 -> 7 (the plan's numbering)."""
    digits = gid[1:] if gid[:1] == "G" else ""
    return int(digits) if digits.isdigit() else None


class RoundTimer:
    """Announcements (Report, Sync) and firings of global transitions, in log-time order."""

    def __init__(self) -> None:
        self._last: dict[int, int] = {}  # global number -> time of its last announcement
        self._delays: defaultdict[str, Counter[int]] = defaultdict(Counter)  # gid -> us -> count
        self._worst: defaultdict[str, dict[str, int]] = defaultdict(dict)  # gid -> node -> ns

    def announced(self, time_ns: int, number: int) -> None:
        self._last[number] = time_ns

    def fired(self, time_ns: int, node: str, gid: str) -> None:
        number = global_number(gid)
        since = None if number is None else self._last.get(number)
        if since is None:  # no announcement before it: a recording that begins inside a round
            return
        delay = time_ns - since
        self._delays[gid][delay // US] += 1
        worst = self._worst[gid]
        if delay > worst.get(node, -1):
            worst[node] = delay

    def results(self) -> dict[str, RoundLatency]:
        out = {}
        for gid in sorted(self._delays, key=lambda g: (global_number(g) or 0, g)):
            histogram = self._delays[gid]
            total = sum(histogram.values())
            rank, seen, median = (total - 1) // 2, 0, 0
            for value in sorted(histogram):
                seen += histogram[value]
                if seen > rank:
                    median = value
                    break
            worst = self._worst[gid]
            out[gid] = RoundLatency(gid, total, median * US / 1e9, max(worst.values()) / 1e9,
                                    {node: worst[node] / 1e9 for node in sorted(worst)})
        return out


def round_latencies(
    announcements: Iterable[tuple[int, int]], firings: Iterable[tuple[int, str, str]]
) -> dict[str, RoundLatency]:
    """`announcements`: (time ns, global number) of every Report and Sync frame; `firings`:
    (time ns, node, gid) of every part of a global transition fired; both in time order (an
    announcement at a firing's time counts as before it)."""
    timer = RoundTimer()
    pending = iter(announcements)
    upcoming = next(pending, None)
    for time_ns, node, gid in firings:
        while upcoming is not None and upcoming[0] <= time_ns:
            timer.announced(*upcoming)
            upcoming = next(pending, None)
        timer.fired(time_ns, node, gid)
    return timer.results()
