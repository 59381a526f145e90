"""Many seeded runs over some cells: which cell each seed runs on, what a failure prints, the sums.

Seed k runs on the k-th cell in turn (with generated cells too, every other seed is a generated
cell drawn from the seed itself; with generated cells only, every seed is), so the one command a
failure prints names that cell alone and reruns exactly that run: `plcnet fuzz CELL --seed k`
(or `plcnet fuzz --generated --seed k`). A failing run is run again recorded (its recording is
kept), then shrunk (`plcnet.fuzz.shrink`), and the shrunk run recorded too.
"""

from __future__ import annotations

import time
from collections import Counter
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path

from plcnet.design.refine import RefinementError
from plcnet.errors import DesignCheckFailed, InputError
from plcnet.fuzz.runner import WORKPIECES, Outcome, Target, prepare, run_schedule
from plcnet.fuzz.schedule import DEFAULT_PROFILE, Cut, Schedule, keep_words
from plcnet.fuzz.shrink import shrink
from plcnet.testing.cells import Limits, generate_cell, write_cell


@dataclass
class Totals:
    """What a campaign did, summed over its runs."""

    runs: int = 0
    failed: int = 0
    simulated_s: float = 0.0
    wall_s: float = 0.0
    injected: Counter[str] = field(default_factory=Counter)
    verified: int = 0
    refused: int = 0  # generated cells the design refused (nothing to run)
    failures: list[Outcome] = field(default_factory=list)

    def add(self, outcome: Outcome) -> None:
        self.runs += 1
        self.failed += outcome.failed
        self.simulated_s += outcome.simulated_s
        self.injected.update(dict(outcome.injected))
        self.verified += bool(outcome.verified)
        if outcome.failed:
            self.failures.append(outcome)

    def lines(self) -> list[str]:
        rate = self.runs / self.wall_s if self.wall_s else 0.0
        hours = self.simulated_s / 3600
        per_minute = hours / (self.wall_s / 60) if self.wall_s else 0.0
        kinds = ", ".join(f"{n} {kind}" for kind, n in sorted(self.injected.items()))
        lines = [
            f"{self.runs} run(s), {self.failed} failed; {hours:.3f} simulated h in {self.wall_s:.1f} s "
            f"({rate:.2f} runs/s, {per_minute:.2f} simulated h per wall minute)",
            f"faults injected: {sum(self.injected.values())}" + (f" ({kinds})" if kinds else ""),
            f"replay --verify passed on {self.verified} recording(s)",
        ]
        if self.refused:
            lines.append(f"{self.refused} generated cell(s) refused by the design (not run)")
        return lines


