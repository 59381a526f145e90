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

from collections import Counter, defaultdict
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


US = 1_000  # ns per microsecond: the latency histograms' resolution
REACH_WINDOWS = 10  # a frame's busy time reaches back at most this many windows before its end


class WireMeter:
    """The figures of `/can/wire` taken a record at a time, in log-time order (each frame at its
    end), in memory that does not grow with the recording: latency histograms per identifier
    (microseconds, min and max exact) and the busy time of the last few windows."""

    def __init__(self, window_s: float = WINDOW_S) -> None:
        if window_s <= 0:
            raise ValueError(f"window_s {window_s}: must be positive")
        self.window_s = window_s
        self._window_ns = round(window_s * NS_PER_S)
        self._latency: defaultdict[tuple[bool, int], Counter[int]] = defaultdict(Counter)
        self._extremes: dict[tuple[bool, int], list[int]] = {}  # min, max ns
        self._losses: Counter[tuple[bool, int]] = Counter()
        self._open: dict[int, int] = {}  # window -> busy ns, windows a later frame may still reach
        self._done_max = 0  # the busiest window closed so far (ns)
        self._done_at: int | None = None
        self._first: int | None = None
        self._last: int | None = None
        self.frames = self.losses = self.errors = 0
        self.busy_ns = 0

    def add(self, record: WireTiming) -> None:
        self.frames += 1
        key = (record.extended, record.frame_id)
        latency = record.latency_ns
        self._latency[key][latency // US] += 1
        extremes = self._extremes.get(key)
        if extremes is None:
            self._extremes[key] = [latency, latency]
        elif latency < extremes[0]:
            extremes[0] = latency
        elif latency > extremes[1]:
            extremes[1] = latency
        self._losses[key] += record.losses
        self.losses += record.losses
        self.errors += record.errors
        end = record.time_ns
        busy = round(record.busy_s * NS_PER_S)
        self.busy_ns += busy
        begin = end - busy
        self._first = begin if self._first is None else min(self._first, begin)
        self._last = end if self._last is None else max(self._last, end)
        size = self._window_ns
        while begin < end:  # the busy time, split at window edges
            window = begin // size
            edge = min(end, (window + 1) * size)
            self._open[window] = self._open.get(window, 0) + edge - begin
            begin = edge
        closing = end // size - REACH_WINDOWS
        for window in [w for w in self._open if w < closing]:
            self._close(window, self._open.pop(window))

    def _close(self, window: int, busy: int) -> None:
        if busy > self._done_max or self._done_at is None:
            self._done_max, self._done_at = busy, window

    def report(self) -> WireReport | None:
        """The figures so far, or None before the first record."""
        if self._first is None or self._last is None:
            return None
        size = self._window_ns
        worst, worst_at = self._done_max, self._done_at
        for window, busy in self._open.items():
            if worst_at is None or busy > worst:
                worst, worst_at = busy, window
        first_window, last_window = self._first // size, (self._last - 1) // size
        windows = last_window - first_window + 1
        by_id = {}
        for key, histogram in self._latency.items():
            low, high = self._extremes[key]
            p50, p99 = (min(high, max(low, _percentile(histogram, f) * US)) / NS_PER_S for f in (0.5, 0.99))
            by_id[key] = IdTiming(sum(histogram.values()), p50, p99, high / NS_PER_S, self._losses[key])
        return WireReport(
            self.frames, by_id, self.window_s, self.busy_ns / (windows * size), worst / size,
            ((worst_at or 0) * size - self._first) / NS_PER_S, self.losses, self.errors,
            self.busy_ns / NS_PER_S,
        )


def _percentile(histogram: Counter[int], fraction: float) -> int:
    """The nearest-rank percentile of the values a histogram counts."""
    total = sum(histogram.values())
    rank = min(total - 1, max(0, round(fraction * (total - 1))))
    seen = 0
    for value in sorted(histogram):
        seen += histogram[value]
        if seen > rank:
            return value
    return max(histogram)


def wire_report(records: Iterable[WireTiming], window_s: float = WINDOW_S) -> WireReport | None:
    """The wire's figures, or None for a recording without wire timing."""
    meter = WireMeter(window_s)
    for record in records:
        meter.add(record)
    return meter.report()
