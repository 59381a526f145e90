"""Generated function blocks decide as plcnet's controllers do, scan by scan.

Each block runs in a small ST interpreter (`st_reading.Instance`) beside a reference built from
plcnet's own objects: the net's `Engine`, the `ParticipantSide` or `CoordinatorSide` of the
protocol, `commit` for promised parts and the system controller's own `_arbitrate`, stepped in the
order `MachineController.scan` and `SystemController.scan` step them. Gates, decisions and
reports are drawn at random each scan (a Fire only for what was reported, now and then one with a
stale sequence number); after every scan the marking, the firings, the commands, the reports,
requests, replies and Fires and the reservations must be the same.
"""

from __future__ import annotations

import random
from dataclasses import dataclass, field
from pathlib import Path
from types import SimpleNamespace

import pytest
from st_reading import Instance, quoted

from plcnet.codegen.st import blocks_for
from plcnet.control.commit import commit
from plcnet.control.plan import SYSTEM, CellPlan, ControllerPlan, GlobalSpec, Via
from plcnet.control.protocol import CoordinatorSide, ParticipantSide, next_seq
from plcnet.control.system import SystemController
from plcnet.errors import DesignCheckFailed, InputError
from plcnet.net.engine import Engine, Firing
from plcnet.net.model import Arbitration, Arc, Command, ConflictRule, Gate, GateKind, Net, Place, Transition
from plcnet.rulebook import load
from plcnet.runtime.plan import plan_for_design
from plcnet.testing.cells import generate_cell, write_cell

ROOT = Path(__file__).resolve().parents[2]
SCANS = 150


@pytest.fixture(scope="module")
def plans(tmp_path_factory: pytest.TempPathFactory) -> dict[str, CellPlan]:
    out = {name: plan_for_design(load(ROOT / "cells" / f"{name}.yaml").design)
           for name in ("robot_cell", "two_robot_cell")}
    folder = tmp_path_factory.mktemp("cells")
    for seed in range(40):
        try:
            plan = plan_for_design(load(write_cell(generate_cell(seed), folder / str(seed))).design)
        except (InputError, DesignCheckFailed):
            continue
        if any(r.rule is Arbitration.ROTATION for c in plan.controllers for r in c.net.arbitration):
            out[f"generated{seed}"] = plan
            break
    assert len(out) == 3, "no generated cell with a rotation rule among 40 seeds"
    return out


@dataclass
class Names:
    """The block's identifiers by the net's names, read from the declarations' comments."""

    place: dict[str, str] = field(default_factory=dict)
    fired: dict[str, str] = field(default_factory=dict)
    command: dict[str, str] = field(default_factory=dict)
    gate: dict[str, str] = field(default_factory=dict)

    @staticmethod
    def of(fb: Instance) -> Names:
        names = Names()
        for ident, d in fb.decls.items():
            if d.section == "VAR_INPUT" and (signal := quoted(d.doc, "gate signal")) is not None:
                names.gate[signal] = ident
            elif d.section == "VAR_OUTPUT" and (t := quoted(d.doc, "transition")) is not None:
                names.fired[t] = ident
            elif d.section == "VAR_OUTPUT" and (p := quoted(d.doc, "place")) is not None:
                names.command[p] = ident
            elif d.section == "VAR" and (p := quoted(d.doc, "place")) is not None:
                names.place[p] = ident
        return names


def role(plan: CellPlan, gid: str, name: str) -> str:
    spec = next(g for g in plan.globals if g.gid == gid)
    if spec.via is Via.COORDINATOR:
        return "participant"
    return "initiator" if spec.machines[0] == name else "responder"


