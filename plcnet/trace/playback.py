"""Playing recorded CAN frames onto a bus with their original timing, like can-utils' canplayer.

Frame k is due at start + (t_k - t_0) / speed, an absolute deadline, so the error of one frame
never adds to the next ones (sleeping the gaps would drift by the sum of every oversleep). The
player sleeps to about a millisecond before a deadline, then yields the processor in a short spin
until it, so a frame goes out within tens of microseconds of its due time on an idle machine.
Every frame's lateness (send time minus deadline) is measured and summarised.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass

import can
import numpy as np

SPIN_S = 0.001  # sleep to this close to a deadline, then spin
SEND_TIMEOUT_S = 0.1


@dataclass(frozen=True)
class PlaybackReport:
    """How many frames went out, how many did not, and how late they went, in seconds."""

    sent: int
    failed: int
    duration_s: float
    lateness_p50_s: float
    lateness_p99_s: float
    lateness_max_s: float
    last_error: str | None = None

    def line(self) -> str:
        text = (
            f"{self.sent} frame{'' if self.sent == 1 else 's'} in {self.duration_s:.3f} s; "
            f"lateness p50 {self.lateness_p50_s * 1e3:.3f} ms, "
            f"p99 {self.lateness_p99_s * 1e3:.3f} ms, max {self.lateness_max_s * 1e3:.3f} ms"
        )
        if self.failed:
            text += f"; {self.failed} frame{'' if self.failed == 1 else 's'} not sent ({self.last_error})"
        return text


def _for_sending(msg: can.Message) -> can.Message:
    """A copy to send: no channel (the bus's own), not marked as received."""
    return can.Message(
        arbitration_id=msg.arbitration_id,
        is_extended_id=msg.is_extended_id,
        is_remote_frame=msg.is_remote_frame,
        is_error_frame=msg.is_error_frame,
        is_fd=msg.is_fd,
        bitrate_switch=msg.bitrate_switch,
        error_state_indicator=msg.error_state_indicator,
        dlc=msg.dlc,
        data=msg.data,
        check=False,
    )


def wait_until(deadline: float, clock: Callable[[], float] = time.perf_counter) -> float:
    """Sleep, then spin, until `clock()` reaches `deadline`; the time it returned at."""
    while True:
        now = clock()
        remaining = deadline - now
        if remaining <= 0:
            return now
        if remaining > SPIN_S:
            time.sleep(remaining - SPIN_S)
        else:
            time.sleep(0)


def play(
    frames: Iterable[can.Message],
    bus: can.BusABC,
    speed: float = 1.0,
    clock: Callable[[], float] = time.perf_counter,
    stop: Callable[[], bool] | None = None,
) -> PlaybackReport:
    """Send `frames` (their `timestamp` is the recorded time) at `speed` times the recorded pace."""
    if not speed > 0:
        raise ValueError("speed must be positive")
    lateness: list[float] = []
    failed = 0
    last_error: str | None = None
    first: float | None = None
    start = clock()
    for msg in frames:
        if stop is not None and stop():
            break
        if first is None:
            first = msg.timestamp
            start = clock()
        deadline = start + (msg.timestamp - first) / speed
        wait_until(deadline, clock)
        outgoing = _for_sending(msg)
        sent_at = clock()
        try:
            bus.send(outgoing, timeout=SEND_TIMEOUT_S)
        except (can.CanError, OSError, ValueError) as exc:
            failed += 1
            last_error = " ".join(str(exc).split()) or type(exc).__name__
            continue
        lateness.append(sent_at - deadline)
    duration = clock() - start
    p50, p99, worst = (
        np.percentile(lateness, [50, 99, 100], method="nearest") if lateness else (0.0, 0.0, 0.0)
    )
    return PlaybackReport(
        sent=len(lateness),
        failed=failed,
        duration_s=duration,
        lateness_p50_s=float(p50),
        lateness_p99_s=float(p99),
        lateness_max_s=float(worst),
        last_error=last_error,
    )
