"""A failing schedule cut down to the fewest of its faults that still fail, as hypothesis shrinks
an example: first halves of it, then one fault at a time, until no fault can go.

Every candidate is a real run (`Schedule.only`: the drawn faults at some indices, the rest of the
run the same), so what is left is a reproducer: `plcnet fuzz CELL --seed S --keep I,J`.
"""

from __future__ import annotations

from collections.abc import Callable

from plcnet.fuzz.runner import Outcome
from plcnet.fuzz.schedule import Schedule

MAX_TRIES = 48  # runs a shrink may take (a schedule has at most a handful of faults)


def shrink(failing: Outcome, rerun: Callable[[Schedule], Outcome],
           max_tries: int = MAX_TRIES) -> tuple[Outcome, int]:
    """The smallest failing outcome found from `failing` by removing faults, and the runs it took."""
    best = failing
    tries = 0

    def attempt(keep: tuple[int, ...]) -> bool:
        nonlocal best, tries
        if tries >= max_tries:
            return False
        tries += 1
        outcome = rerun(best.schedule.only(keep))
        if outcome.failed:
            best = outcome
            return True
        return False

    kept = best.schedule.indices
    if len(kept) > 2:  # halves first: most failures need few faults
        half = len(kept) // 2
        for part in (kept[:half], kept[half:]):
            if attempt(part):
                break
    changed = True
    while changed and tries < max_tries:
        changed = False
        kept = best.schedule.indices
        for index in reversed(kept):
            if len(kept) > 0 and attempt(tuple(i for i in kept if i != index)):
                changed = True
                break
    return best, tries
