"""Every kind of injected fault, from the cell file and from a test, seeded and reproducible."""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable
from pathlib import Path
from typing import Any

import can
import pytest
from devicerig import PAPER_SEQUENCE, Rig, cell_with_faults

from plcnet.devices import FaultPlan, machine_faults
from plcnet.devices.faults import CommandFault
from plcnet.errors import InputError

MakeRig = Callable[..., Rig]


def _reasons(rig: Rig) -> Counter[str]:
    return Counter(str(r.reason) for r in rig.driver.rejected)


# --- command faults ---------------------------------------------------------------------------
def test_stall_never_completes_until_reset(rig_factory: MakeRig) -> None:
    rig = rig_factory(cell_with_faults("R", "{stall: {grip: 1}}"))
    driver = rig.driver
    rig.run_sequence(PAPER_SEQUENCE[:3])
    seq = driver.send("R", "grip")
    driver.settle(30.0)
    assert (driver.status["R"]["State"], driver.status["R"]["Seq"]) == ("busy", seq)
    assert driver.status["R"]["Holding"] == 0
    assert driver.do("R", "reset")["State"] == "done"
    again = driver.do("R", "grip")  # only the first grip stalls
    assert (again["State"], again["Holding"]) == ("done", 1)


def test_slow_multiplies_durations(rig_factory: MakeRig) -> None:
    rig = rig_factory(faults={"CV1": {"slow": 3}})
    start = rig.scheduler.now()
    assert rig.driver.do("CV1", "carry_in")["State"] == "done"
    assert 3.0 <= rig.scheduler.now() - start <= 3.005


def test_fail_ends_in_error_after_its_duration_and_does_nothing(rig_factory: MakeRig) -> None:
    rig = rig_factory(cell_with_faults("MC", "{fail: {process: no_part}}"))
    rig.run_sequence(PAPER_SEQUENCE[:10])
    start = rig.scheduler.now()
    status = rig.driver.do("MC", "process")
    assert (status["State"], status["Error"], status["ProcessedPart"]) == ("error", "no_part", 0)
    assert 2.0 <= rig.scheduler.now() - start <= 2.005
    assert rig.plant.part_at("S32") is not None and not rig.plant.part_at("S32").processed


def test_fail_with_the_default_error_on_the_nth_run_only(rig_factory: MakeRig) -> None:
    rig = rig_factory(faults={"CV1": FaultPlan(fail=(CommandFault("carry_in", nth=2),))})
    driver = rig.driver
    assert driver.do("CV1", "carry_in")["State"] == "done"
    rig.run_sequence(PAPER_SEQUENCE[1:5])  # the robot takes the part away
    status = driver.do("CV1", "carry_in")
    assert (status["State"], status["Error"]) == ("error", "injected")
    assert driver.do("CV1", "carry_in")["State"] == "done"
    assert rig.plant.created == 2


# --- frame faults -----------------------------------------------------------------------------
def _quiet_run(rig: Rig, seconds: float = 2.0) -> None:
    rig.driver.rejected.clear()
    rig.driver.statuses.clear()
    rig.driver.settle(seconds)


def test_drop_loses_frames_and_the_receiver_sees_the_gaps(rig_factory: MakeRig) -> None:
    rig = rig_factory(faults={"MC": {"drop": 0.3}})
    node = rig.emulator.nodes["MC"]
    before = node.frame_faults["dropped"]
    published = node.published
    _quiet_run(rig)
    dropped = node.frame_faults["dropped"] - before
    received = sum(1 for _, m, _ in rig.driver.statuses if m == "MC")
    skipped = _reasons(rig)["skipped_counter"]
    assert 0 < dropped < node.published - published
    # every published frame was dropped, accepted, or rejected for the gap a drop left before it
    assert received + skipped + dropped == node.published - published
    assert skipped <= dropped


def test_corrupt_frames_fail_the_crc(rig_factory: MakeRig) -> None:
    rig = rig_factory(faults={"R": {"corrupt": 0.25}})
    node = rig.emulator.nodes["R"]
    before = node.frame_faults["corrupted"]
    _quiet_run(rig)
    corrupted = node.frame_faults["corrupted"] - before
    assert corrupted > 0
    assert _reasons(rig)["bad_crc"] == corrupted


def test_duplicates_are_rejected_as_repeated_counters(rig_factory: MakeRig) -> None:
    rig = rig_factory(faults={"CV2": {"duplicate": 0.4}})
    node = rig.emulator.nodes["CV2"]
    before = node.frame_faults["duplicated"]
    _quiet_run(rig)
    duplicated = node.frame_faults["duplicated"] - before
    assert duplicated > 0
    assert _reasons(rig) == Counter({"repeated_counter": duplicated})


def test_delay_holds_frames_back(rig_factory: MakeRig) -> None:
    rig = rig_factory(faults={"CV1": {"delay": {"p": 1.0, "s": 0.25}}})
    start = rig.scheduler.now()
    assert rig.driver.do("CV1", "carry_in")["State"] == "done"
    assert 1.25 <= rig.scheduler.now() - start <= 1.26  # carry_s 1.0 + the status held 0.25 s
    assert rig.driver.rejected == []


