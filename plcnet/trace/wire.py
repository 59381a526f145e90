"""What a timed simulated wire predicts for the real bus: latency per identifier, load, arbitration.

From a recording's `/can/wire` records (`WireTiming`, written on a plcnet-sim wire with a bitrate):

- per identifier, the latency from a node queueing a frame to its last bit (p50, p99, max) and
  the arbitrations its frames lost while they waited;
- the bus load in windows of `window_s` (100 ms by default): the wire time of the frames inside
  each window (a frame's busy time ends with it, so it is split at the window edges), mean and
  worst, over every window from the first frame's start to the last frame's end;
- the error frames injected errors cost.

This is exact on the simulated wire (every bit, stuff bits included); on a recording from another
bus there is nothing to read, and `plcnet trace` estimates the load from the frames instead.
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Iterable
from dataclasses import dataclass

from plcnet.trace.records import NS_PER_S, WireTiming

WINDOW_S = 0.1


@dataclass(frozen=True)
class IdTiming:
    """Latency of one identifier's frames on the wire, in seconds, and its arbitration losses."""

    frames: int
    p50_s: float
    p99_s: float
    max_s: float
    losses: int


@dataclass(frozen=True)
class WireReport:
    frames: int
    by_id: dict[tuple[bool, int], IdTiming]  # (extended, id)
    window_s: float
    load_mean: float  # fraction of the wire's time, over the windows
    load_worst: float
    worst_window_s: float  # where the worst window begins, seconds since the first frame's start
    losses: int
    errors: int
    busy_s: float  # the wire time of every frame: its bits at the bitrate

    def to_json(self) -> dict[str, object]:
        return {
            "frames": self.frames, "window_s": self.window_s, "load_mean": self.load_mean,
            "load_worst": self.load_worst, "worst_window_s": self.worst_window_s,
            "arbitration_losses": self.losses, "error_frames": self.errors, "busy_s": self.busy_s,
            "latency": {
                (f"0x{frame_id:08X}" if extended else f"0x{frame_id:03X}"): {
                    "frames": t.frames, "p50_s": t.p50_s, "p99_s": t.p99_s, "max_s": t.max_s,
                    "losses": t.losses,
                }
                for (extended, frame_id), t in sorted(self.by_id.items())
            },
        }


def _nearest(ordered: list[int], fraction: float) -> int:
    """The nearest-rank percentile of sorted values (as numpy's method="nearest" on these)."""
    return ordered[min(len(ordered) - 1, max(0, round(fraction * (len(ordered) - 1))))]


def wire_report(records: Iterable[WireTiming], window_s: float = WINDOW_S) -> WireReport | None:
    """The wire's figures, or None for a recording without wire timing."""
    if window_s <= 0:
        raise ValueError(f"window_s {window_s}: must be positive")
    window_ns = round(window_s * NS_PER_S)
    latencies: defaultdict[tuple[bool, int], list[int]] = defaultdict(list)
    losses_by_id: defaultdict[tuple[bool, int], int] = defaultdict(int)
    busy_by_window: defaultdict[int, int] = defaultdict(int)  # ns of wire time in each window
    first = last = None
    frames = losses = errors = 0
    busy = 0.0
    for record in records:
        frames += 1
        key = (record.extended, record.frame_id)
        latencies[key].append(record.latency_ns)
        losses_by_id[key] += record.losses
        losses += record.losses
        errors += record.errors
        busy += record.busy_s
        end = record.time_ns
        begin = end - round(record.busy_s * NS_PER_S)
        first = begin if first is None else min(first, begin)
        last = end if last is None else max(last, end)
        while begin < end:  # the busy time, split at window edges
            window = begin // window_ns
            edge = min(end, (window + 1) * window_ns)
            busy_by_window[window] += edge - begin
            begin = edge
    if first is None or last is None:
        return None
    windows = range(first // window_ns, (last - 1) // window_ns + 1)
    loads = [busy_by_window.get(w, 0) / window_ns for w in windows]
    worst = max(range(len(loads)), key=loads.__getitem__)
    by_id = {}
    for key, values in latencies.items():
        values.sort()
        p50, p99 = _nearest(values, 0.5) / NS_PER_S, _nearest(values, 0.99) / NS_PER_S
        by_id[key] = IdTiming(len(values), p50, p99, values[-1] / NS_PER_S, losses_by_id[key])
    return WireReport(
        frames, by_id, window_s, sum(loads) / len(loads), loads[worst],
        (windows[worst] * window_ns - first) / NS_PER_S, losses, errors, busy,
    )