class Campaign:
    """Seeded runs over `cells` (and generated cells if `generated`), failures written to `out`."""

    def __init__(self, cells: Iterable[str | Path], *, generated: bool = False,
                 profile: str = DEFAULT_PROFILE, workpieces: int = WORKPIECES,
                 out: str | Path = Path("logs") / "fuzz", verify: bool = True,
                 shrinking: bool = True, say: Callable[[str], None] = print, verify_every: int = 1) -> None:
        self.cells = [Path(c) for c in cells]
        self.generated = generated
        self.profile = profile
        self.workpieces = workpieces
        self.out = Path(out)
        self.verify = verify
        self.verify_every = verify_every  # record and verify every n-th seed's run (a sample)
        self.shrinking = shrinking
        self.say = say
        self.totals = Totals()
        self._targets: dict[Path, Target] = {}
        for path in self.cells:  # bad input before any run
            self._targets[path] = prepare(path, workpieces)
        # The generated cell of the seed being run (and shrunk): one at a time, since each seed
        # has its own, and a sweep of thousands kept them all (about 1.3 MB each).
        self._generated_target: tuple[int, Target | None] | None = None

    def target(self, seed: int) -> Target | None:
        """The cell seed `seed` runs on (None: a generated cell the design refused)."""
        if self.cells and (not self.generated or seed % 2 == 0):
            step = seed // 2 if self.generated else seed
            return self._targets[self.cells[step % len(self.cells)]]
        if self._generated_target is None or self._generated_target[0] != seed:
            self._generated_target = (seed, self._generated(seed))
        return self._generated_target[1]

    def target_of(self, path: Path) -> Target:
        """The target of one of the campaign's cell files."""
        return self._targets[path]

    def _generated(self, seed: int) -> Target | None:
        cell = generate_cell(seed, Limits.small().but(faults=False))
        path = write_cell(cell, self.out / "cells" / f"generated-{seed}")
        try:
            return prepare(path, self.workpieces, generated=seed)
        except (InputError, RefinementError, DesignCheckFailed):
            return None

    def command(self, target: Target, seed: int, keep: Iterable[int] | None = None,
                cuts: Iterable[Cut] = ()) -> str:
        """The command that runs this seed's run again (its faults at `keep`, windows `cuts`)."""
        where = "--generated" if target.generated is not None else str(target.path)
        words = ["plcnet fuzz", where, f"--seed {seed}", f"--faults {self.profile}"]
        if self.workpieces != WORKPIECES:
            words.append(f"--workpieces {self.workpieces}")
        if keep is not None:
            words.append("--keep " + keep_words(keep, cuts))
        return " ".join(words)

    def _record_path(self, target: Target, seed: int, what: str) -> Path:
        return self.out / f"{target.cell.name}-seed{seed}{what}.mcap"

    def run_seed(self, seed: int, keep: Iterable[int] | None = None,
                 cuts: Iterable[Cut] = ()) -> Outcome | None:
        """Run seed `seed` (its faults at `keep` only, if given, windows cut as `cuts` say); a
        failure is reported, recorded and shrunk. None when the seed's generated cell was refused."""
        started = time.perf_counter()
        target = self.target(seed)
        if target is None:
            self.totals.refused += 1
            return None
        schedule = target.schedule(seed, self.profile)
        if keep is not None:
            keep = list(keep)
            schedule = schedule.only(keep, cuts)
        record = None
        if self.verify and schedule.replayable and seed % self.verify_every == 0:
            record = self._record_path(target, seed, "")
        outcome = run_schedule(target, schedule, record)
        if not outcome.failed and record is not None:
            record.unlink(missing_ok=True)  # a passing run's recording is not kept
        self.totals.add(outcome)
        if outcome.failed:
            self._report(outcome, keep, tuple(cuts))
        self.totals.wall_s += time.perf_counter() - started
        return outcome

    def _report(self, outcome: Outcome, keep: Iterable[int] | None, cuts: tuple[Cut, ...]) -> None:
        target, schedule = outcome.target, outcome.schedule
        seed = schedule.seed
        say = self.say
        say(f"FAILED: {target.cell.name} seed {seed}, {len(schedule.faults)} fault(s): {outcome.problems[0]}")
        for line in outcome.problems[1:6]:
            say(f"  also: {line}")
        for line in schedule.lines():
            say(f"  fault {line}")
        say(f"  reproduce: {self.command(target, seed, keep, cuts)}")
        recording = outcome.recording or self._recorded(target, schedule, "")
        say(f"  recording: {recording}")
        if not self.shrinking or not schedule.faults:
            return
        small, tries = shrink(outcome, lambda s: run_schedule(target, s))
        say(f"  shrunk to {len(small.schedule.faults)} fault(s) in {tries} run(s): {small.problems[0]}")
        for line in small.schedule.lines():
            say(f"    fault {line}")
        say(f"  reproduce the shrunk run: "
            f"{self.command(target, seed, small.schedule.indices, small.schedule.cuts)}")
        say(f"  its recording: {self._recorded(target, small.schedule, '-shrunk')}")
        self.totals.failures[-1] = small

    def _recorded(self, target: Target, schedule: Schedule, what: str) -> Path:
        path = self._record_path(target, schedule.seed, what)
        run_schedule(target, schedule, path)
        return path

    def run(self, seeds: Iterable[int], minutes: float | None = None) -> Totals:
        """Run the seeds in order (with `minutes`, until that much wall time has gone)."""
        deadline = None if minutes is None else time.perf_counter() + minutes * 60
        for seed in seeds:
            if deadline is not None and time.perf_counter() >= deadline:
                break
            self.run_seed(seed)
        return self.totals
