"""Controllers killed with SIGKILL and started again on vcan0: the cell rejoins and finishes.

Why: a restart in production is a process on SocketCAN that dies (a crash, a watchdog, a power
cut) and is started again by its service manager; nothing of it survives but its retained state.
`tests/runtime/test_restart_processes.py` does this over python-can-remote; here it runs on the
kernel's CAN stack in the guest, `plcnet emulate` and the five controllers as processes with one
--state-dir. After the first workpiece the R controller is killed, started again ~2 s later and,
once its heartbeat is back (its `Starts` counted up), the operator resets the hold the system
controller latched meanwhile; then the system controller is killed and started again (it needs
no reset). The cell must get two more workpieces out with every coordinated round fired once
(Fire sequence numbers per global transition go 1, 2, 3), every recording must verify up to
where it ends, and the held bus must be quiet: heartbeats and machine status, hardly more.
"""

from __future__ import annotations

import time

import pytest
from vcancell import (
    LAST_GLOBAL,
    MACHINES,
    BusWatch,
    Daemon,
    RetainingControllers,
    heartbeat_name,
    plcnet_emulate,
    promote_when_running,
    quick_cell,
    start_in_turn,
    wait_for,
    watch_everything,
)

from plcnet.control.node import STARTS_MODULO
from plcnet.control.system import REFIRE_LIMIT, REFIRE_MARGIN
from plcnet.runtime.replay import verify_recording
from plcnet.trace.reader import TraceReader

CONTROLLERS = ("system", *MACHINES)
STARTUP_S = 120.0  # a Python process takes 5-40 s to start in the guest (one CPU, shared)
RUN_S = 60.0
DEAD_S = 2.0  # how long a killed controller stays down before it is started again
HOLD_ALLOWANCE = 1.25  # a held bus may carry this much over heartbeats and status (answers, and
# the machines finishing their local steps: a hold stops global transitions, not local ones)
LONG_HOLD_S = 2.0  # holds shorter than this are mostly the machines finishing what they did


def starts(watch: BusWatch, node: str) -> int:
    last = watch.last(heartbeat_name(node))
    assert last is not None, node
    return int(last[1]["Starts"])


def beat_time(watch: BusWatch, node: str) -> float:
    last = watch.last(heartbeat_name(node))
    return last[0] if last else 0.0


def fire_rounds_problems(fires: list[tuple[int, int]]) -> list[str]:
    """Per global transition, its Fire sequence numbers in bus order must go 1, 2, 3: a Fire sent
    again may repeat, even an older round between newer ones, but no round is skipped."""
    by_gid: dict[int, list[int]] = {}
    for gid, sequence in fires:
        by_gid.setdefault(gid, []).append(sequence)
    problems = []
    for gid, sequences in by_gid.items():
        distinct = list(dict.fromkeys(sequences))
        if distinct != list(range(1, len(distinct) + 1)):
            problems.append(f"G{gid}: {sequences}")
    return problems


def quiet_rate(watch: BusWatch) -> float:
    """Frames a second of a bus where nothing happens: every heartbeat and every machine's Status,
    at the cycle times of the cell's DBC."""
    names = [*(heartbeat_name(n) for n in CONTROLLERS), *(f"{m}_Status" for m in MACHINES)]
    return sum(1000.0 / watch.db.get_message_by_name(name).cycle_time for name in names)


def holds(frames: list[tuple[float, str, dict, bytes]], hold: int) -> list[tuple[float, float]]:
    """(start, end) of every stretch the system's heartbeats said hold (raw State `hold`)."""
    spans: list[tuple[float, float]] = []
    start: float | None = None
    for t, name, signals, _data in frames:
        if name != heartbeat_name("system"):
            continue
        if signals["State"] == hold and start is None:
            start = t
        elif signals["State"] != hold and start is not None:
            spans.append((start, t))
            start = None
    return spans


def in_span(frames: list[tuple[float, str, dict, bytes]], span: tuple[float, float]) -> tuple[float, int]:
    """Frames a second and Fire frames on the bus within `span`."""
    a, b = span
    inside = [name for t, name, _s, _d in frames if a <= t < b]
    return len(inside) / (b - a), inside.count("SYS_Fire")


def outs(watch: BusWatch) -> int:
    return len(watch.fired(LAST_GLOBAL))


