"""Benchmark: generated C controllers against the Python controllers, stepped and on vcan0.

Run: `python benchmarks/codegen.py [CELL ...] [--workpieces N] [--scans N] [--node NAME ...]`
(default: the paper's cell and the largest cell we have, `generate_cell(11)`: 11 controllers,
129 transitions), and `python benchmarks/codegen.py --vcan [--real-s S]`.

For each cell it generates and builds the C controllers (`plcnet codegen`, `make`), records a run
on the simulated clock and takes each controller's lockstep input from a replay of it (what
`plcnet replay --external` sends). Then:

- lines per second answering that stream: the Python controller behind the protocol in this
  process (what `python -m plcnet.runtime.lockstep` serves, without its start-up) against the C
  program (a process, start-up included); both answers checked equal, line for line;
- scan time, median / p99 / max over `--scans` (100k) scans, each scan timed inside its program
  (the C program's `--scan-times`: clock_gettime around `plc_scan`; the Python controller's
  `SteppedController.scan` with perf_counter), no pipe or text in the figure. The stream has a
  scan at every cycle of the run: the replay's stream leaves out the scans that read nothing and
  did nothing, and they are put back on their grid (both programs must still answer exactly what
  they answered to the replay's stream, so they were idle); it is played again, each time by a
  fresh controller, until there are `--scans` scans;
- the round trip of a scan line in strict lockstep (write it, read the answer up to its `.`), C
  against the reference program, over the replay's stream (cycles with work only).

`--vcan` (through `scripts/vcan-run` where there is no vcan0: a user-mode Linux guest, one CPU):
the paper's cell with every scan at 1 ms (timings x0.3, the emulated firmware at a 20 ms cycle
in both runs so it leaves the CPU to the controllers), for `--real-s` seconds, once with every
controller a generated C process (lateness of every scan from its transcript), once with the
Python daemons (`plcnet run --node`, from their recordings' scan statistics); lateness p50 / p99
/ max per node and the ratios.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import os
import re
import shlex
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from plcnet.cli import main as plcnet_main
from plcnet.control.lockstep import (
    Advance,
    Crash,
    Deliver,
    Heartbeat,
    Quit,
    Resume,
    Scan,
    Start,
    format_time,
    parse_event,
    serve,
    step,
)
from plcnet.control.observer import NullObserver
from plcnet.runtime.lockstep import _builder
from plcnet.testing.monitor import unheard

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "cells" / "robot_cell.yaml"
LARGEST_SEED = 11  # the most transitions of generate_cell(0..59): 129 in 11 controllers
MACHINES = ("CV1", "R", "MC", "CV2")
STARTUP_S = 900.0  # Python daemons scanning at 1 ms leave a Python start-up little of the guest's CPU


# -- lockstep streams ----------------------------------------------------------------------------

def _timed(argv: list[str], text: str) -> tuple[float, list[str]]:
    started = time.perf_counter()
    done = subprocess.run(argv, input=text, capture_output=True, text=True, check=True)
    return time.perf_counter() - started, done.stdout.splitlines()


def _round_trips(argv: list[str], lines: list[str]) -> list[float]:
    """Seconds from writing each `scan` line to reading its answer's `.`, in strict lockstep."""
    child = subprocess.Popen([*argv, "--lockstep"], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True,
                             bufsize=1)
    assert child.stdin is not None and child.stdout is not None
    child.stdout.readline()  # the handshake
    spent: list[float] = []
    for line in lines:
        started = time.perf_counter()
        child.stdin.write(line)
        child.stdin.flush()
        while child.stdout.readline() not in (".\n", ""):
            pass
        if line.startswith("scan "):
            spent.append(time.perf_counter() - started)
    child.stdin.close()
    child.wait(timeout=30)
    return spent


def _time_of(event: object) -> float:
    return event.until if isinstance(event, Advance) else event.at  # type: ignore[attr-defined]


def every_cycle(lines: list[str], cycle_s: float) -> list[str]:
    """The stream with a scan at every deadline of its grid (start + k*cycle, the scheduler's float)
    that falls strictly between two events, with no frame waiting for a scan and the controller
    not silent: the idle scans the replay's stream leaves out."""
    out: list[str] = []
    origin = k = None
    last = None
    waiting = silent = False
    for line in lines:
        event = parse_event(line.rstrip("\n"))
        if isinstance(event, Start):
            origin, k, last = event.at, 1, event.at
            out.append(line)
            continue
        if isinstance(event, Quit):
            out.append(line)
            continue
        assert origin is not None and k is not None and last is not None
        t = _time_of(event)
        while origin + k * cycle_s <= last:
            k += 1
        while origin + k * cycle_s < t:
            if not waiting and not silent:
                out.append(f"scan {format_time(origin + k * cycle_s)}\n")
            k += 1
        out.append(line)
        last = max(last, t)
        if isinstance(event, Deliver):
            waiting = True
        elif isinstance(event, Scan):
            waiting = False
        elif isinstance(event, Crash):
            silent = True
        elif isinstance(event, Resume):
            silent = False
        elif not isinstance(event, Heartbeat | Advance):
            raise ValueError(line)
    return out


