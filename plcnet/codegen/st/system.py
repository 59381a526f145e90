"""The function block of the system controller: the conceptual net and the coordinator.

What one call does, as `plcnet.control.system.SystemController.scan` does it: take the
Reports delivered for this scan (in any state: a report for the next round is kept, one for the
round just fired asks for that Fire again); stop there unless `Run`; find the ready global
transitions (every machine participant reported, none of them down, the system's own part
fireable); choose a maximal set that do not conflict, first those with a system part in the
conceptual net's rank order, then the others in the plan's order; fire each chosen one (a Fire
pulse with the next sequence number, its reports and the reports it made stale dropped, the
system's own part fired). The conceptual net fires nothing on its own.
"""

from __future__ import annotations

from plcnet.codegen.st.machine import next_seq
from plcnet.codegen.st.names import Namer
from plcnet.codegen.st.netcode import INDENT, NetCode
from plcnet.codegen.st.pou import FunctionBlock, Section, Var, VarBlock
from plcnet.control.plan import SYSTEM, CellPlan, ControllerPlan
from plcnet.control.protocol import CoordinatorSide


def system_block(plan: CellPlan, controller: ControllerPlan, fb_name: str) -> FunctionBlock:
    net = controller.net
    namer = Namer((fb_name,))
    run = namer.name("Run")
    code = NetCode(net, namer)
    coordinator = CoordinatorSide(plan.globals, {c.name: c.net for c in plan.controllers})
    specs = coordinator.specs  # coordinated ones only, in the plan's order
    machines = [c.name for c in plan.controllers if c.name != SYSTEM]
    ids = {gid: namer.name(gid) for gid in specs}
    down = {m: namer.name(m, "Down") for m in machines}

    def v(gid: str, what: str) -> str:
        return namer.name(f"{ids[gid]}_{what}")

    def rep(gid: str, machine: str, what: str) -> str:
        return namer.name(f"{ids[gid]}_{machine}_{what}")

    system_parts = {s.part(SYSTEM): gid for gid, s in specs.items() if SYSTEM in s.participants}
    inputs = [Var(run, "BOOL", None, "the controller is in RUN (no hold, no fault): only then does it fire")]
    inputs += [Var(down[m], "BOOL", None, f"{m} is silent or faulted: nothing involving it fires")
               for m in machines]
    inputs += code.gate_inputs()
    reported: list[Var] = []
    pulses: list[Var] = []
    rounds: list[Var] = []
    for gid, s in specs.items():
        for m in s.machines:
            inputs += [Var(rep(gid, m, "Report"), "BOOL", None, f"{gid}: {m} reported its part enabled"),
                       Var(rep(gid, m, "Seq"), "USINT", None, f"{gid}: the sequence number {m} reported")]
            reported.append(Var(rep(gid, m, "Reported"), "BOOL", "FALSE",
                                f"{gid}: {m}'s report for the next firing is in"))
        pulses += [Var(v(gid, "Fire"), "BOOL", None, f"{gid}: send a Fire (Seq)"),
                   Var(v(gid, "Refire"), "BOOL", None, f"{gid}: a participant missed Fire Seq: again")]
        rounds.append(Var(v(gid, "Seq"), "USINT", "0", f"{gid}: sequence number of its last firing"))
    fired = code.fired_outputs(tuple(system_parts))
    global_firings = namer.name("GlobalFirings")
    rot_kept, rot_temp = code.rotation_vars()
    ready = {gid: namer.name(f"{ids[gid]}_Ready") for gid in specs}
    chosen = {gid: namer.name(f"{ids[gid]}_Chosen") for gid in specs}

    body = ["(* pulses last one scan *)"]
    body += [f"{x.name} := FALSE;" for x in (*pulses, *fired)]
    body.append(f"{code.fault} := FALSE;")
    body.append("(* reports, taken in every state *)")
    for gid, s in specs.items():
        for m in s.machines:
            body += [f"IF {rep(gid, m, 'Report')} THEN",
                     f"{INDENT}IF {rep(gid, m, 'Seq')} = {next_seq(v(gid, 'Seq'))} THEN",
                     f"{INDENT * 2}{rep(gid, m, 'Reported')} := TRUE;",
                     f"{INDENT}ELSIF {rep(gid, m, 'Seq')} = {v(gid, 'Seq')} THEN (* it missed our Fire *)",
                     f"{INDENT * 2}{v(gid, 'Refire')} := TRUE;",
                     f"{INDENT}END_IF;", "END_IF;"]
    body += [f"IF NOT {run} THEN", f"{INDENT}RETURN;", "END_IF;"]
    body.append("(* ready: every machine participant reported, none down, the system part fireable *)")
    for gid, s in specs.items():
        terms = []
        if s.machines:
            terms.append("NOT (" + " OR ".join(down[m] for m in s.machines) + ")")
        if SYSTEM in s.participants:
            terms.append(f"({code.fireable(net.transition(s.part(SYSTEM)))})")
        terms += [rep(gid, m, "Reported") for m in s.machines]
        body.append(f"{ready[gid]} := {' AND '.join(terms) or 'TRUE'};")
        body.append(f"{chosen[gid]} := FALSE;")

    def choose(gid: str) -> list[str]:
        others = [o for o in specs if o != gid and coordinator.conflict(gid, o)]
        cond = ready[gid] + "".join(f" AND NOT {chosen[o]}" for o in others)
        s = specs[gid]
        lines = [f"(* {gid}{': ' + s.label if s.label else ''} *)", f"IF {cond} THEN",
                 f"{INDENT}{chosen[gid]} := TRUE;",
                 f"{INDENT}{v(gid, 'Seq')} := {next_seq(v(gid, 'Seq'))};",
                 f"{INDENT}{v(gid, 'Fire')} := TRUE;",
                 f"{INDENT}{global_firings} := {global_firings} + 1;"]
        lines += [f"{INDENT}{rep(gid, m, 'Reported')} := FALSE;" for m in s.machines]
        for p in s.participants:
            for o in sorted(coordinator.conflicts.get(p, {}).get(gid, ()), key=list(specs).index):
                if p in specs[o].machines:
                    lines.append(f"{INDENT}{rep(o, p, 'Reported')} := FALSE; (* made stale at {p} *)")
        if SYSTEM in s.participants:
            lines += [INDENT + x for x in code.commit(s.part(SYSTEM))]
        return [*lines, "END_IF;"]

    body.append("(* choose and fire: system parts in rank order, then the others *)")
    for unit in code.units:
        if unit.rotation is None:
            gid = system_parts.get(unit.transitions[0])
            if gid is not None:
                body += choose(gid)
            continue
        r = unit.rotation
        n = len(r.members)
        body += [f"{r.snap} := {r.last};", f"FOR {code.step} := 0 TO {n - 1} DO",
                 f"{INDENT}CASE ({r.snap} + 1 + {code.step}) MOD {n} OF"]
        for k, name in enumerate(r.members):
            body.append(f"{INDENT * 2}{k}:")
            gid = system_parts.get(name)
            lines = choose(gid) if gid is not None else [f"; (* {name!r} fires only as a global part *)"]
            body += [INDENT * 3 + x for x in lines]
        body += [f"{INDENT}END_CASE;", "END_FOR;"]
    for gid, s in specs.items():
        if SYSTEM not in s.participants:
            body += choose(gid)

    temps = [*(Var(ready[g], "BOOL", None, f"{g} is ready") for g in specs),
             *(Var(chosen[g], "BOOL", None, f"{g} fires in this scan") for g in specs),
             *(x for x in rot_temp if not x.name.endswith(("_Next", "_Turned")))]
    doc = (f"System controller (node {controller.node_id}, scan {controller.cycle_s * 1000:g} ms): "
           f"conceptual net {net.name!r} and the coordinator of {len(specs)} global transitions.")
    blocks = (
        VarBlock(Section.INPUT, tuple(inputs), doc="node health, gates and the participants' Reports"),
        VarBlock(Section.OUTPUT, (*pulses,
                                  Var(code.fault, "BOOL", None, "a system part lost its places: hold"),
                                  Var(code.firings, "UDINT", "0", "firings of the conceptual net so far"),
                                  Var(global_firings, "UDINT", "0", "global transitions fired so far")),
                 doc="frames to send, each TRUE for one scan"),
        VarBlock(Section.OUTPUT, tuple(rounds), retain=True, doc="rounds fired: the Fire's sequence number"),
        VarBlock(Section.OUTPUT, fired, doc="system parts fired in this scan"),
        VarBlock(Section.LOCAL, (*code.marking_vars(), *reported, *rot_kept), retain=True,
                 doc="the marking and the reports taken: the retained state"),
        VarBlock(Section.TEMP, tuple(temps)),
    )
    return FunctionBlock(fb_name, doc, blocks, tuple(body))
