"""Exhaustive round faults: every pattern of up to 2 lost or duplicated frames of a global
transition's first round is counted as the formula says and really injected; in the suite a
seeded sample of the paper cell's 164 patterns runs (all of them: `plcnet fuzz CELL
--exhaustive`, benchmarks/fuzz.py), at least one per global transition."""

from __future__ import annotations

import random
from math import comb

import pytest
from fuzz_cells import PAPER_CELL

from plcnet.control.plan import Via
from plcnet.fuzz.exhaustive import describe, pattern_counts, patterns, round_frames, run_pattern
from plcnet.fuzz.runner import prepare

SAMPLE_PER_ROUND = 1  # patterns per global transition in the suite, drawn from a fixed seed
PAPER_PATTERNS = {"G1": 8, "G2": 32, "G3": 18, "G4": 32, "G5": 18, "G6": 8, "G7": 32, "G8": 8, "G9": 8}


@pytest.fixture(scope="module")
def target():
    return prepare(PAPER_CELL)


def test_the_patterns_of_a_round_are_every_one_and_two_frame_fault(target) -> None:
    counts = pattern_counts(target)
    assert counts == PAPER_PATTERNS and sum(counts.values()) == 164
    for spec in target.plan.globals:
        frames = round_frames(spec)
        k = len(spec.machines) + 1 if spec.via is Via.COORDINATOR else 2
        assert len(frames) == k
        found = patterns(frames)
        assert len(found) == 2 * k + 4 * comb(k, 2) == counts[spec.gid]
        assert len(set(found)) == len(found)
        assert all(len({frame for frame, _ in p}) == len(p) for p in found)  # a frame once per pattern


def test_a_sample_of_each_rounds_patterns_passes_with_its_faults_injected(target) -> None:
    rng = random.Random("plcnet-fuzz-exhaustive-sample")
    for spec in target.plan.globals:
        for pattern in rng.sample(patterns(round_frames(spec)), SAMPLE_PER_ROUND):
            result = run_pattern(target, spec, pattern)
            context = f"{spec.gid}: {describe(pattern)}"
            assert result.hit == len(pattern), context  # every frame it names was lost or repeated
            assert result.outcome.problems == (), (context, result.outcome.problems)
