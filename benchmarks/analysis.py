"""Benchmark: the vectorised reachability search against the plain breadth-first search.

Run: `python benchmarks/analysis.py [--skip-plain-above N] [--repeat N] [NET ...]`. For each net
it prints the states per second and the peak memory of

- plain: `plain_reachability`, frozenset/tuple markings, a dict of visited states, one Python
  loop per state (the baseline of DESIGN.md's performance table), and
- vectorised: `explore`, whole-frontier numpy expansion, the search `analyse` runs,

with the ratios (target: >= 10x the states/s, <= the plain search's memory). Both build the same
graph (states and edges). Each run is a fresh subprocess that unpickles the net, so the peak RSS
(ru_maxrss) minus the RSS before the search is the search's own memory and no run inherits
another's heap. Then the whole `analyse(invariants=False)` (graph, safeness, deadlocks, liveness and
reversibility) in seconds, and the whole command, `plcnet check NET.yaml` on the net written to a
file (start-up, parsing, the analysis and invariants, the report), in seconds and its process's
peak RSS, with `whole`: the plain search's time over the command's (target: >= 10x in every run);
and the command's CPU time (user + system, start-up included) with the plain search's CPU time over
it, a figure that other load on the machine disturbs less than the wall-clock one.

Nets: the largest of the PNML corpus in tests/data/pnml (mcc/), Philosophers-10 (59k states) and a
cell-shaped safe net (11 machine cycles sharing robots, 147k states: the 125k-state class of
DESIGN.md). `cell-N` names the cell-shaped net of N machines: `cell-14 --repeat 3` is the large
case (2,949,120 states, 14.5M edges), whose plain search takes about a minute.
"""

from __future__ import annotations

import argparse
import json
import os
import pickle
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from plcnet.net.model import Arc, Gate, GateKind, Net, Place, Transition

REPOSITORY_CORPUS = Path(__file__).resolve().parents[1] / "tests" / "data" / "pnml"
CORPUS = Path(os.environ.get("PLCNET_PNML_CORPUS", REPOSITORY_CORPUS))
MCC = ("Anderson-PT-05", "ResAllocation-PT-R003C010", "NQueens-PT-08", "Philosophers-PT-000010")
MACHINES_PER_ROBOT = 5


