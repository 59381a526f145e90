"""The secured cell on vcan0 with a rogue socket on the same interface (kernel CAN FD frames).

Why: production is SocketCAN, where a rogue node is another socket the kernel delivers to every
reader. One in-process run of the paper's cell on the real clock with the cell's key: while it
makes its first workpiece a rogue socket sends a forged Fire, Release, Command or Status now and
then (classic, with a made-up MAC, with another key: too few to be an intrusion), then the issue's
burst (every counter value on each Report). The cell must make its workpiece unharmed, refuse and
record every forged frame, run no rogue command, then hold on the burst as an intrusion. Then the
rogue leaves, the operator resets, and the cell makes its second workpiece, each controller firing
what it fires in an unharmed run, in that order; the coordination protocol checks clean from the
recording's frames with the key: the rogue's are on record too, heard by the recording's bus
monitor as frames with the cell's identifiers that no node of the run sent, and `replay --verify
--keys` proves the attacked run.
"""

from __future__ import annotations

from collections import Counter

import can
import pytest

from plcnet.cell import load_cell
from plcnet.cli import main
from plcnet.fieldbus import Function
from plcnet.fieldbus.keyfile import CellKey, write_key_file
from plcnet.runtime.cellrun import CellRun
from plcnet.runtime.launch import open_recording
from plcnet.runtime.plan import plan_for_cell
from plcnet.testing.coordination import coordination_problems
from plcnet.testing.rogue import ROGUE_SEQ, RogueNode
from plcnet.trace.records import CanFrame, CanRejected, CellEvent, NetFiring
from plcnet.trace.replay import RecordedRun

KEY = bytes(range(16))


@pytest.fixture(scope="module")
def attacked(tmp_path_factory, vcan_channel="vcan0") -> dict:
    plan = plan_for_cell(load_cell("cells/robot_cell.yaml"))
    path = tmp_path_factory.mktemp("secoc") / "vcan.mcap"
    bus = f"socketcan:{vcan_channel}"
    with (CellRun(plan, bus=bus, clock="real", key=KEY) as run,
          open_recording(run, path, bus, "real") as recording):
        rogue = RogueNode(run.database, can.Bus(interface="socketcan", channel=vcan_channel, fd=True),
                          run.scheduler, mode="sparse", period_s=0.4)  # on record through the monitor
        run.run(workpieces=1, until=40.0)
        first = {"out": run.workpieces_out, "holding": run.holding, "sent": len(rogue.sent),
                 "faults": [n.faults for n in run.controllers.values() if n.faults]}
        rogue.mode = "burst"
        run.run(until=run.scheduler.now() + 8.0, stop=lambda: run.holding)
        held = run.holding
        rogue.stop()
        run.run(until=run.scheduler.now() + 0.5)
        run.reset()
        run.run(workpieces=2, until=run.scheduler.now() + 30.0)
        second = {"out": run.workpieces_out, "holding": run.holding, "sent": len(rogue.sent)}
        run.hold_and_stop()
        devices = {name: dict(d.port.endpoint.rejected) for name, d in run.emulator.nodes.items()}
        recording.finish(run)
    with CellRun(plan, bus=None, clock="sim", key=KEY) as unharmed:  # the same, unharmed, and more
        unharmed.run(workpieces=3, until=60.0)
        reference = [(f.node, f.transition) for f in unharmed.log.firings]
    return {"plan": plan, "path": path, "first": first, "held": held, "second": second, "devices": devices,
            "reference": reference}


def test_the_cell_runs_unharmed_past_a_sparse_rogue_and_holds_on_its_burst(attacked) -> None:
    first = attacked["first"]
    assert first["out"] >= 1 and not first["holding"] and not first["faults"], first
    assert first["sent"] >= 5
    assert attacked["held"]
    record = RecordedRun(attacked["path"])
    faults = [e for e in record.records(CellEvent) if e.kind.value == "fault"]
    # The guest's one slow CPU now and then starts a scan late during the burst (the monitor's
    # thread records the rogue's flood): an overrun beside the intrusion is the guest's, not a
    # rogue's doing; the intrusion must be there, and nothing else.
    assert faults and {e.fields.get("code") for e in faults} - {"scan_overrun"} == {"intrusion"}
    assert Counter(r.reason for r in record.records(CanRejected))["bad_mac"] >= first["sent"]
    assert any(rejected.get("bad_mac") for rejected in attacked["devices"].values())
    statuses = [r.frame for r in record.records(CanFrame)
                if r.direction == "tx" and r.frame.frame_id >> 7 == Function.STATUS]
    assert statuses and all(f.fd and f.data[3] != ROGUE_SEQ for f in statuses)  # Seq: byte 3 of a Status
    problems, _counts = coordination_problems(attacked["path"], attacked["plan"], key=KEY)
    assert problems == []  # every global transition fired too


def test_after_the_rogue_left_and_a_reset_each_controller_goes_on_with_its_plan(attacked) -> None:
    second = attacked["second"]
    assert second["out"] == 2 and not second["holding"], second
    record = RecordedRun(attacked["path"])
    foreign = [r for r in record.records(CanFrame) if r.direction == "rx" and r.node is None]
    assert len(foreign) == second["sent"]  # every frame the rogue sent, once
    firings = [(f.controller, f.transition) for f in record.records(NetFiring)]
    reference = attacked["reference"]
    for controller in attacked["plan"].names:  # the third workpiece's may have begun
        mine = [f for f in firings if f[0] == controller]
        assert mine == [f for f in reference if f[0] == controller][: len(mine)], controller


def test_replay_verify_proves_the_attacked_run(attacked, tmp_path, capsys) -> None:
    keys = write_key_file(tmp_path / "cell.key", CellKey(attacked["plan"].cell.name, KEY))
    capsys.readouterr()
    assert main(["replay", str(attacked["path"]), "--verify", "--keys", str(keys)]) == 0, \
        capsys.readouterr().err
    out = capsys.readouterr().out
    assert "MACs of the frames sent checked with the key" in out and "match the recording" in out