def _python_scan_times(cell: str, node: str, lines: list[str]) -> list[float]:
    """Seconds of each scan of the Python controller stepped here from the lines (no text)."""
    _places, build = _builder(cell, node)
    stepped = None
    spent: list[float] = []
    clock = time.perf_counter
    for line in lines:
        event = parse_event(line.rstrip("\n"))
        if isinstance(event, Start):
            stepped = build(event.at, NullObserver())
        elif stepped is not None:
            if isinstance(event, Scan):
                started = clock()
                step(stepped, event)
                spent.append(clock() - started)
            else:
                step(stepped, event)
    if stepped is not None:
        stepped.close()
    return spent


def _c_scan_times(program: Path, text: str, folder: Path) -> list[float]:
    times = folder / "scan-times.txt"
    subprocess.run([str(program), "--lockstep", "--scan-times", str(times)], input=text, capture_output=True,
                   text=True, check=True)
    return [int(line) * 1e-9 for line in times.read_text().split()]


def _answers(cell: str, node: str, text: str) -> list[str]:
    places, stepped = _builder(cell, node)
    answer = io.StringIO()
    serve(node, places, stepped, text.splitlines(keepends=True), answer)
    return answer.getvalue().splitlines()


def _figures(samples: list[float]) -> str:
    ordered = sorted(samples)
    p99 = ordered[min(len(ordered) - 1, round(0.99 * (len(ordered) - 1)))]
    return f"{statistics.median(ordered) * 1e6:8.1f} {p99 * 1e6:8.1f} {ordered[-1] * 1e6:9.1f}"


def _p(samples: list[float], q: float) -> float:
    ordered = sorted(samples)
    return ordered[min(len(ordered) - 1, round(q * (len(ordered) - 1)))]


def bench_cell(cell: str, workpieces: int, scans: int, nodes: list[str] | None, folder: Path) -> int:
    out = folder / "c"
    assert plcnet_main(["codegen", cell, "-o", str(out)]) == 0
    subprocess.run(["make", "-s", "-j2", "-C", str(out)], check=True)
    recording = folder / "run.mcap"
    assert plcnet_main(["run", cell, "--clock", "sim", "--workpieces", str(workpieces),
                        "--record", str(recording), "--quiet"]) == 0
    from plcnet.rulebook import load
    from plcnet.runtime.plan import plan_for_design

    plan = plan_for_design(load(cell).design)
    chosen = nodes or list(plan.names)
    print(f"\n{cell}: {len(plan.names)} controllers, "
          f"{sum(len(plan.controller(n).net.transitions) for n in plan.names)} transitions; "
          f"{workpieces} workpieces on the simulated clock")
    print(f"{'node':<10} {'lines':>7} {'python lines/s':>15} {'C lines/s':>12} {'ratio':>8}")
    streams: dict[str, str] = {}
    for node in chosen:
        stream = folder / f"{node}.in"
        tee = f"tee {shlex.quote(str(stream))} | {shlex.quote(str(out / node))} --lockstep"
        external = f"{node}=sh -c {shlex.quote(tee)}"
        with contextlib.redirect_stdout(io.StringIO()):
            code = plcnet_main(["replay", str(recording), "--verify", "--external", external])
        if code:
            print(f"{node}: the C program does not pass the replay", file=sys.stderr)
            return 1
        text = streams[node] = stream.read_text()
        lines = text.count("\n")
        places, stepped = _builder(cell, node)
        answer = io.StringIO()
        started = time.perf_counter()
        serve(node, places, stepped, text.splitlines(keepends=True), answer)
        python_s = time.perf_counter() - started
        expected = answer.getvalue().splitlines()
        c_s, got = _timed([str(out / node), "--lockstep"], text)
        if got != expected:
            print(f"{node}: the C program's answers differ from the Python controller's", file=sys.stderr)
            return 1
        print(f"{node:<10} {lines:>7} {lines / python_s:>15.0f} {lines / c_s:>12.0f} "
              f"{python_s / c_s:>7.1f}x")
    print(f"\nscan time, us: median p99 max over {scans} scans at every cycle, timed inside each program")
    for node in chosen:
        text = streams[node]
        full = "".join(every_cycle(text.splitlines(keepends=True), plan.controller(node).cycle_s))
        python_full = _answers(cell, node, full)
        _c_s, c_full = _timed([str(out / node), "--lockstep"], full)
        if c_full != python_full or [x for x in python_full if x != "."] != [
                x for x in _answers(cell, node, text) if x != "."]:
            print(f"{node}: the stream at every cycle is answered differently", file=sys.stderr)
            return 1
        lines = full.splitlines(keepends=True)
        c_times: list[float] = []
        python_times: list[float] = []
        passes = 0
        while len(c_times) < scans:
            c_times += _c_scan_times(out / node, full, folder)
            python_times += _python_scan_times(cell, node, lines)
            passes += 1
        c_times, python_times = c_times[:scans], python_times[:scans]
        print(f"{node:<10} C {_figures(c_times)}   Python {_figures(python_times)}   Python/C median "
              f"{statistics.median(python_times) / statistics.median(c_times):6.1f}x p99 "
              f"{_p(python_times, 0.99) / _p(c_times, 0.99):6.1f}x max "
              f"{max(python_times) / max(c_times):6.1f}x  ({passes} passes)")
    print("\nround trip of a scan line, us: median p99 max (pipes and text included; cycles with work)")
    reference = [sys.executable, "-m", "plcnet.runtime.lockstep", cell]
    for node in chosen:
        lines = streams[node].splitlines(keepends=True)
        c_trips = _round_trips([str(out / node)], lines)
        python_trips = _round_trips([*reference, node], lines)
        ratio = statistics.median(python_trips) / statistics.median(c_trips)
        print(f"{node:<10} {len(c_trips):>6} scans  C {_figures(c_trips)}  reference program "
              f"{_figures(python_trips)} ({ratio:.1f}x)")
    return 0