def cell_net(machines: int) -> Net:
    """Machines cycling raw -> load -> proc -> unload -> raw; a robot per five machines is held
    from the start to the end of loading and of unloading (a resource place like the paper's 7).
    """
    places = [Place(f"R{r}.free", 1) for r in range((machines + 4) // MACHINES_PER_ROBOT)]
    transitions = []
    for m in range(machines):
        robot = f"R{m // MACHINES_PER_ROBOT}.free"
        raw, load, proc, unload = (f"M{m}.{s}" for s in ("raw", "load", "proc", "unload"))
        places += [Place(raw, 1), Place(load), Place(proc), Place(unload)]
        steps = [
            ("load", (raw, robot), (load,), GateKind.INTERNAL_PERMISSIVE),
            ("start", (load,), (proc, robot), GateKind.EXTERNAL_PERMISSIVE),
            ("unload", (proc, robot), (unload,), GateKind.INTERNAL_INHIBITIVE),
            ("out", (unload,), (raw, robot), GateKind.EXTERNAL_INHIBITIVE),
        ]
        transitions += [
            Transition(
                f"M{m}.{name}",
                tuple(map(Arc, ins)),
                tuple(map(Arc, outs)),
                (Gate(f"M{m}.{name}.ok", kind),),
            )
            for name, ins, outs, kind in steps
        ]
    return Net.build(f"cell-{machines}", places, transitions)


def nets(names: list[str]) -> list[Net]:
    from plcnet.net.formats import load_net

    chosen = []
    for name in names or [*MCC, "cell-11"]:
        if name.startswith("cell-"):
            chosen.append(cell_net(int(name.split("-", 1)[1])))
        else:
            chosen.append(load_net(CORPUS / "mcc" / f"{name}.pnml"))
    return chosen


def _rss_now() -> int:
    with open("/proc/self/statm") as statm:
        return int(statm.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")


def _cpu_now() -> float:
    usage = resource.getrusage(resource.RUSAGE_SELF)
    return usage.ru_utime + usage.ru_stime


def worker(mode: str, pickled: str) -> None:
    """One measured run in this fresh process; prints one JSON line."""
    import gc

    from plcnet.net.analysis import analyse, explore
    from plcnet.net.analysis.plain import plain_reachability

    with open(pickled, "rb") as f:
        net = pickle.load(f)
    gc.collect()
    before = _rss_now()
    cpu = _cpu_now()
    start = time.perf_counter()
    if mode == "plain":
        graph = plain_reachability(net)
        states, edges = len(graph.markings), len(graph.edges)
    elif mode == "vectorised":
        result = explore(net)
        states, edges = result.states, result.edges
    else:
        report = analyse(net, invariants=False)
        states, edges = report.states, report.edges
    seconds = time.perf_counter() - start
    cpu = _cpu_now() - cpu
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
    print(json.dumps({"states": states, "edges": edges, "seconds": seconds, "cpu": cpu,
                      "memory": max(0, peak - before)}))  # fmt: skip


def measure_check(path: str) -> dict:
    """`plcnet check` as its own process: wall time and the child's peak RSS (from wait4)."""
    start = time.perf_counter()
    child = subprocess.Popen([sys.executable, "-m", "plcnet", "check", path],
                             stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)  # fmt: skip
    _, status, usage = os.wait4(child.pid, 0)
    seconds = time.perf_counter() - start
    child.returncode = os.waitstatus_to_exitcode(status)
    if child.returncode not in (0, 1):  # 1: a property failed, still a complete analysis
        raise RuntimeError(f"plcnet check {path}: exit {child.returncode}: {child.stderr.read().decode()}")
    child.stderr.close()
    return {"seconds": seconds, "cpu": usage.ru_utime + usage.ru_stime, "memory": usage.ru_maxrss * 1024}


def measure(mode: str, pickled: str) -> dict:
    out = subprocess.run(
        [sys.executable, __file__, "--worker", mode, pickled],
        check=True, capture_output=True, text=True,
    )  # fmt: skip
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("nets", nargs="*", help=f"MCC names or cell-N (default {MCC}, cell-11)")
    parser.add_argument("--skip-plain-above", type=int, default=0, metavar="N",
                        help="do not run the plain search on nets with more than N states")  # fmt: skip
    parser.add_argument("--repeat", type=int, default=1, metavar="N", help="measure every net N times")
    parser.add_argument("--worker", nargs=2, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.worker:
        worker(*args.worker)
        return
    from plcnet.net.formats import save_net

    mb = 1 << 20
    print(f"{'net':28} {'states':>9} {'edges':>9} | {'plain st/s':>10} {'MB':>6} | "
          f"{'vector st/s':>11} {'MB':>6} | {'speed':>6} {'memory':>6} | {'analyse s':>9} | "
          f"{'check s':>7} {'MB':>6} {'whole':>6} | {'cpu s':>6} {'cpu x':>6}")  # fmt: skip
    for net in nets(args.nets):
        with tempfile.TemporaryDirectory() as folder:
            pickled, written = Path(folder, "net.pickle"), Path(folder, f"{net.name}.yaml")
            pickled.write_bytes(pickle.dumps(net))
            save_net(net, written)
            for _ in range(args.repeat):
                print(run_once(net, str(pickled), str(written), args.skip_plain_above, mb), flush=True)


def run_once(net: Net, pickled: str, written: str, skip_plain_above: int, mb: int) -> str:
    """One line of the table: every measurement of one net, each in a fresh process."""
    fast = measure("vectorised", pickled)
    whole = measure("analyse", pickled)
    check = measure_check(written)
    if skip_plain_above and fast["states"] > skip_plain_above:
        plain = None
    else:
        plain = measure("plain", pickled)
        assert (plain["states"], plain["edges"]) == (fast["states"], fast["edges"])
    fast_rate = fast["states"] / fast["seconds"]
    line = f"{net.name:28} {fast['states']:9d} {fast['edges']:9d} | "
    if plain is None:
        line += f"{'-':>10} {'-':>6} | "
    else:
        plain_rate = plain["states"] / plain["seconds"]
        line += f"{plain_rate:10.0f} {plain['memory'] / mb:6.0f} | "
    line += f"{fast_rate:11.0f} {fast['memory'] / mb:6.0f} | "
    if plain is None:
        line += f"{'-':>6} {'-':>6} | "
    else:
        memory_ratio = fast["memory"] / max(1, plain["memory"])
        line += f"{fast_rate / plain_rate:5.1f}x {memory_ratio:5.2f}x | "
    line += f"{whole['seconds']:9.2f} | {check['seconds']:7.2f} {check['memory'] / mb:6.0f} "
    line += f"{'-':>6}" if plain is None else f"{plain['seconds'] / check['seconds']:5.1f}x"
    line += f" | {check['cpu']:6.2f} "
    line += f"{'-':>6}" if plain is None else f"{plain['cpu'] / check['cpu']:5.1f}x"
    return line


if __name__ == "__main__":
    main()