def test_crash_falls_silent_at_its_time(rig_factory: MakeRig) -> None:
    rig = rig_factory(cell_with_faults("CV1", "{crash: 0.5}"))
    driver = rig.driver
    seq = driver.send("CV1", "carry_in")
    driver.settle(3.0)
    last_cv1 = max(t for t, m, _ in driver.statuses if m == "CV1")
    assert last_cv1 < 0.5
    assert driver.status["CV1"]["State"] == "busy" and driver.status["CV1"]["Seq"] == seq
    assert rig.emulator.nodes["CV1"].crashed
    assert rig.plant.created == 0  # the carry never finished
    # the others live on
    assert max(t for t, m, _ in driver.statuses if m == "R") > 2.9
    assert driver.do("R", "move", Target="S31")["State"] == "done"


def test_babble_floods_garbage_that_every_receiver_rejects(rig_factory: MakeRig) -> None:
    rig = rig_factory(faults={"CV2": {"babble": {"period_s": 0.002, "start_s": 0.0, "stop_s": 30.0}}})
    sent: list[can.Message] = []  # CV2's frames as they went on the wire: its Status and the garbage
    rig.emulator.nodes["CV2"].taps.append(lambda _m, way, msg, _t: sent.append(msg) if way == "tx" else None)
    results = rig.run_sequence(PAPER_SEQUENCE)
    assert all(s["State"] == "done" for s in results)
    assert rig.plant.out_count("CV2") == 1
    babbled = rig.emulator.nodes["CV2"].frame_faults["babbled"]
    assert babbled > 1000
    reaching = 0
    for name, node in rig.emulator.nodes.items():
        if name != "CV2":
            # the garbage its filter passes (an identifier it reads) reached its check and was refused;
            # the rest never reached it
            reads = {f["can_id"] for f in node.port.filters}
            passed = sum(1 for msg in sent if msg.arbitration_id in reads)
            assert node.rejected == passed, name
            reaching += passed
    assert reaching > 0  # random identifiers: some hit what the devices read
    assert len(rig.driver.rejected) >= babbled * 0.9  # the driver (no filter) refuses them all


# --- reproducibility and the cell file --------------------------------------------------------
def _drop_trace(rig: Rig) -> list[int]:
    _quiet_run(rig, 1.0)
    return [round(t * 1000) for t, machine, _ in rig.driver.statuses if machine == "R"]


def test_the_same_seed_gives_the_same_faults_and_another_seed_others(rig_factory: MakeRig) -> None:
    first = _drop_trace(rig_factory(cell_with_faults("R", "{drop: 0.5}", seed=11)))
    again = _drop_trace(rig_factory(cell_with_faults("R", "{drop: 0.5}", seed=11)))
    other = _drop_trace(rig_factory(cell_with_faults("R", "{drop: 0.5}", seed=12)))
    assert first == again
    assert first != other


def test_fault_plan_from_the_cell_file(cell: Any) -> None:
    faulty = cell_with_faults(
        "R",
        "{stall: [grip, move], slow: {move: 2}, fail: {home: {error: wrong_position, nth: 3}}, "
        "drop: 0.1, corrupt: 0.2, duplicate: 0.3, delay: {p: 0.4, s: 0.5}, crash: 9, "
        "babble: 0.01, seed: 4}",
    )
    plan = machine_faults(faulty, faulty.machine("R"))
    assert plan.stalls("grip", 1) and plan.stalls("move", 7) and not plan.stalls("home", 1)
    assert plan.slow_factor("move") == 2.0 and plan.slow_factor("grip") == 1.0
    assert plan.failure("home", 3) == "wrong_position" and plan.failure("home", 2) is None
    assert (plan.drop, plan.corrupt, plan.duplicate, plan.delay, plan.delay_s) == (0.1, 0.2, 0.3, 0.4, 0.5)
    assert (plan.crash_at, plan.babble_period_s, plan.seed) == (9.0, 0.01, 4)


@pytest.mark.parametrize(
    ("faults", "message"),
    [
        ("{explode: 1}", "unknown key 'explode'"),
        ("{stall: [fly]}", "unknown command 'fly'"),
        ("{drop: 1.5}", "1.5 outside"),
        ("{fail: {grip: melted}}", "unknown error 'melted'"),
        ("{delay: 0.1}", "expected {p: PROBABILITY"),
        ("{stall: {grip: 0}}", "nth must be an integer"),
    ],
)
def test_bad_faults_are_one_line_errors_at_their_line(
    rig_factory: MakeRig, tmp_path: Path, faults: str, message: str
) -> None:
    path = tmp_path / "cell.yaml"
    cell = cell_with_faults("R", faults, save_as=path)
    with pytest.raises(InputError) as caught:
        rig_factory(cell)
    text = str(caught.value)
    assert message in text and "\n" not in text
    assert text.startswith(f"{path}:")
    line = int(text.split(":")[1])
    key = faults.strip("{").split(":")[0]
    assert key in path.read_text().splitlines()[line - 1]