class MachineReference:
    """`MachineController.scan`'s decisions on plcnet's own engine and protocol state."""

    def __init__(self, plan: CellPlan, name: str) -> None:
        net = plan.controller(name).net
        self.name, self.engine = name, Engine(net)
        self.side = ParticipantSide(name, net, plan.globals, retry_s=float("inf"))  # retries: the PLC's
        self.signals: dict[str, bool] = {}

    def scan(self, gates: dict[str, bool], decisions: dict[str, tuple[str, int]], run: bool) -> dict:
        out: dict = {"fired": set(), "commands": set(), "announced": {}, "replies": {}}
        changed = {k: v for k, v in gates.items() if self.signals.get(k) != v}
        self.signals.update(changed)
        self.engine.set_signals(changed)
        for gid, (kind, seq) in decisions.items():
            if kind == "Fire" and (part := self.side.on_fire(gid, seq)) is not None:
                self._after(commit(self.engine, part), out)
        for gid, (kind, seq) in decisions.items():
            if kind == "Release":
                self.side.on_release(gid, seq)
        for gid, (kind, seq) in decisions.items():
            if kind == "Reply" and (part := self.side.on_fire(gid, seq)) is not None:
                self._after(commit(self.engine, part), out)
            elif kind == "Request" and self.side.on_request(gid, seq):
                out["replies"][gid] = seq
        if not run:
            return out
        for firing in self.engine.scan(exclude=self.side.all_parts, reserved=self.side.reserved):
            self._after(firing, out)
        for gid, seq in self.side.responder_ready(self.engine.fireable):
            self._after(commit(self.engine, self.side.responded(gid)), out)
            out["replies"][gid] = seq
        out["announced"] = dict(self.side.to_announce(self.engine.fireable, 0.0))
        return out

    def _after(self, firing: Firing, out: dict) -> None:
        out["fired"].add(firing.transition)
        places = self.engine.net.place_index
        for place in firing.marked:
            if any(c.machine == self.name for c in self.engine.net.places[places[place]].commands):
                out["commands"].add(place)
                done = f"{self.name}.done"
                self.signals[done] = False
                self.engine.set_signal(done, False)


def draw_decisions(rng: random.Random, plan: CellPlan, name: str, side: ParticipantSide) -> dict:
    out = {}
    for gid in side.parts:
        r = role(plan, gid, name)
        pending = side.pending.get(gid)
        if r == "responder":
            if rng.random() < 0.3:
                fired = side.fired_seq[gid]
                out[gid] = ("Request", fired if fired and rng.random() < 0.15 else next_seq(fired))
        elif pending is not None and rng.random() < 0.35:
            seq = pending.seq if rng.random() < 0.9 else next_seq(pending.seq)
            kind = "Reply" if r == "initiator" else ("Release" if rng.random() < 0.05 else "Fire")
            out[gid] = (kind, seq)
    return out


def machine_inputs(fb: Instance, names: Names, gates: dict[str, bool], decisions: dict, run: bool) -> dict:
    inputs: dict = {"Run": run, **{names.gate[s]: v for s, v in gates.items()}}
    for ident, d in fb.decls.items():  # no decision frame unless one is drawn
        if d.section == "VAR_INPUT" and d.type == "BOOL" and ident not in inputs:
            inputs[ident] = False
    for gid, (kind, seq) in decisions.items():
        inputs[f"{gid}_{kind}"] = True
        inputs[f"{gid}_{kind}Seq"] = seq
    return inputs


def compare_machine(fb: Instance, names: Names, ref: MachineReference, out: dict, plan: CellPlan,
                    where: str) -> None:
    engine, side = ref.engine, ref.side
    assert {p for p, ident in names.place.items() if fb[ident]} == set(engine.marking), where
    assert {t for t, ident in names.fired.items() if fb[ident]} == out["fired"], where
    assert {p for p, ident in names.command.items() if fb[ident]} == out["commands"], where
    assert not fb["Fault"], where
    for gid in side.parts:
        r = role(plan, gid, ref.name)
        if r == "responder":
            assert fb[f"{gid}_Reply"] == (gid in out["replies"]), f"{where} {gid}"
            if gid in out["replies"]:
                assert fb[f"{gid}_ReplySeq"] == out["replies"][gid], f"{where} {gid}"
            continue
        pulse = "Report" if r == "participant" else "Request"
        assert fb[f"{gid}_{pulse}"] == (gid in out["announced"]), f"{where} {gid}"
        assert fb[f"{gid}_Pending"] == (gid in side.pending), f"{where} {gid}"
        if gid in side.pending:
            assert fb[f"{gid}_Seq"] == side.pending[gid].seq, f"{where} {gid}"


