"""The fuzzer finds bugs: a protocol rule broken on purpose (a participant acting on a Fire it
has acted on already, as a Fire sent again after a lost frame or a silence brings it) is caught
within the test suite's budget and shrunk to at most 3 faults, which fail again on their own and
pass with the rule mended."""

from __future__ import annotations

from pathlib import Path

import pytest
from fuzz_cells import BUDGET, PAPER_CELL

from plcnet.control import protocol
from plcnet.fuzz.campaign import Campaign
from plcnet.fuzz.runner import run_schedule


def act_on_repeated_fires(monkeypatch: pytest.MonkeyPatch) -> None:
    rule = protocol.ParticipantSide.on_fire

    def on_fire(self: protocol.ParticipantSide, gid: str, seq: int) -> str | None:
        if gid not in self.pending and seq and seq == self.fired_seq.get(gid):
            return self.parts[gid]  # the broken rule: this round's part fires again
        return rule(self, gid, seq)

    monkeypatch.setattr(protocol.ParticipantSide, "on_fire", on_fire)


def test_a_participant_acting_on_a_repeated_fire_is_found_and_shrunk(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    seeds = next(n for cell, profile, n in BUDGET if cell == PAPER_CELL and profile == "protocol")
    said: list[str] = []
    campaign = Campaign([PAPER_CELL], profile="protocol", out=tmp_path, say=said.append)
    act_on_repeated_fires(monkeypatch)
    found = None
    for seed in range(seeds):
        outcome = campaign.run_seed(seed)
        if outcome is not None and outcome.failed:
            found = campaign.totals.failures[-1]  # the shrunk one
            break
    assert found is not None, "the budget did not catch the broken rule"
    text = "\n".join(said)
    assert len(found.schedule.faults) <= 3, text
    assert any("part firings" in p or "EngineError" in p for p in found.problems), found.problems
    # What the report says is enough to reproduce it: the seed's command, the shrunk one, files.
    seed = found.schedule.seed
    assert f"reproduce: plcnet fuzz {PAPER_CELL} --seed {seed} --faults protocol" in text
    keep = ",".join(map(str, found.schedule.indices)) or "none"
    assert f"reproduce the shrunk run: plcnet fuzz {PAPER_CELL} --seed {seed} --faults protocol " \
           f"--keep {keep}" in text
    assert (tmp_path / f"robot_cell-seed{seed}.mcap").exists()
    assert (tmp_path / f"robot_cell-seed{seed}-shrunk.mcap").exists()
    # The shrunk schedule fails again from its seed and kept faults alone, and passes mended.
    target = campaign.target(seed)
    again = target.schedule(seed, "protocol").only(found.schedule.indices)
    assert run_schedule(target, again).failed
    monkeypatch.undo()
    assert run_schedule(target, again).problems == ()
