"""Adversarial runs of the paper's cell with secured frames, on the simulated clock and wire.

A rogue node on the cell's bus (plcnet.testing.rogue) sends well-formed Fires, Releases, Commands
and Status frames with every alive-counter value: as classic frames, with a made-up MAC, signed
with another key. Also: an old recording played onto the live bus, and a controller given the
wrong key. In each: no firing out of turn (the run's firing sequence is the unharmed run's, or
the beginning of it where the cell held), no machine moving on a frame it was not sent by its
controller, the rejections and the intrusion on record, the protocol checked from the
recording's frames against the coordinator table. The issue's burst holds the cell; once the
rogue is gone and the operator has reset, the cell makes every workpiece with the unharmed run's
firing sequence exactly, and `replay --verify` proves the attacked run from its recording (the
rogue's frames are on it), with the key and without.
"""

from __future__ import annotations

from collections import Counter
from pathlib import Path

import pytest

from plcnet.cell import load_cell
from plcnet.cli import main
from plcnet.fieldbus import Endpoint, Frame, Function, secoc, system_message
from plcnet.fieldbus.keyfile import CellKey, write_key_file
from plcnet.fieldbus.secoc import Authenticator
from plcnet.runtime.cellrun import CellRun
from plcnet.runtime.launch import open_recording
from plcnet.runtime.plan import plan_for_cell
from plcnet.testing.coordination import coordination_problems, recording_database
from plcnet.testing.rogue import ROGUE, ROGUE_SEQ, RogueNode, play
from plcnet.trace.reader import TraceReader
from plcnet.trace.records import CanFrame, CanRejected, CellEvent, NetFiring
from plcnet.trace.replay import RecordedRun

KEY = bytes(range(16))
OTHER = bytes(range(16, 32))
WORKPIECES = 3
PLAN = plan_for_cell(load_cell("cells/robot_cell.yaml"))
ROGUE_S = 5.0  # how long the rogue sends (the issue's sent its bursts for 20 s)


def _run(path: Path, *, rogue: str | None = None, wrong_key: str | None = None,
         played: list | None = None, reset: bool = False, rogue_after: int = 0) -> dict:
    """A recorded run to WORKPIECES or a hold, and what the recording says of it. `reset`: the
    rogue sends for ROGUE_S, then leaves; a second later the operator resets the held cell, which
    then runs to WORKPIECES. `rogue_after`: the rogue joins once that many workpieces are out."""
    held = False
    with CellRun(PLAN, bus=None, clock="sim", key=KEY) as run:
        if wrong_key is not None:
            run.controllers[wrong_key].port.endpoint.secure(Authenticator(OTHER))
        with open_recording(run, path, None, "sim") as recording:
            node = None
            if rogue_after:
                run.run(workpieces=rogue_after, until=120.0)
            if rogue is not None:
                node = RogueNode(run.database, run.open_bus(ROGUE), run.scheduler, mode=rogue,
                                 observer=run.observer)
            sent: list = []
            player = None
            if played is not None:
                player = run.open_bus("PLAYER")
                sent = play(played, player, run.scheduler, observer=run.observer)
            if reset:
                assert node is not None
                start = run.scheduler.now()
                run.run(until=start + ROGUE_S)
                held = run.holding
                node.stop()
                run.run(until=start + ROGUE_S + 1.0)
                run.reset()
                run.run(workpieces=WORKPIECES, until=start + ROGUE_S + 120.0)
            else:
                run.run(workpieces=WORKPIECES, until=120.0, stop=lambda: run.holding)
            run.hold_and_stop()
            if node is not None:
                node.close()
                sent = node.sent
            if player is not None:
                player.shutdown()
            device_rejected = {name: dict(device.port.endpoint.rejected)
                               for name, device in run.emulator.nodes.items()}
            recording.finish(run)
        holding, out = run.holding, run.workpieces_out
    record = RecordedRun(path)
    seqs: dict[str, set[int]] = {}  # each device's Status: the command sequence numbers it echoed
    for r in record.records(CanFrame):
        name = _name(run, r.frame.frame_id)
        if r.direction == "tx" and name.endswith("_Status"):
            seqs.setdefault(name, set()).add(_seq(run, r.frame))
    return {
        "path": path, "held": held, "holding": holding, "out": out, "sent": sent,
        "device_rejected": device_rejected,
        "firings": [(f.controller, f.transition, f.global_id) for f in record.records(NetFiring)],
        "faults": [(e.node, e.fields.get("code"), e.text) for e in record.records(CellEvent)
                   if e.kind.value == "fault"],
        "rejected": Counter(r.reason for r in record.records(CanRejected)),
        "status_seqs": seqs,
    }


