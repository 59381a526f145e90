"""A failing schedule cut down to the fewest of its faults that still fail, then to the shortest
windows, as hypothesis shrinks an example: first halves of it, then one fault at a time, until no
fault can go; then each remaining fault's window halved (its first half, else its second), while
the run still fails, down to `MIN_SHARE` of the window drawn.

Every candidate is a real run (`Schedule.only`: the drawn faults at some indices, some windows
cut, the rest of the run the same), so what is left is a reproducer: `plcnet fuzz CELL --seed S
--keep I,J@0.5-0.75`.
"""

from __future__ import annotations

from collections.abc import Callable

from plcnet.fuzz.runner import Outcome
from plcnet.fuzz.schedule import Cut, Schedule

MAX_TRIES = 48  # runs a shrink may take (a schedule has at most a handful of faults)
MIN_SHARE = 1 / 16  # a window is not cut below this share of the one drawn


def shrink(failing: Outcome, rerun: Callable[[Schedule], Outcome],
           max_tries: int = MAX_TRIES) -> tuple[Outcome, int]:
    """The smallest failing outcome found from `failing` (fewest faults, then shortest windows),
    and the runs it took."""
    best = failing
    tries = 0

    def attempt(keep: tuple[int, ...], cuts: tuple[Cut, ...] = ()) -> bool:
        nonlocal best, tries
        if tries >= max_tries:
            return False
        tries += 1
        outcome = rerun(best.schedule.only(keep, cuts))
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
            if attempt(tuple(i for i in kept if i != index)):
                changed = True
                break
    for index in best.schedule.indices:
        if best.schedule.drawn[index].duration:
            _shorten(index, best.schedule, attempt)
    return best, tries


Attempt = Callable[[tuple[int, ...], tuple[Cut, ...]], bool]  # a candidate run: did it still fail


def _shorten(index: int, schedule: Schedule, attempt: Attempt) -> None:
    """Halve fault `index`'s window while the run still fails (`attempt` keeps what failed)."""
    low, high = next(((a, b) for i, a, b in schedule.cuts if i == index), (0.0, 1.0))
    others = tuple(c for c in schedule.cuts if c[0] != index)
    while high - low > MIN_SHARE * 2 - 1e-12:
        middle = (low + high) / 2
        for part in ((low, middle), (middle, high)):
            if attempt(schedule.indices, (*others, (index, *part))):
                low, high = part
                break
        else:
            return
