"""The paper's cell as separate daemons on vcan0, watched and driven with can-utils.

Why: production is one process per controller on SocketCAN, stopped by a service manager. One
run here (module fixture) starts `plcnet emulate` and `plcnet run --node M` for CV1, R, MC, CV2
and `--node system`, all daemons (--workpieces 0, real clock, recording), under `candump -L`;
after the first workpiece `cansend` puts a frame with an unknown id and two with a wrong CRC
byte on the bus (each node's kernel filter passes only what it reads); after the third every
daemon gets SIGTERM. The tests check what that run left:
exit codes, recordings, the capture, the rejections. `plcnet emulate` records the whole bus in
one time base; the replay fixture exports that with `plcnet trace --export`, keeps the
controllers' Command frames (each gap 80 ms longer, see `commands_only`) and plays them with
`canplayer` to a fresh `plcnet emulate`, whose machines must report exactly what they reported
in the run.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import can
import pytest
from vcancell import (
    LAST_GLOBAL,
    MACHINES,
    BusWatch,
    Daemon,
    candump,
    plcnet_emulate,
    plcnet_run,
    quick_cell,
    recorded_status_changes,
    start_in_turn,
    wait_for,
)

from plcnet.cell import load_cell
from plcnet.cli import main
from plcnet.clock import Scheduler, SimClock
from plcnet.control.build import build_controller, controller_port
from plcnet.fieldbus import cell_database
from plcnet.runtime.plan import plan_for_cell
from plcnet.trace.reader import TraceReader
from plcnet.trace.summary import summarise

WORKPIECES = 3
GARBAGE = "05A#DEADBEEF"  # function 0 is no function of the protocol: an id no node reads
CONTROLLERS = ("system", *MACHINES)
STARTUP_S = 120.0  # a Python process takes 5-40 s to start in the guest (one CPU, shared)
RUN_S = 60.0
QUIET_S = 1.0  # longer than any firmware action of the quick cell


def tool(name: str) -> str:
    """A can-utils program; missing, it skips or fails by the folder's rule (see conftest)."""
    path = shutil.which(name)
    if path is None:
        reason = f"{name} not found on PATH (can-utils; scripts/vcan-run provides it)"
        if os.environ.get("PLCNET_REQUIRE_SOCKETCAN") == "1":
            pytest.fail(reason, pytrace=False)
        pytest.skip(reason)
    return path


def stop_all(daemons: dict[str, Daemon], order: list[list[str]]) -> dict[str, int]:
    """SIGTERM group by group (each group's daemons at once), waiting for each group to exit."""
    codes: dict[str, int] = {}
    for group in order:
        for name in group:
            if name in daemons:
                daemons[name].signal(signal.SIGTERM)
        for name in group:
            if name in daemons:
                codes[name] = daemons[name].wait()
    return codes


def stopped_outputs(daemons: dict[str, Daemon]) -> str:
    """After a failure: stop whatever still runs and show what each daemon said."""
    for daemon in daemons.values():
        daemon.signal(signal.SIGTERM)
    texts = []
    for name, daemon in daemons.items():
        try:
            daemon.process.wait(timeout=15)
        except subprocess.TimeoutExpired:
            daemon.kill()
        texts.append(f"=== {name}: {daemon.output()}")
    return "\n".join(texts)


def bad_crc(data: bytes) -> str:
    """The same payload with its CRC byte (byte 0 in every message of the protocol) wrong."""
    return f"{data[0] ^ 0xFF:02X}{data[1:].hex().upper()}"


@dataclass
class CellRun:
    folder: Path
    cell: Path
    dbc: Path
    daemons: dict[str, Daemon]
    codes: dict[str, int]
    dump: Path
    fired_at_injection: list[int]
    fired: list[int]
    injected: list[str]

    def recording(self, node: str) -> Path:
        return self.folder / f"{node}.mcap"