def _name(run: CellRun, frame_id: int) -> str:
    return run.database.get_message_by_frame_id(frame_id).name


def _seq(run: CellRun, frame) -> int:
    """The command sequence number a device's Status echoes."""
    message = run.database.get_message_by_frame_id(frame.frame_id)
    return int(message.decode(bytes(frame.data)[: message.length], decode_choices=False)["Seq"])


def _fires_on_the_bus(path: Path) -> list[tuple[int, int]]:
    """The coordinator's Fires on record as the bus carried them (each round once: a re-sent Fire
    is the same round), checked with the key: (GlobalId, round) in the order they went out."""
    reader = TraceReader(path)
    endpoint = Endpoint(recording_database(reader, PLAN.cell.name))
    endpoint.secure(Authenticator(KEY, clock=lambda: 0))
    fire, last, fires = system_message(Function.FIRE), {}, []
    for message in reader.frames():
        item = endpoint.decode(message)
        if isinstance(item, Frame) and item.name == fire:
            gid, round_ = int(item.signals["GlobalId"]), int(item.signals["Sequence"])
            if last.get(gid) != round_:
                last[gid] = round_
                fires.append((gid, round_))
    return fires


def _protocol_problems(path: Path, held: bool) -> list[str]:
    problems, _counts = coordination_problems(path, PLAN, key=KEY)
    if held:  # a held cell leaves global transitions unfired: that alone is not a problem
        problems = [p for p in problems if not p.startswith("never fired")]
    return problems


@pytest.fixture(scope="module")
def unharmed(tmp_path_factory) -> dict:
    return _run(tmp_path_factory.mktemp("unharmed") / "run.mcap")


def test_the_unharmed_secured_run_completes_and_keeps_the_protocol(unharmed) -> None:
    assert unharmed["out"] == WORKPIECES and not unharmed["holding"] and not unharmed["faults"]
    assert not unharmed["rejected"] and len(unharmed["firings"]) > 100
    assert _protocol_problems(unharmed["path"], held=False) == []


def test_a_sparse_rogue_changes_nothing_and_is_on_record(unharmed, tmp_path) -> None:
    harmed = _run(tmp_path / "sparse.mcap", rogue="sparse")
    assert len(harmed["sent"]) >= 20
    assert harmed["firings"] == unharmed["firings"]  # exactly the unharmed run's sequence
    assert harmed["out"] == WORKPIECES and not harmed["holding"] and not harmed["faults"]
    assert harmed["rejected"]["bad_mac"] > 0 and set(harmed["rejected"]) == {"bad_mac"}
    assert all(rejected.get("bad_mac") for rejected in harmed["device_rejected"].values())
    assert not any(ROGUE_SEQ in seqs for seqs in harmed["status_seqs"].values())  # no rogue command ran
    assert _protocol_problems(harmed["path"], held=False) == []


@pytest.fixture(scope="module")
def burst(tmp_path_factory) -> dict:
    """The issue's rogue from the start (for ROGUE_S), then the operator's reset and the rest."""
    return _run(tmp_path_factory.mktemp("burst") / "burst.mcap", rogue="burst", reset=True)


def test_the_issues_rogue_holds_the_cell_and_after_a_reset_changes_no_firing(unharmed, burst) -> None:
    assert burst["held"] and len(burst["sent"]) >= 64  # the issue's 64 frames in 20 s, and more
    assert {code for _node, code, _text in burst["faults"]} == {"intrusion"}, burst["faults"]
    assert burst["out"] == WORKPIECES and not burst["holding"]
    assert burst["firings"] == unharmed["firings"]  # exactly the unharmed run's sequence, whole
    assert _fires_on_the_bus(burst["path"]) == _fires_on_the_bus(unharmed["path"])
    assert burst["rejected"]["bad_mac"] > 0
    assert not any(ROGUE_SEQ in seqs for seqs in burst["status_seqs"].values())
    assert _protocol_problems(burst["path"], held=False) == []