@pytest.mark.socketcan
def test_r_and_the_system_killed_and_started_again_the_cell_rejoins_and_finishes(tmp_path) -> None:
    cell, dbc = quick_cell(tmp_path)
    watch = watch_everything(dbc)
    controllers = RetainingControllers(cell, tmp_path)
    emulate: Daemon | None = None
    log: list[str] = []
    began = time.monotonic()

    def note(what: str) -> None:
        log.append(f"{time.monotonic() - began:6.2f} {what}")

    def alive() -> list[Daemon]:
        return [*controllers.running.values(), *([emulate] if emulate else [])]

    def restart(node: str) -> tuple[int, int]:
        """Kill `node`, start it again after DEAD_S, wait for its heartbeat: its Starts before
        and after."""
        before = starts(watch, node)
        controllers.kill(node)
        note(f"killed {node}")
        time.sleep(DEAD_S)
        last_beat = beat_time(watch, node)
        daemon = controllers.start(node)
        note(f"started {daemon.name}")
        promote_when_running(daemon, lambda: beat_time(watch, node) > last_beat, STARTUP_S, alive)
        note(f"{daemon.name} heard, Starts {starts(watch, node)}")
        return before, starts(watch, node)

    codes: dict[str, int] = {}
    try:
        emulate = plcnet_emulate(cell, tmp_path)
        wait_for(lambda: all(watch.last(f"{m}_Status") for m in MACHINES), STARTUP_S,
                 "the emulated machines' Status", alive())
        emulate.promote()
        start_in_turn(MACHINES, controllers.start, lambda m: watch.last(heartbeat_name(m)) is not None,
                      STARTUP_S, alive)
        start_in_turn(["system"], controllers.start, lambda n: watch.last(heartbeat_name(n)) is not None,
                      STARTUP_S, alive)
        note("all started")
        wait_for(lambda: outs(watch) >= 1, STARTUP_S + RUN_S, "the first workpiece out", alive())
        note("first workpiece out")

        r_starts = restart("R")
        wait_for(lambda: watch.state("R") == "run", RUN_S, "R rejoining (its heartbeat saying run)", alive())
        assert watch.state("system") == "hold", "the system did not hold the cell while R was gone"
        fires = len(watch.seen("SYS_Fire"))
        controllers.reset()
        note("reset")
        wait_for(lambda: watch.state("system") == "run", RUN_S, "the reset to clear the hold", alive())
        wait_for(lambda: len(watch.seen("SYS_Fire")) > fires, RUN_S, "a Fire after the reset", alive())
        note("running again")

        system_starts = restart("system")
        out = outs(watch)
        wait_for(lambda: outs(watch) >= out + 2, 2 * RUN_S, "two more workpieces out", alive())
        note(f"{outs(watch)} workpieces out")
        codes = controllers.stop([["system"], list(MACHINES)])
        emulate.signal()
        codes["emulate"] = emulate.wait()
        note("stopped")
    except AssertionError as failure:
        outputs = controllers.outputs()
        if emulate is not None:
            emulate.signal()
            outputs += f"\n=== emulate: {emulate.output()}"
        raise AssertionError(f"{failure}\n{log}\n{outputs}") from None
    finally:
        controllers.close()
        if emulate is not None:
            emulate.kill()
        watch.close()

    assert r_starts[1] == (r_starts[0] + 1) % STARTS_MODULO, r_starts
    assert system_starts[1] == (system_starts[0] + 1) % STARTS_MODULO, system_starts
    assert all(code == 0 for code in codes.values()), (codes, controllers.outputs())
    frames = watch.everything()
    fired = [(int(s["GlobalId"]), int(s["Sequence"])) for _t, name, s, _d in frames if name == "SYS_Fire"]
    assert fire_rounds_problems(fired) == []

    hold = next(k for k, v in watch.db.get_message_by_name(heartbeat_name("system"))
                .get_signal_by_name("State").choices.items() if str(v) == "hold")
    spans = [span for span in holds(frames, hold) if span[1] - span[0] >= LONG_HOLD_S]
    assert spans, "no hold of the cell while R was gone"
    quiet = quiet_rate(watch)
    print(*log, sep="\n")  # the run's timeline, with -s
    for span in spans:
        rate, fires_held = in_span(frames, span)
        print(f"hold {span[1] - span[0]:.2f} s: {rate:.1f} frames/s (quiet bus {quiet:.0f}), "
              f"{fires_held} Fire frames")
        assert rate <= quiet * HOLD_ALLOWANCE, (span, rate, quiet)
        # No Fire storm: the recent Fires a node missed, each sent again at most REFIRE_LIMIT times.
        assert fires_held <= REFIRE_LIMIT * (REFIRE_MARGIN + 4), (span, fires_held)

    # Every frame a restarted node sends continues its alive counter from the retained state but
    # the heartbeat's (it moves on between scans): a receiver refuses at most that first one, as
    # a counter that skipped or repeated.
    restarted = {watch.db.get_message_by_name(heartbeat_name(n)).frame_id for n in ("R", "system")}
    for path in controllers.recordings:
        refused = [(m.data["id"], m.data["reason"]) for m in TraceReader(path).messages(["/can/rejected"])]
        assert all(frame in restarted and why in ("skipped_counter", "repeated_counter")
                   for frame, why in refused), (path.name, refused)
        assert len(refused) == len({frame for frame, _why in refused}), (path.name, refused)

    assert len(controllers.recordings) == len(CONTROLLERS) + 2
    for path in controllers.recordings:
        report = verify_recording(path)
        assert report.divergence is None, (path.name, report.lines())
        if path not in controllers.killed:
            assert report.truncation is None, (path.name, report.truncation)