# -- on vcan0 ------------------------------------------------------------------------------------

def in_guest() -> bool:
    return Path("/sys/class/net/vcan0").exists()


def vcan_cell(folder: Path) -> Path:
    """The paper's cell, timings x0.3, every controller scanning at 1 ms."""
    text = PAPER.read_text(encoding="utf-8")
    text = re.sub(r"(\w+_s): ([0-9.]+)", lambda m: f"{m.group(1)}: {float(m.group(2)) * 0.3:g}", text)
    text = text.replace("scan_ms: 10", "scan_ms: 1")
    for node in range(2, 6):
        text = text.replace(f"    node: {node}\n", f"    node: {node}\n    scan_ms: 1\n")
    text += f"\nlibrary: {(PAPER.parent / 'library').as_posix()}\n"
    path = folder / PAPER.name
    path.write_text(text, encoding="utf-8")
    return path


def _heard(ids: set[int], timeout: float) -> None:
    import can

    bus = can.Bus(interface="socketcan", channel="vcan0")
    try:
        if missing := unheard(bus, ids, timeout):
            raise SystemExit(f"codegen benchmark: never heard {sorted(hex(i) for i in missing)}")
    finally:
        bus.shutdown()


def _python(args: list[str], folder: Path, name: str) -> subprocess.Popen[bytes]:
    return subprocess.Popen([sys.executable, "-m", "plcnet", *args, "--bus", "socketcan:vcan0",
                             "--clock", "real", "--quiet", "--record", str(folder / f"{name}.mcap")],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, cwd=folder)


def _stop(procs: dict[str, subprocess.Popen[bytes]], order: list[list[str]]) -> dict[str, int | None]:
    for group in order:
        for name in group:
            if name in procs:
                procs[name].send_signal(signal.SIGTERM)
        for name in group:
            if name in procs:
                try:
                    procs[name].wait(timeout=120)
                except subprocess.TimeoutExpired:
                    procs[name].kill()
                    procs[name].wait()
    return {name: p.returncode for name, p in procs.items()}