@pytest.fixture(scope="module")
def cell_run(tmp_path_factory: pytest.TempPathFactory) -> CellRun:
    folder = tmp_path_factory.mktemp("cell")
    cell, dbc = quick_cell(folder)
    dump = folder / "candump.log"
    dumper = candump(tool("candump"), dump)
    cansend = tool("cansend")
    watch = BusWatch(dbc)
    daemons: dict[str, Daemon] = {}
    codes: dict[str, int] = {}
    try:
        daemons["emulate"] = plcnet_emulate(cell, folder)
        wait_for(lambda: all(watch.seen(f"{m}_Status") for m in MACHINES), STARTUP_S,
                 "the emulated machines' Status", daemons.values())
        daemons["emulate"].promote()

        def start(node: str) -> Daemon:
            daemons[node] = plcnet_run(cell, folder, node)
            return daemons[node]

        start_in_turn(MACHINES, start, lambda m: bool(watch.seen(f"{m}_Heartbeat")), STARTUP_S,
                      daemons.values)
        start_in_turn(["system"], start, lambda _: bool(watch.seen("SYS_Heartbeat")), STARTUP_S,
                      daemons.values)
        wait_for(lambda: watch.fired(LAST_GLOBAL), STARTUP_S + RUN_S, "the first workpiece out",
                 daemons.values())
        fired_at_injection = watch.fired(LAST_GLOBAL)
        injected = [
            GARBAGE,
            f"384#{bad_crc(watch.seen('MC_Status')[-1][2])}",  # MC's Status, for the MC controller
            f"203#{bad_crc(watch.seen('R_Report')[-1][2])}",  # R's Report, for the system
        ]
        for frame in injected:
            subprocess.run([cansend, "vcan0", frame], check=True, timeout=30)
        wait_for(lambda: len(watch.fired(LAST_GLOBAL)) >= WORKPIECES, RUN_S, f"{WORKPIECES} workpieces out",
                 daemons.values())
        fired = watch.fired(LAST_GLOBAL)
        codes = stop_all(daemons, [["system"], list(MACHINES)])
        run_until_quiet(watch, daemons["emulate"])  # the replay test compares complete histories
        codes.update(stop_all(daemons, [["emulate"]]))
    except AssertionError as failure:
        raise AssertionError(f"{failure}\n{stopped_outputs(daemons)}") from None
    finally:
        for daemon in daemons.values():
            daemon.kill()
        dumper.send_signal(signal.SIGINT)
        dumper.wait(timeout=30)
        watch.close()
    return CellRun(folder, cell, dbc, daemons, codes, dump, fired_at_injection, fired, injected)


def test_the_cell_runs_as_daemons_and_each_stops_cleanly_on_sigterm(cell_run: CellRun) -> None:
    assert len(cell_run.fired) >= WORKPIECES
    for name, daemon in cell_run.daemons.items():
        assert cell_run.codes[name] == 0, daemon.output()
        assert "Traceback" not in daemon.stderr, daemon.output()
    for node in CONTROLLERS:
        out = cell_run.daemons[node].stdout
        assert "stopped by SIGTERM" in out and f"recorded to {cell_run.recording(node)}" in out, out
    assert "plcnet emulate: stopped at" in cell_run.daemons["emulate"].stderr


def test_every_recording_is_finished_and_plcnet_trace_summarises_it(
    cell_run: CellRun, capsys: pytest.CaptureFixture[str]
) -> None:
    for node in CONTROLLERS:
        path = cell_run.recording(node)
        reader = TraceReader(path)
        assert reader.truncation is None, reader.truncation
        info = reader.metadata()["plcnet"]
        assert (info["nodes"], info["bus"], info["clock"]) == (node, "socketcan:vcan0", "real")
        assert main(["trace", str(path)]) == 0
        text = capsys.readouterr().out
        assert f"{path}:" in text and "scan lateness" in text and node in text, text
        summary = summarise(reader)
        assert summary.frames > 0 and node in summary.scan
        assert not summary.faults and not summary.holds, (summary.faults, summary.holds)
    emulated = cell_run.recording("emulate")
    assert TraceReader(emulated).truncation is None
    assert main(["trace", str(emulated)]) == 0
    devices = capsys.readouterr().out
    assert all(f"{machine}_DEV" in devices for machine in MACHINES), devices
    system = summarise(TraceReader(cell_run.recording("system")))
    # every global firing the watcher saw is on the system's record (the last maybe not yet seen)
    assert system.global_firings[f"G{LAST_GLOBAL}"] >= len(cell_run.fired)


