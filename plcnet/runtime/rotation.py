"""`--record-rotate SIZE|TIME`: when a daemon's recording starts a new, self-contained MCAP file.

Why: a service runs for weeks; one growing file can neither be copied off nor opened while the
run goes on. Rotation closes the file (summary, footer: a valid MCAP) and opens the next one with
the same metadata and attachments, so every file stands on its own.

SIZE is a number with B, kB/KB (1000), MB, GB or KiB (1024), MiB, GiB; TIME a number with s, m or
min, h or d. SIZE counts the recorded data, not a file's head (metadata and attachments, about
100 kB for the paper's cell), and what reached the file, so a file ends at the first chunk
boundary past SIZE. Times are the run's clock (real or simulated).
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

from plcnet.errors import InputError

SIZE_UNITS = {
    "b": 1, "kb": 1000, "mb": 1000**2, "gb": 1000**3, "kib": 1024, "mib": 1024**2, "gib": 1024**3,
}
TIME_UNITS = {"s": 1.0, "m": 60.0, "min": 60.0, "h": 3600.0, "d": 86400.0}
SMALLEST_SIZE = 4096  # a few chunks of frames: smaller files are all overhead
_SPEC = re.compile(r"\s*([0-9]+(?:\.[0-9]*)?|\.[0-9]+)\s*([A-Za-z]+)\s*")


@dataclass(frozen=True)
class Rotation:
    """Start a new file after `max_bytes` written or `max_seconds` of run time (one of them)."""

    text: str
    max_bytes: int | None = None
    max_seconds: float | None = None

    def due(self, size_bytes: int, age_s: float) -> bool:
        if self.max_bytes is not None:
            return size_bytes >= self.max_bytes
        return self.max_seconds is not None and age_s >= self.max_seconds


def parse_rotation(text: str) -> Rotation:
    """`64MB`, `512KiB`, `1h`, `30s`... or an InputError naming the option and what is wrong."""
    where = f"--record-rotate {text!r}"
    match = _SPEC.fullmatch(text)
    if match is None:
        raise InputError(f"{where}: expected a size (e.g. 64MB) or a time (e.g. 1h)")
    number, unit = float(match.group(1)), match.group(2)
    if unit.lower() in SIZE_UNITS and unit not in TIME_UNITS:
        size = int(number * SIZE_UNITS[unit.lower()])
        if size < SMALLEST_SIZE:
            raise InputError(f"{where}: a file needs at least {SMALLEST_SIZE} bytes")
        return Rotation(text, max_bytes=size)
    if unit in TIME_UNITS:
        seconds = number * TIME_UNITS[unit]
        if seconds <= 0:
            raise InputError(f"{where}: the time must be positive")
        return Rotation(text, max_seconds=seconds)
    known = ", ".join([*SIZE_UNITS, *TIME_UNITS])
    raise InputError(f"{where}: unknown unit {unit!r} (one of {known})")


def part_path(path: str | Path, index: int) -> Path:
    """File `index` (1, 2, ...) of a rotated recording: logs/run.mcap -> logs/run-0001.mcap."""
    path = Path(path)
    suffix = path.suffix or ".mcap"
    return path.with_name(f"{path.stem if path.suffix else path.name}-{index:04d}{suffix}")
