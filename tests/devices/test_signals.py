"""Gate signals from decoded Status frames (plcnet.fieldbus.signals), as the runtime reads them."""

from __future__ import annotations

from devicerig import PAPER_SEQUENCE, Rig

from plcnet.fieldbus.signals import snake, status_signals


def test_snake_case_of_dbc_names() -> None:
    assert [snake(n) for n in ("PartPresent", "ViceClamped", "GripperClosed", "Running")] == [
        "part_present", "vice_clamped", "gripper_closed", "running",
    ]


def test_signals_follow_the_devices_through_the_sequence(rig: Rig) -> None:
    cell = rig.cell
    rig.run_sequence(PAPER_SEQUENCE[:8])  # up to the release into S32
    robot = status_signals(cell.machine("R"), rig.driver.status["R"], cell)
    assert robot["R.done"] and not robot["R.busy"] and not robot["R.fault"]
    assert robot["R.at_S32"] and not robot["R.at_S31"] and not robot["R.at_S12"]
    assert not robot["R.holding"] and not robot["R.gripper_closed"] and not robot["R.moving"]
    mc = status_signals("MC", rig.driver.status["MC"], cell)
    assert mc["MC.part_present"] and not mc["MC.vice_clamped"] and mc["MC.idle"]
    cv1 = status_signals("CV1", rig.driver.status["CV1"])
    assert cv1 == {
        "CV1.idle": False, "CV1.busy": False, "CV1.done": True, "CV1.error": False,
        "CV1.fault": False, "CV1.part_present": False, "CV1.running": False,
    }


def test_a_moving_robot_is_at_no_position(rig: Rig) -> None:
    driver = rig.driver
    driver.send("R", "move", Target="S31")
    driver.run_until(lambda: driver.status["R"]["Moving"] == 1, 1)
    signals = status_signals("R", driver.status["R"], rig.cell)
    assert signals["R.busy"] and signals["R.moving"]
    assert not any(v for k, v in signals.items() if k.startswith("R.at_"))


def test_a_fault_is_a_signal(rig: Rig) -> None:
    rig.run_sequence(PAPER_SEQUENCE[:5])
    status = rig.driver.do("R", "release")
    signals = status_signals("R", status, rig.cell)
    assert signals["R.fault"] and not signals["R.done"] and signals["R.holding"]