def vcan_run(cell: Path, folder: Path, seconds: float, c_programs: Path | None, cycle_ms: float,
             ids: dict[str, int]) -> dict[str, tuple[int, float, float, float]]:
    """One run: the emulator, then the controllers (C processes, or the Python daemons, all started
    at once and waited for), for `seconds` once every controller is heard; each controller's scans
    and lateness p50, p99, max (C: every scan's, from its transcript; Python: its recording's)."""
    procs = {"emulate": _python(["emulate", str(cell), "--cycle-ms", str(cycle_ms)], folder, "emulate")}
    nodes = (*MACHINES, "system")
    started = time.monotonic()
    try:
        _heard({ids[f"{m}_Status"] for m in MACHINES}, STARTUP_S)
        for node in nodes:
            if c_programs is not None:
                transcript = str(folder / f"{node}.transcript")
                procs[node] = subprocess.Popen(
                    [str(c_programs / node), "--channel", "vcan0", "--transcript", transcript],
                    stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
            else:
                procs[node] = _python(["run", str(cell), "--node", node, "--workpieces", "0"], folder, node)
        beats = {ids["SYS_Heartbeat" if node == "system" else f"{node}_Heartbeat"] for node in nodes}
        _heard(beats, STARTUP_S)
        print(f"  {'C programs' if c_programs else 'Python daemons'}: every controller heard after "
              f"{time.monotonic() - started:.1f} s; running {seconds:g} s", flush=True)
        time.sleep(seconds)
    finally:
        codes = _stop(procs, [["system"], list(MACHINES), ["emulate"]])
    if any(codes.values()):
        print(f"  exit codes {codes}", file=sys.stderr)
    figures: dict[str, tuple[int, float, float, float]] = {}
    late = re.compile(r" late=([0-9.]+)")
    for node in nodes:
        if c_programs is not None:
            samples = [float(m.group(1)) if (m := late.search(line)) else 0.0
                       for line in (folder / f"{node}.transcript").read_text().splitlines()
                       if line.startswith("< scan ")]
            figures[node] = (len(samples), _p(samples, 0.5), _p(samples, 0.99), max(samples))
        else:
            from plcnet.trace.reader import TraceReader
            from plcnet.trace.summary import summarise

            s = summarise(TraceReader(folder / f"{node}.mcap")).scan[node]
            figures[node] = (s["scans"], s["lateness_p50_s"], s["lateness_p99_s"], s["lateness_max_s"])
        scans, p50, p99, most = figures[node]
        print(f"    {node:<7} {scans:>6} scans  {_ms3(p50, p99, most)}", flush=True)
    return figures


def bench_vcan(seconds: float, cycle_ms: float) -> int:
    from plcnet.cell import load_cell
    from plcnet.fieldbus import cell_database

    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        cell = vcan_cell(folder)
        ids = {m.name: m.frame_id for m in cell_database(load_cell(cell)).messages}
        programs = folder / "gen"
        assert plcnet_main(["codegen", str(cell), "-o", str(programs)]) == 0
        subprocess.run(["make", "-s", "-C", str(programs)], check=True)
        print(f"scan lateness on vcan0, 1 ms scans, real clock, one process per controller, {seconds:g} s "
              f"each (emulated firmware at {cycle_ms:g} ms): ms p50 / p99 / max", flush=True)
        (folder / "c").mkdir()
        (folder / "py").mkdir()
        c = vcan_run(cell, folder / "c", seconds, programs, cycle_ms, ids)
        python = vcan_run(cell, folder / "py", seconds, None, cycle_ms, ids)
        print("  Python daemons against C programs, lateness p50 / p99 / max:")
        for node in (*MACHINES, "system"):
            ratios = " ".join(f"x{py / max(cc, 1e-9):.1f}" for py, cc in zip(python[node][1:], c[node][1:],
                                                                           strict=True))
            print(f"    {node:<7} {ratios}")
    return 0


def _ms3(p50: float, p99: float, most: float) -> str:
    return f"{p50 * 1e3:7.3f} {p99 * 1e3:7.3f} {most * 1e3:8.3f}"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("cells", nargs="*", metavar="CELL", help="default: the paper's cell and the largest")
    parser.add_argument("--workpieces", type=int, default=10)
    parser.add_argument("--scans", type=int, default=100_000)
    parser.add_argument("--node", action="append", default=None)
    parser.add_argument("--vcan", action="store_true", help="lateness at 1 ms cycles on vcan0 instead")
    parser.add_argument("--real-s", type=float, default=10.0, help="with --vcan: seconds of each run")
    parser.add_argument("--cycle-ms", type=float, default=20.0,
                        help="with --vcan: the emulated firmware's cycle")
    args = parser.parse_args()
    if args.vcan:
        if not in_guest():
            command = [sys.executable, str(Path(__file__).resolve()), *sys.argv[1:]]
            env = {**os.environ, "PLCNET_UML_TIMEOUT": os.environ.get("PLCNET_UML_TIMEOUT", "2400")}
            return subprocess.call([str(ROOT / "scripts" / "vcan-run"), *command], env=env)
        return bench_vcan(args.real_s, args.cycle_ms)
    with tempfile.TemporaryDirectory() as tmp:
        cells = args.cells
        if not cells:
            from plcnet.testing.cells import generate_cell, write_cell

            cells = [str(PAPER), str(write_cell(generate_cell(LARGEST_SEED), Path(tmp) / "largest"))]
        for i, cell in enumerate(cells):
            folder = Path(tmp) / str(i)
            folder.mkdir()
            if bench_cell(cell, args.workpieces, args.scans, args.node, folder):
                return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