def run_machine(plan: CellPlan, name: str, label: str, scans: int) -> set[str]:
    """Step the block and the reference side by side; the transitions that fired."""
    controller = plan.controller(name)
    fb = Instance(blocks_for(plan, [name])[0].st_text())
    names = Names.of(fb)
    ref = MachineReference(plan, name)
    rng = random.Random(f"{label}/{name}")
    gates = dict.fromkeys(controller.net.signals, False)
    fired_any: set[str] = set()
    for scan in range(scans):
        for signal in gates:
            if rng.random() < 0.3:
                gates[signal] = not gates[signal]
        decisions = draw_decisions(rng, plan, name, ref.side)
        run = rng.random() < 0.9
        fb.call(**machine_inputs(fb, names, gates, decisions, run))
        out = ref.scan(gates, decisions, run)
        compare_machine(fb, names, ref, out, plan, f"{label} {name} scan {scan}")
        fired_any |= out["fired"]
    return fired_any


def test_machine_blocks_scan_as_the_machine_controllers(plans: dict[str, CellPlan]) -> None:
    for label, plan in plans.items():
        for name in plan.names:
            if name != SYSTEM:
                assert run_machine(plan, name, label, SCANS), f"{label} {name}: nothing fired"


def conflicted(plan: CellPlan) -> CellPlan:
    """The robot cell with R's net replaced by one full of conflicts: local transitions that
    compete under ORDER, PRIORITY and ROTATION rules (one rotation whose members also fire
    together, so which winner it turns past matters), gates of every kind, and parts of a
    coordinated, an initiated and an answered direct global transition that compete with them
    (and with each other) for places, so arbitration and reservations decide what fires."""
    ep, ip, ii = GateKind.EXTERNAL_PERMISSIVE, GateKind.INTERNAL_PERMISSIVE, GateKind.INTERNAL_INHIBITIVE

    def t(name: str, ins: str, outs: str, *gates: tuple[str, GateKind], priority: int = 0) -> Transition:
        return Transition(name, tuple(Arc(p) for p in ins.split()), tuple(Arc(p) for p in outs.split()),
                          tuple(Gate(s, k) for s, k in gates), priority)

    places = [Place("a", 1), Place("b", commands=(Command.of("R", "grip"),)),
              Place("c", commands=(Command.of("R", "release"),)), Place("d", 1),
              Place("e", commands=(Command.of("R", "home"),)),
              Place("f", commands=(Command.of("R", "move", {"target": "S11"}), Command.of("R", "retreat"))),
              Place("h", 1), Place("k"), Place("x1", 1), Place("x2", 1), Place("y1"), Place("y2"),
              Place("w"), Place("v")]
    transitions = [
        t("first", "a", "b", ("R.done", ep)), t("second", "a", "c", ("R.at_S11", ip)),
        t("spin1", "d", "e"), t("spin2", "d", "f", ("R.holding", ii)), t("spin3", "d h", "k"),
        t("back_b", "b", "a", priority=1), t("back_c", "c", "a", ("R.done", ep), priority=2),
        t("back_e", "e", "d", ("R.done", ep)), t("back_f", "f", "d"), t("back_k", "k", "d h"),
        t("loop", "a b", "b", ("R.at_S11", ii)),
        t("r1", "x1", "y1", ("R.at_S11", ip)), t("r2", "x2", "y2"), t("r3", "x1", "w"),
        t("r4", "x2", "v", ("R.holding", ii)), t("y1_back", "y1", "x1"),
        t("y2_back", "y2", "x2", ("R.done", ep)), t("w_back", "w", "x1"), t("v_back", "v", "x2"),
        t("p1", "d h", "e h"), t("p2", "h", "k", ("R.done", ep)), t("p3", "a", "c", ("R.holding", ip)),
    ]
    rules = [ConflictRule(("second", "first", "loop")),
             ConflictRule(("spin1", "spin2", "spin3"), Arbitration.ROTATION),
             ConflictRule(("back_b", "back_c"), Arbitration.PRIORITY),
             ConflictRule(("r1", "r2", "r3", "r4"), Arbitration.ROTATION)]
    net = Net.build("conflicted-R", places, transitions, rules)
    controllers = tuple(
        ControllerPlan(c.name, c.node_id, c.cycle_s, net, c.machine) if c.name == "R" else c
        for c in plan.controllers
    )
    globals_ = (
        GlobalSpec("G1", 1, ("system", "R"), (("system", "1"), ("R", "p1")), Via.COORDINATOR),
        GlobalSpec("G2", 2, ("R", "MC"), (("R", "p2"), ("MC", "G8")), Via.DIRECT),
        GlobalSpec("G3", 3, ("MC", "R"), (("MC", "G9"), ("R", "p3")), Via.DIRECT),
    )
    return CellPlan(plan.cell, controllers, globals_, plan.heartbeat_s)


