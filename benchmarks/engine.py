"""Benchmark: the incremental engine against a plain-Python token game, and gate-event cost.

Run: `python benchmarks/engine.py [--seconds S]`. Prints firings per second of

- plain: frozenset markings, every transition re-tested against the axioms at every step, one
  firing per step (the baseline of DESIGN.md's performance table), and
- engine: `Engine.scan()` with gates free, the call a controller's PLC scan makes,

on the same cell-shaped safe nets (1,000 and 52 transitions), with the ratio; then the time of one
gate event (`set_signal` flipping a gate) on a net and on one ten times larger, with the ratio,
which must stay near 1 (the event costs its gates, not the net).

The nets: many machines, each cycling raw -> loading -> processing -> unloading -> raw, and a
robot per five machines, held from the start of loading to its end and from the start of
unloading to its end (a resource place, like the paper's place 7). Every machine has gates of all
four kinds. The nets are live and safe, so both games run as long as asked.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable

from plcnet.net.engine import Engine
from plcnet.net.model import Arc, Command, Gate, GateKind, Net, Place, Transition

MACHINES_PER_ROBOT = 5


def cell_net(machines: int) -> Net:
    """A cell of `machines` machine cycles (4 transitions each) sharing robots."""
    places: list[Place] = []
    transitions: list[Transition] = []
    robots = (machines + MACHINES_PER_ROBOT - 1) // MACHINES_PER_ROBOT
    for r in range(robots):
        places.append(Place(f"R{r}.free", 1))
    for m in range(machines):
        robot = f"R{m // MACHINES_PER_ROBOT}.free"
        raw, load, proc, unload = (f"M{m}.{s}" for s in ("raw", "load", "proc", "unload"))
        places += [
            Place(raw, 1),
            Place(load, commands=(Command.of(f"R{m // MACHINES_PER_ROBOT}", "load", {"m": m}),)),
            Place(proc, commands=(Command.of(f"M{m}", "process"),)),
            Place(unload, commands=(Command.of(f"R{m // MACHINES_PER_ROBOT}", "unload", {"m": m}),)),
        ]

        def t(name: str, ins: tuple[str, ...], outs: tuple[str, ...], gate: Gate) -> Transition:
            return Transition(name, tuple(map(Arc, ins)), tuple(map(Arc, outs)), (gate,))

        transitions += [
            t(f"M{m}.load", (raw, robot), (load,), Gate(f"M{m}.part", GateKind.INTERNAL_PERMISSIVE)),
            t(f"M{m}.start", (load,), (proc, robot), Gate(f"M{m}.clamped", GateKind.EXTERNAL_PERMISSIVE)),
            t(f"M{m}.unload", (proc, robot), (unload,), Gate(f"M{m}.fault", GateKind.INTERNAL_INHIBITIVE)),
            t(f"M{m}.out", (unload,), (raw, robot), Gate(f"M{m}.jam", GateKind.EXTERNAL_INHIBITIVE)),
        ]
    return Net.build(f"cell-{machines}", places, transitions)


class PlainGame:
    """The baseline: frozenset markings and a full re-evaluation of the axioms at every step."""

    def __init__(self, net: Net) -> None:
        self.transitions = [
            (t.name, frozenset(t.input_places), frozenset(t.output_places)) for t in net.transitions
        ]
        self.marking = net.initial_marking
        self.steps = 0

    def step(self) -> str:
        marking = self.marking
        enabled = [
            (name, pre, post)
            for name, pre, post in self.transitions
            if pre <= marking and not (post - pre) & marking
        ]
        name, pre, post = enabled[self.steps % len(enabled)]
        self.marking = (marking - pre) | post
        self.steps += 1
        return name


Round = Callable[[], int]


def best_rates(games: list[Round], seconds: float, rounds: int = 8) -> list[float]:
    """The best rate (count / second) of each game over `rounds` rounds, the games taking turns.

    The machine is shared: taking turns lets every game see the same disturbances, and the best
    round of each is the one least disturbed.
    """
    best = [0.0] * len(games)
    for _ in range(rounds):
        for i, game in enumerate(games):
            count = 0
            start = time.perf_counter()
            deadline = start + seconds / rounds / len(games)
            while time.perf_counter() < deadline:
                count += game()
            best[i] = max(best[i], count / (time.perf_counter() - start))
    return best


def plain_round(net: Net) -> Round:
    game = PlainGame(net)

    def hundred_steps() -> int:
        for _ in range(100):
            game.step()
        return 100

    return hundred_steps


def engine_round(net: Net) -> tuple[Round, Callable[[], float]]:
    """Twenty `Engine.scan()`s with gates free, and the mean firings per scan so far."""
    engine = Engine(net, gates_free=True)
    scans = fired = 0

    def twenty_scans() -> int:
        nonlocal scans, fired
        count = 0
        for _ in range(20):
            count += len(engine.scan())
        scans += 20
        fired += count
        return count

    return twenty_scans, lambda: fired / scans


def gate_event_round(machines: int) -> Round:
    """`set_signal` flipping gates (each changes a transition's enabling) spread over the net."""
    net = cell_net(machines)
    allowing = {signal: not signal.endswith((".fault", ".jam")) for signal in net.signals}
    engine = Engine(net, allowing)
    # The part-present gates of 50 machines spread over the net, all of enabled transitions.
    signals = [f"M{m}.part" for m in range(0, machines, max(1, machines // 50))]
    value = False

    def one_flip_each() -> int:
        nonlocal value
        value = not value
        for signal in signals:
            engine.set_signal(signal, value)
        return len(signals)

    return one_flip_each


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=2.0, help="time per game measured")
    args = parser.parse_args()

    print("token game, firings per second (same net, same process)")
    print(f"{'net':<28}{'plain':>12}{'engine':>14}{'ratio':>9}{'target':>9}   per scan")
    for machines, target in ((250, 50), (13, 5)):
        net = cell_net(machines)
        scans, per_scan_so_far = engine_round(net)
        plain, engine = best_rates([plain_round(net), scans], 2 * args.seconds)
        per_scan = per_scan_so_far()
        label = f"{len(net.transitions)} transitions, {len(net.places)} places"
        print(
            f"{label:<28}{plain:>12,.0f}{engine:>14,.0f}{engine / plain:>8.1f}x"
            f"{'>=' + str(target) + 'x':>9}   {per_scan:.1f}"
        )

    print()
    print("gate event (set_signal flipping a gate), microseconds")
    small_rate, large_rate = best_rates([gate_event_round(250), gate_event_round(2500)], args.seconds)
    small, large = 1 / small_rate, 1 / large_rate
    print(f"  1,000 transitions: {small * 1e6:.3f} us")
    print(f" 10,000 transitions: {large * 1e6:.3f} us")
    print(f"  ratio large/small: {large / small:.2f} (flat is ~1)")


if __name__ == "__main__":
    main()
