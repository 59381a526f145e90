"""Words the run and replay output share: counts with their noun, and what a scan count counts.

On the simulated clock scans are event-driven (a controller scans a cycle only when there is
work), so a count of them is not the cycles elapsed; the output says so wherever it prints one.
A replay re-executes the scans with work of the recording (those that read frames or acted).
"""

from __future__ import annotations

CYCLES_WITH_WORK = "cycles with work"
EVENT_DRIVEN_SCANS = f"scans (event-driven: {CYCLES_WITH_WORK})"
EVERY_CYCLE_SCANS = "scans"


def plural(count: int, noun: str, nouns: str | None = None) -> str:
    """`1 workpiece`, `2 workpieces`, `0 workpieces`."""
    return f"{count} {noun if count == 1 else nouns or noun + 's'}"
