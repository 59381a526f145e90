"""A secured controller's freshness survives a restart with its retained state, clock set back."""

from __future__ import annotations

from plcnet.cell import load_cell
from plcnet.fieldbus import secoc
from plcnet.runtime.cellrun import CellRun
from plcnet.runtime.plan import plan_for_cell
from plcnet.testing.hil import private_bus

KEY = bytes(range(16))


def test_a_restarted_controller_sends_above_what_it_sent_before(monkeypatch) -> None:
    plan = plan_for_cell(load_cell("cells/robot_cell.yaml"))
    with CellRun(plan, bus=private_bus(), clock="sim", key=KEY) as run:
        run.run(until=2.0)
        robot = run.controllers["R"]
        sent = robot.port.endpoint.authenticator.freshness  # above every freshness R sent
        retained = robot.retained()
        run.hold_and_stop()
    assert retained["freshness"] > sent and retained["freshness"] - sent <= 1 << secoc.RETAIN_BITS
    with CellRun(plan, bus=private_bus(), clock="sim") as plain:  # unsecured: nothing new retained
        assert "freshness" not in plain.controllers["R"].retained()
    real = secoc.clock_ticks
    monkeypatch.setattr(secoc, "clock_ticks", lambda: real() - 360_000_000)  # an hour back
    with CellRun(plan, bus=private_bus(), clock="sim", key=KEY) as again:
        robot = again.controllers["R"]
        robot.restore(retained)
        assert robot.port.endpoint.authenticator.next_freshness() >= retained["freshness"] > sent