def test_candump_captured_the_run_and_cantools_decodes_every_frame(cell_run: CellRun) -> None:
    with open(cell_run.dump, "rb") as log:
        decoded = subprocess.run(
            [sys.executable, "-m", "cantools", "decode", "--single-line", str(cell_run.dbc)],
            stdin=log, capture_output=True, text=True, timeout=120, check=True,
        ).stdout.splitlines()
    captured = cell_run.dump.read_text().splitlines()
    assert len(decoded) == len(captured) > 500
    undecoded = [line for line in decoded if " :: " not in line or "Unknown frame id" in line]
    # the one frame nobody may know is the garbage the test injected
    assert [line.split()[2] for line in undecoded] == [GARBAGE], undecoded[:5]
    names = {line.split(" :: ")[1].split("(")[0] for line in decoded if line not in undecoded}
    for machine in MACHINES:
        for kind in ("Command", "Status", "Report", "Heartbeat"):
            assert f"{machine}_{kind}" in names, (machine, kind)
    assert {"SYS_Fire", "SYS_Heartbeat"} <= names
    fires = [line for line in decoded if "SYS_Fire(" in line and f"GlobalId: {LAST_GLOBAL}," in line]
    assert len(fires) >= len(cell_run.fired), fires[:3]


def reads(cell: Path, node: str) -> set[int]:
    """The identifiers controller `node`'s acceptance filter passes (what it reads), as built."""
    loaded = load_cell(cell)
    plan = plan_for_cell(loaded)
    database = cell_database(loaded)
    with can.Bus(interface="virtual", channel=f"reads-{node}") as bus:
        port = controller_port(database, node, bus)
        build_controller(plan, node, port, Scheduler(SimClock()))
        return {f["can_id"] for f in port.filters or ()}


def test_garbage_and_bad_crc_frames_are_counted_and_ignored_and_the_run_goes_on(
    cell_run: CellRun, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["trace", "--json", str(cell_run.recording("system"))]) == 0
    system = json.loads(capsys.readouterr().out)
    assert system["rejected_by_reason"].get("bad_crc", 0) == 1, system["rejected_by_reason"]
    rejected = {node: [m.data for m in TraceReader(cell_run.recording(node)).messages(["/can/rejected"])]
                for node in CONTROLLERS}
    # Each node's kernel filter (CAN_RAW_FILTER) passes only what it reads: the unknown id reaches
    # no node's check; a damaged frame is refused, once, by exactly the nodes that read its id.
    damaged = (0x203, 0x384)
    for node, records in rejected.items():
        read = reads(cell_run.cell, node)
        assert [r for r in records if r["reason"] == "unknown_id"] == [], (node, records[:3])
        expected = [frame_id for frame_id in damaged if frame_id in read]
        assert sorted(r["id"] for r in records if r["reason"] == "bad_crc") == expected, node
    assert 0x384 in reads(cell_run.cell, "MC") and 0x203 in reads(cell_run.cell, "system")
    # the three frames were on the bus: candump, which filters nothing, captured each
    captured = cell_run.dump.read_text(encoding="utf-8")
    for frame in cell_run.injected:
        assert f" {frame}\n" in captured or captured.endswith(f" {frame}"), frame
    # unharmed: workpieces kept coming out, nobody faulted or held
    assert len(cell_run.fired) >= len(cell_run.fired_at_injection) + 2
    assert not system["faults"] and not system["holds"]


# ----- canplayer: the controllers' commands played back to fresh emulated machines -------------

COMMAND_IDS = {0x302, 0x303, 0x304, 0x305}  # CV1_Command .. CV2_Command
MARGIN_S = 0.08  # what the replay adds to every gap between two recorded Command frames


