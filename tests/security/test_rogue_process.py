"""The issue's rogue as an outsider runs it: its own process on the python-can-remote bus of a
secured `plcnet run`, whenever a participant reports its part enabled a Fire and a Release of that
round with every alive-counter value, and Commands and Status frames now and then.

Why: the in-process adversarial tests record the rogue's frames through the run's own observer; a
rogue in another process is heard only by the run's bus monitor, which must tell the rogue's
frames with the run's own identifiers from the run's own frames. The run must hold on the
intrusion, move no machine on a rogue Command, and, once the rogue has left and the operator has
reset (SIGUSR1), make every workpiece with every controller's firings a firing sequence of its net
and the protocol intact against the coordinator table; and `replay --verify --keys` must prove the
attacked run from its recording alone.
"""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path

import can

from plcnet.cell import load_cell
from plcnet.cli import main
from plcnet.fieldbus import cell_database
from plcnet.fieldbus.keyfile import CellKey, write_key_file
from plcnet.runtime.plan import plan_for_cell
from plcnet.testing.cell_copy import cell_copy
from plcnet.testing.coordination import coordination_problems, recording_database
from plcnet.testing.monitor import unheard
from plcnet.testing.oracles import firing_sequence_problem
from plcnet.testing.rogue import ROGUE_SEQ
from plcnet.trace.reader import TraceReader
from plcnet.trace.records import CanFrame, CanRejected, CellEvent, NetFiring

ROBOT_CELL = Path(__file__).resolve().parents[2] / "cells" / "robot_cell.yaml"
KEY = bytes(range(16))
WORKPIECES = 3
ROGUE_S = 3.0
ROGUE = """\
import sys
import can
from plcnet.cell import load_cell
from plcnet.clock import RealClock, Scheduler
from plcnet.fieldbus import cell_database
from plcnet.testing.rogue import RogueNode

cell, url, seconds = sys.argv[1], sys.argv[2], float(sys.argv[3])
bus = can.Bus(interface="remote", channel=url)
scheduler = Scheduler(RealClock())
rogue = RogueNode(cell_database(load_cell(cell)), bus, scheduler, mode="burst", period_s=0.3)
scheduler.run(until=scheduler.now() + seconds)
print(len(rogue.sent))
rogue.close()
"""


def log_of(folder: Path) -> str:
    return (folder / "run.log").read_text(errors="replace")


def _plcnet(args: list[str], log: Path) -> subprocess.Popen[bytes]:
    with log.open("wb") as out:
        return subprocess.Popen([sys.executable, "-m", "plcnet", *args], stdin=subprocess.DEVNULL,
                                stdout=out, stderr=subprocess.STDOUT, cwd=log.parent)


def test_a_rogue_process_holds_the_cell_moves_nothing_and_the_run_verifies(
    remote_bus: str, tmp_path: Path, capsys
) -> None:
    cell = cell_copy(ROBOT_CELL, tmp_path, scale=0.15)
    plan = plan_for_cell(load_cell(cell))
    keys = write_key_file(tmp_path / "cell.key", CellKey(plan.cell.name, KEY))
    record = tmp_path / "run.mcap"
    run = _plcnet(["run", str(cell), "--keys", str(keys), "--bus", remote_bus, "--clock", "real",
                   "--workpieces", str(WORKPIECES), "--record", str(record), "--quiet"],
                  tmp_path / "run.log")
    try:
        with can.Bus(interface="remote", channel=remote_bus.removeprefix("remote:")) as listener:
            messages = cell_database(plan.cell).messages
            heartbeats = {m.frame_id for m in messages if m.name.endswith("_Heartbeat")}
            assert unheard(listener, heartbeats, timeout=60.0) == set(), log_of(tmp_path)
        rogue = subprocess.run([sys.executable, "-c", ROGUE, str(cell), remote_bus.removeprefix("remote:"),
                                str(ROGUE_S)], capture_output=True, text=True, timeout=60, check=False)
        assert rogue.returncode == 0, rogue.stderr
        sent = int(rogue.stdout.split()[-1])
        time.sleep(0.5)
        run.send_signal(signal.SIGUSR1)  # the operator's reset, the rogue gone
        code = run.wait(timeout=90)
    finally:
        if run.poll() is None:
            run.kill()
            run.wait()
    log = log_of(tmp_path)
    assert code == 1, log  # a run with a fault on record ends with 1
    assert f"{WORKPIECES} workpieces out" in log, log

    reader = TraceReader(record)
    faults = {e.fields.get("code") for e in reader.records(CellEvent) if e.kind.value == "fault"}
    assert faults == {"intrusion"}
    rejected = [r.reason for r in reader.records(CanRejected)]
    assert rejected and set(rejected) <= {"bad_mac", "stale", "wrong_length"}, set(rejected)
    foreign = [f for f in reader.records(CanFrame) if f.direction == "rx" and f.node is None]
    assert 0 < len(foreign) <= sent  # the rogue's frames with the cell's identifiers, heard
    firings = list(reader.records(NetFiring))
    for controller in plan.controllers:
        mine = [f.transition for f in firings if f.controller == controller.name]
        assert mine and firing_sequence_problem(mine, controller.net) is None, controller.name
    problems, counts = coordination_problems(record, plan, key=KEY)
    assert problems == [] and counts.rejected["bad_mac"] > 0
    database = recording_database(reader, plan.cell.name)
    statuses = 0
    for frame in reader.records(CanFrame):  # no device echoed a rogue Command's sequence number
        message = database.get_message_by_frame_id(frame.frame.frame_id)
        if frame.direction == "tx" and message.name.endswith("_Status"):
            payload = bytes(frame.frame.data)[: message.length]
            assert message.decode(payload, decode_choices=False)["Seq"] != ROGUE_SEQ, frame
            statuses += 1
    assert statuses > 0

    capsys.readouterr()
    assert main(["replay", str(record), "--verify", "--keys", str(keys)]) == 0, capsys.readouterr().err
    out = capsys.readouterr().out
    assert "MACs of the frames sent checked with the key" in out and "match the recording" in out
