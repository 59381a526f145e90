"""The protocol checks on frames: each rule of `plcnet.testing.coordination` catches its breach."""

from __future__ import annotations

from pathlib import Path

import can
import pytest

from plcnet.control.plan import CellPlan
from plcnet.fieldbus import Frame
from plcnet.rulebook import load
from plcnet.runtime.plan import plan_for_design
from plcnet.testing.coordination import frame_problems

PAPER_CELL = Path(__file__).resolve().parents[2] / "cells" / "robot_cell.yaml"
NODE = {"system": 1, "CV1": 2, "R": 3, "MC": 4, "CV2": 5}


@pytest.fixture(scope="module")
def plan() -> CellPlan:
    return plan_for_design(load(PAPER_CELL).design)


def frame(name: str, sender: str, **signals: object) -> Frame:
    return Frame(name, sender, dict(signals), 0, can.Message())  # type: ignore[arg-type]


def report(sender: str, gid: int, seq: int, state: str = "enabled") -> Frame:
    return frame(f"{sender}_Report", sender, State=state, GlobalId=gid, Sequence=seq, Part=0)


def fire(gid: int, seq: int) -> Frame:
    return frame("SYS_Fire", "SYS", GlobalId=gid, Sequence=seq)


def heartbeat(sender: str, fires: int) -> Frame:
    return frame(f"{sender}_Heartbeat", sender, State="run", Reports=0, Fires=fires)


def sync(sender: str, kind: str, gid: int, peer: str, seq: int) -> Frame:
    return frame(f"{sender}_Sync", sender, Kind=kind, SyncId=gid, Peer=NODE[peer], Interlocks=0, Sequence=seq)


def problems(plan: CellPlan, *frames: Frame | tuple[float, Frame]) -> list[str]:
    timed = [item if isinstance(item, tuple) else (0.01 * i, item) for i, item in enumerate(frames)]
    return frame_problems(timed, plan, retry_s=1.0, every_gid=False)[0]


def one_round_of_g2(seq: int = 1) -> list[Frame]:
    return [report("CV1", 2, seq), report("R", 2, seq), report("MC", 2, seq), fire(2, seq)]


def test_rounds_fired_after_every_report_pass(plan: CellPlan) -> None:
    frames = [*one_round_of_g2(1), heartbeat("R", 1), *one_round_of_g2(2), fire(2, 2), heartbeat("R", 2)]
    found, counts = frame_problems([(0.01 * i, f) for i, f in enumerate(frames)], plan, every_gid=False)
    assert found == []
    assert counts.rounds["G2"] == 2 and counts.refires == 1 and counts.reports == 6


def test_a_fire_before_a_participants_report(plan: CellPlan) -> None:
    found = problems(plan, report("CV1", 2, 1), report("R", 2, 1), fire(2, 1))
    assert found == ["0.020 s: Fire G2 round 1 before the report of MC"]


def test_a_report_of_the_next_round_before_the_fire(plan: CellPlan) -> None:
    found = problems(plan, report("CV1", 2, 1), report("CV1", 2, 2))
    assert found == ["0.010 s: CV1 reported G2 round 2, but the next round is 1"]


def test_a_report_from_a_machine_that_is_no_participant(plan: CellPlan) -> None:
    assert problems(plan, report("CV2", 2, 1)) == [
        "0.000 s: CV2 reported G2 (coordinator, participants system, CV1, R, MC)"]


def test_a_fire_out_of_sequence(plan: CellPlan) -> None:
    assert problems(plan, fire(1, 3)) == ["0.000 s: Fire G1 round 3 out of sequence (last fired 0)"]


def test_a_heartbeat_counting_more_fires_than_were_sent(plan: CellPlan) -> None:
    found = problems(plan, *one_round_of_g2(), heartbeat("MC", 2))
    assert found == ["0.040 s: MC's heartbeat counts 2 Fires acted on, 1 were sent to it"]


def test_a_heartbeat_still_missing_a_fire_sent_before_the_previous_one(plan: CellPlan) -> None:
    ok = problems(plan, *one_round_of_g2(), heartbeat("MC", 0))  # it may not have read it yet
    late = problems(plan, *one_round_of_g2(), heartbeat("MC", 0), heartbeat("MC", 0))
    assert ok == []
    assert late == ["0.050 s: MC's heartbeat counts 0 Fires acted on, 1 were sent to it before its "
                    "previous heartbeat"]


def test_heartbeat_counts_wrap_at_256(plan: CellPlan) -> None:
    frames: list[Frame] = []
    for k in range(257):
        frames += [report("CV1", 1, k % 255 + 1), fire(1, k % 255 + 1), heartbeat("CV1", (k + 1) % 256)]
    assert problems(plan, *frames) == []


def test_a_direct_round_is_one_request_and_one_reply(plan: CellPlan) -> None:
    assert problems(plan, sync("R", "request", 8, "MC", 1), sync("MC", "reply", 8, "R", 1),
                    sync("R", "request", 8, "MC", 2), sync("MC", "reply", 8, "R", 2)) == []


def test_a_reply_without_request(plan: CellPlan) -> None:
    assert problems(plan, sync("MC", "reply", 8, "R", 1)) == [
        "0.000 s: G8 reply for round 1 without its request"]


def test_a_second_reply(plan: CellPlan) -> None:
    found = problems(plan, sync("R", "request", 8, "MC", 1), sync("MC", "reply", 8, "R", 1),
                     sync("MC", "reply", 8, "R", 1))
    assert found == ["0.020 s: G8 reply again for round 1 without its request"]


def test_a_request_repeated_before_the_retry_time(plan: CellPlan) -> None:
    early = problems(plan, (0.0, sync("R", "request", 8, "MC", 1)), (0.3, sync("R", "request", 8, "MC", 1)))
    late = problems(plan, (0.0, sync("R", "request", 8, "MC", 1)), (1.0, sync("R", "request", 8, "MC", 1)))
    assert early == ["0.300 s: G8 round 1 requested again after 0.300 s (retry after 1 s)"]
    assert late == []


def test_a_request_from_the_wrong_side(plan: CellPlan) -> None:
    assert problems(plan, sync("MC", "request", 8, "R", 1)) == [
        "0.000 s: G8 request from MC to node 3, expected R to MC (node 4)"]


def test_a_transition_that_never_fired(plan: CellPlan) -> None:
    found, _ = frame_problems([(0.0, f) for f in one_round_of_g2()], plan)
    assert found == ["never fired: G1, G3, G4, G5, G6, G7, G8, G9"]