def commands_only(exported: Path, out: Path) -> int:
    """The controllers' Command frames of a candump log, every gap between them MARGIN_S longer.

    Each id keeps all its frames in order, so the E2E counters run on as recorded. Why the
    margin: a controller sends a device its next command as soon as it sees the last one done,
    a few milliseconds after; played at the recorded pace, any extra delay of the fresh emulator
    in the guest (its tasks run tens of milliseconds late now and then) would make a command
    arrive while the device is still busy, and strict firmware refuses it. Gaps that only grow
    keep every order: whatever had finished before a command was sent has finished before it
    arrives, with MARGIN_S to spare, so the devices get the same commands in the same situations.
    """
    frames = [m for m in can.LogReader(exported) if m.arbitration_id in COMMAND_IDS]
    with can.CanutilsLogWriter(out, channel="vcan0") as writer:
        for index, msg in enumerate(frames):
            msg.timestamp += index * MARGIN_S
            writer.on_message_received(msg)
    return len(frames)


@dataclass
class Replay:
    reference: dict[str, list[dict]]
    replayed: dict[str, list[dict]]
    commands: int
    workpieces: int
    code: int
    dbc: Path
    recording: Path  # the fresh emulator's own


def run_until_quiet(watch: BusWatch, emulator: Daemon) -> None:
    """Wait until no machine changed its Status for a while: every action started has ended."""
    wait_for(lambda: watch.quiet_for(QUIET_S), RUN_S, "the machines to come to rest", [emulator])


@pytest.fixture(scope="module")
def replay(tmp_path_factory: pytest.TempPathFactory, cell_run: CellRun) -> Replay:
    """The run's bus as `plcnet emulate` recorded it, its Command frames played to a fresh one."""
    folder = tmp_path_factory.mktemp("replay")
    exported = folder / "bus.log"
    assert main(["trace", str(cell_run.recording("emulate")), "--export", str(exported)]) == 0
    commands = folder / "commands.log"
    count = commands_only(exported, commands)
    fresh: dict[str, Daemon] = {}
    watch = BusWatch(cell_run.dbc)
    try:
        fresh["emulate"] = plcnet_emulate(cell_run.cell, folder, "emulate-again")
        wait_for(lambda: all(watch.seen(f"{m}_Status") for m in MACHINES), STARTUP_S,
                 "the fresh emulated machines' Status", fresh.values())
        fresh["emulate"].promote()
        subprocess.run([tool("canplayer"), "-I", str(commands)], check=True, timeout=2 * RUN_S)
        run_until_quiet(watch, fresh["emulate"])
        code = stop_all(fresh, [["emulate"]])["emulate"]
        replayed = watch.status_changes()
    except AssertionError as failure:
        raise AssertionError(f"{failure}\n{stopped_outputs(fresh)}") from None
    finally:
        for daemon in fresh.values():
            daemon.kill()
        watch.close()
    return Replay(
        reference=recorded_status_changes(cell_run.recording("emulate"), cell_run.dbc),
        replayed=replayed, commands=count, workpieces=len(cell_run.fired), code=code, dbc=cell_run.dbc,
        recording=folder / "emulate-again.mcap",
    )


def carried_out(changes: list[dict], dbc: Path) -> int:
    """Workpieces CV2 finished carrying out: its Status turning to done with Code carry_out."""
    status = BusWatch.load(dbc).get_message_by_name("CV2_Status")
    done = raw(status.get_signal_by_name("State").choices, "done")
    carry_out = raw(status.get_signal_by_name("Code").choices, "carry_out")
    return sum(1 for s in changes if (s["State"], s["Code"]) == (done, carry_out))


def raw(choices: dict, name: str) -> int:
    return next(value for value, label in choices.items() if str(label) == name)


def test_canplayer_replay_of_the_exported_commands_makes_the_machines_react_the_same(replay: Replay) -> None:
    """"The same": for each machine, the sequence of its distinct Status contents (state, command
    code and sequence number, error, sensors, position; all but the E2E counter and CRC), from
    power-on until it came to rest, is identical; so the same workpieces came out."""
    assert replay.code == 0
    assert replay.commands >= 10
    for machine in MACHINES:
        assert len(replay.reference[machine]) > 2, (machine, replay.reference[machine])
        assert replay.replayed[machine] == replay.reference[machine], machine
    # what the fresh emulator recorded that it sent tells the same as the bus
    assert recorded_status_changes(replay.recording, replay.dbc) == replay.replayed
    out = carried_out(replay.reference["CV2"], replay.dbc)
    assert carried_out(replay.replayed["CV2"], replay.dbc) == out >= replay.workpieces