def test_a_burst_mid_run_pauses_every_controllers_plan_and_changes_none(unharmed, tmp_path) -> None:
    """Held with a workpiece under way, each controller's own firings are the unharmed ones, in
    their order, and all of them happen. Not their interleaving across controllers: what a machine
    was doing when the cell held ends during the hold, and after the reset the machines go on
    (their local moves, the direct G8) before the coordinator resumes a few heartbeats later, so
    concurrent firings of different controllers come in another order than unharmed (here G6)."""
    harmed = _run(tmp_path / "mid.mcap", rogue="burst", reset=True, rogue_after=1)
    assert harmed["held"] and harmed["out"] == WORKPIECES and not harmed["holding"]
    assert {code for _node, code, _text in harmed["faults"]} == {"intrusion"}
    for controller in PLAN.names:
        assert ([f for f in harmed["firings"] if f[0] == controller]
                == [f for f in unharmed["firings"] if f[0] == controller]), controller
    assert Counter(harmed["firings"]) == Counter(unharmed["firings"])
    assert not any(ROGUE_SEQ in seqs for seqs in harmed["status_seqs"].values())
    assert _protocol_problems(harmed["path"], held=False) == []


def test_replay_verify_proves_the_attacked_run_with_the_key_and_without(burst, tmp_path, capsys) -> None:
    record = RecordedRun(burst["path"])
    rogue = [r for r in record.records(CanFrame) if r.node == ROGUE]
    assert len(rogue) == len(burst["sent"]) and {r.direction for r in rogue} == {"rx"}  # all on record
    keys = write_key_file(tmp_path / "cell.key", CellKey(PLAN.cell.name, KEY))
    capsys.readouterr()
    assert main(["replay", str(burst["path"]), "--verify", "--keys", str(keys)]) == 0
    said = capsys.readouterr().out
    assert "MACs of the frames sent checked with the key" in said
    assert f"{len(burst['firings'])} firings match the recording" in said
    assert main(["replay", str(burst["path"]), "--verify"]) == 0
    assert "MAC checks skipped (no --keys)" in capsys.readouterr().out


def test_an_old_recording_played_onto_the_live_bus_is_stale(unharmed, tmp_path, monkeypatch) -> None:
    real = secoc.clock_ticks
    with monkeypatch.context() as patch:  # a run recorded an hour ago, with the same key
        patch.setattr(secoc, "clock_ticks", lambda: real() - 360_000_000)
        old = _run(tmp_path / "old.mcap")
    assert old["firings"] == unharmed["firings"]
    frames = [(r.time_ns / 1e9, r.to_message()) for r in RecordedRun(old["path"]).records(CanFrame)]
    live = _run(tmp_path / "live.mcap", played=frames)
    assert len(live["sent"]) >= 3
    assert set(live["rejected"]) == {"stale"}  # genuine frames, refused because they are old
    assert {code for _node, code, _text in live["faults"]} == {"intrusion"} and live["holding"]
    assert live["firings"] == unharmed["firings"][: len(live["firings"])]
    assert _protocol_problems(live["path"], held=True) == []


def test_a_controller_with_the_wrong_key_is_refused_by_all_and_moves_nothing(unharmed, tmp_path) -> None:
    harmed = _run(tmp_path / "wrong.mcap", wrong_key="MC")
    assert harmed["holding"] and {code for _n, code, _t in harmed["faults"]} == {"intrusion"}
    nodes = {node for node, _code, _text in harmed["faults"]}
    assert "MC" in nodes and len(nodes) >= 2  # MC refuses the cell's frames, the cell refuses MC's
    assert not any(node == "MC" and gid for node, _t, gid in harmed["firings"])
    assert harmed["status_seqs"]["MC_Status"] == {0}  # its machine ran no command
    firings = [f for f in harmed["firings"] if f[0] != "MC"]
    assert firings == [f for f in unharmed["firings"] if f[0] != "MC"][: len(firings)]