def test_a_block_arbitrates_and_reserves_as_the_engine(plans: dict[str, CellPlan]) -> None:
    plan = conflicted(plans["robot_cell"])
    fired = run_machine(plan, "R", "conflicted", 4 * SCANS)
    competing = {"first", "second", "spin1", "spin2", "spin3", "r1", "r2", "r3", "r4", "p1", "p2", "p3"}
    assert fired >= competing, f"never fired: {sorted(competing - fired)}"


class SystemReference:
    """`SystemController.scan`'s decisions on plcnet's coordinator, engine and arbitration."""

    def __init__(self, plan: CellPlan) -> None:
        self.engine = Engine(plan.controller(SYSTEM).net)
        self.coordinator = CoordinatorSide(plan.globals, {c.name: c.net for c in plan.controllers})
        parts = {s.part(SYSTEM): gid for gid, s in self.coordinator.specs.items() if SYSTEM in s.participants}
        self.view = SimpleNamespace(coordinator=self.coordinator, engine=self.engine, _system_parts=parts)

    def scan(self, reports: dict[tuple[str, str], int], down: set[str], run: bool) -> dict:
        out: dict = {"fired": set(), "fires": {}, "refires": set()}
        for (gid, machine), seq in reports.items():
            if self.coordinator.on_report(gid, machine, seq, True) == "refire":
                out["refires"].add(gid)
        if not run:
            return out
        ready = self.coordinator.ready(set(self.engine.fireable), down)
        for gid in SystemController._arbitrate(self.view, ready):
            out["fires"][gid] = self.coordinator.fired(gid)
            spec = self.coordinator.specs[gid]
            if SYSTEM in spec.participants:
                out["fired"].add(commit(self.engine, spec.part(SYSTEM)).transition)
        return out


def test_system_blocks_coordinate_as_the_system_controller(plans: dict[str, CellPlan]) -> None:
    for label, plan in plans.items():
        fb = Instance(next(b for b in blocks_for(plan, [SYSTEM])).st_text())
        names = Names.of(fb)
        ref = SystemReference(plan)
        specs = ref.coordinator.specs
        machines = [c.name for c in plan.controllers if c.name != SYSTEM]
        rng = random.Random(label)
        fires = 0
        for scan in range(SCANS):
            reports = {}
            for gid, spec in specs.items():
                for m in spec.machines:
                    if rng.random() < 0.4:
                        fired = ref.coordinator.fired_seq[gid]
                        reports[(gid, m)] = fired if fired and rng.random() < 0.1 else next_seq(fired)
            down = {m for m in machines if rng.random() < 0.03}
            run = rng.random() < 0.9
            inputs: dict = {"Run": run, **{f"Down_{m}": m in down for m in machines}}
            for gid, spec in specs.items():
                for m in spec.machines:
                    inputs[f"{gid}_{m}_Report"] = (gid, m) in reports
                    inputs[f"{gid}_{m}_Seq"] = reports.get((gid, m), 0)
            fb.call(**inputs)
            out = ref.scan(reports, down, run)
            where = f"{label} system scan {scan}"
            assert {p for p, ident in names.place.items() if fb[ident]} == set(ref.engine.marking), where
            assert {t for t, ident in names.fired.items() if fb[ident]} == out["fired"], where
            assert {g for g in specs if fb[f"{g}_Fire"]} == set(out["fires"]), where
            assert all(fb[f"{g}_Seq"] == seq for g, seq in out["fires"].items()), where
            assert {g for g in specs if fb[f"{g}_Refire"]} == out["refires"], where
            for gid, spec in specs.items():
                for m in spec.machines:
                    assert fb[f"{gid}_{m}_Reported"] == (m in ref.coordinator.reports[gid]), where
            fires += len(out["fires"])
        assert fires, f"{label}: the coordinator fired nothing in {SCANS} scans"
