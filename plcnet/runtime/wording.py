"""Words the run and replay output share: counts with their noun, and what a scan count counts.

On the simulated clock scans are event-driven (a controller scans a cycle only when there is
work), so a count of them is not cycles elapsed; the output says so wherever it prints one.
"""

from __future__ import annotations

EVENT_DRIVEN_SCANS = "scans (event-driven: cycles with work)"
EVERY_CYCLE_SCANS = "scans"
REPLAYED_SCANS = "scans (cycles with work)"


def plural(count: int, noun: str, nouns: str | None = None) -> str:
    """`1 workpiece`, `2 workpieces`, `0 workpieces`."""
    return f"{count} {noun if count == 1 else nouns or noun + 's'}"
