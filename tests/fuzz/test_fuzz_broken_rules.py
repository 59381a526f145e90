"""The fuzzer finds bugs: a protocol rule broken on purpose is caught within the test suite's
budget (the paper cell's "rounds" seeds, faults aimed at coordination rounds) and shrunk to at most
3 faults, which fail again on their own and pass with the rule mended.

- a participant acting on a Fire it has acted on already (as a Fire sent again after a lost frame
  or a silence brings it): its part fires twice in one round;
- the coordinator taking a Report of an earlier round for the coming one (the participant's
  Report held back, its heartbeat overtaking it, the Report asked for again and sent again late,
  so the copy comes after the round fired): the next round fires without that participant's
  promise, which the wire shows (`plcnet.fuzz.promises`) whether or not the plant survives it.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import pytest
from fuzz_cells import BUDGET, PAPER_CELL

from plcnet.control import protocol
from plcnet.fuzz.campaign import Campaign
from plcnet.fuzz.runner import Outcome, run_schedule

PROFILE = "rounds"


def act_on_repeated_fires(monkeypatch: pytest.MonkeyPatch) -> None:
    rule = protocol.ParticipantSide.on_fire

    def on_fire(self: protocol.ParticipantSide, gid: str, seq: int) -> str | None:
        if gid not in self.pending and seq and seq == self.fired_seq.get(gid):
            return self.parts[gid]  # the broken rule: this round's part fires again
        return rule(self, gid, seq)

    monkeypatch.setattr(protocol.ParticipantSide, "on_fire", on_fire)


def accept_reports_of_earlier_rounds(monkeypatch: pytest.MonkeyPatch) -> None:
    rule = protocol.CoordinatorSide.on_report

    def on_report(self: protocol.CoordinatorSide, gid: str, participant: str, seq: int, enabled: bool) -> str:
        spec = self.specs.get(gid)
        if spec and participant in spec.machines and enabled and seq and seq == self.fired_seq[gid]:
            self.reports[gid][participant] = protocol.next_seq(seq)  # the broken rule: taken as new
            return "ok"
        return rule(self, gid, participant, seq, enabled)

    monkeypatch.setattr(protocol.CoordinatorSide, "on_report", on_report)


def found_and_shrunk(campaign: Campaign) -> Outcome:
    """The first failure of the budget's seeds, shrunk."""
    budget = next(b for b in BUDGET if b.cell == PAPER_CELL and b.profile == PROFILE)
    assert campaign.workpieces == budget.workpieces
    seeds = budget.seeds
    for seed in range(seeds):
        outcome = campaign.run_seed(seed)
        if outcome is not None and outcome.failed:
            return campaign.totals.failures[-1]  # the shrunk one
    raise AssertionError("the budget did not catch the broken rule")


@pytest.mark.parametrize(("breaks", "sign"), [
    (act_on_repeated_fires, lambda p: "part firings" in p or "EngineError" in p),
    (accept_reports_of_earlier_rounds, lambda p: "without" in p and "Report of it on the wire" in p),
], ids=["repeated-fire", "earlier-round-report"])
def test_a_broken_protocol_rule_is_found_and_shrunk(
    breaks: Callable[[pytest.MonkeyPatch], None], sign: Callable[[str], bool],
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path,
) -> None:
    said: list[str] = []
    campaign = Campaign([PAPER_CELL], profile=PROFILE, out=tmp_path, say=said.append)
    breaks(monkeypatch)
    found = found_and_shrunk(campaign)
    text = "\n".join(said)
    assert len(found.schedule.faults) <= 3, text
    assert any(sign(p) for p in found.problems), found.problems
    # What the report says is enough to reproduce it: the seed's command, the shrunk one, files.
    seed = found.schedule.seed
    assert f"reproduce: plcnet fuzz {PAPER_CELL} --seed {seed} --faults {PROFILE}" in text
    assert f"reproduce the shrunk run: plcnet fuzz {PAPER_CELL} --seed {seed} --faults {PROFILE} " \
           f"--keep {found.schedule.keep_text}" in text
    assert (tmp_path / f"robot_cell-seed{seed}.mcap").exists()
    assert (tmp_path / f"robot_cell-seed{seed}-shrunk.mcap").exists()
    # The shrunk schedule fails again from its seed and kept faults alone, and passes mended.
    target = campaign.target(seed)
    again = target.schedule(seed, PROFILE).only(found.schedule.indices, found.schedule.cuts)
    assert run_schedule(target, again).failed
    monkeypatch.undo()
    assert run_schedule(target, again).problems == ()
