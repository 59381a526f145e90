"""The function block of a machine controller: its local net and its side of the protocols.

What one call does, in the order `plcnet.control.machine.MachineController.scan` does it:
clear last scan's pulses; act on the decisions delivered for this scan (coordinated Fires, then
Releases, then the peers' direct Requests and Replies, each in the plan's order of global
transitions); stop there unless `Run`; the local scan; fire the direct parts a peer asked for
that are fireable now (in global-id text order); announce every part that became fireable
(a Report to the coordinator, or a Request to the peer) and reserve its places.
"""

from __future__ import annotations

from plcnet.codegen.st.names import Namer
from plcnet.codegen.st.netcode import INDENT, NetCode
from plcnet.codegen.st.pou import FunctionBlock, Section, Var, VarBlock
from plcnet.control.plan import CellPlan, ControllerPlan, GlobalSpec, Via
from plcnet.control.protocol import conflicting_parts


def role(spec: GlobalSpec, name: str) -> str:
    """"participant", "initiator" or "responder" (as `ParticipantSide.role` says)."""
    if spec.via is Via.COORDINATOR:
        return "participant"
    return "initiator" if spec.machines[0] == name else "responder"


def next_seq(var: str) -> str:
    """The ST of `plcnet.control.protocol.next_seq`: 1..255, wrapping to 1."""
    return f"{var} MOD 255 + 1"


def machine_block(plan: CellPlan, controller: ControllerPlan, fb_name: str) -> FunctionBlock:
    name, net = controller.name, controller.net
    namer = Namer((fb_name,))
    run = namer.name("Run")
    code = NetCode(net, namer, own_done=f"{name}.done")
    specs = plan.globals_of(name)
    parts = {s.gid: s.part(name) for s in specs}
    conflicts = conflicting_parts(net, parts)
    ids = {s.gid: namer.name(s.gid) for s in specs}
    roles = {s.gid: role(s, name) for s in specs}

    def v(gid: str, what: str) -> str:
        return namer.name(f"{ids[gid]}_{what}")

    inputs = [Var(run, "BOOL", None, "the controller is in RUN: only then does the net scan")]
    inputs += code.gate_inputs()
    decisions: list[Var] = []
    pulses: list[Var] = []
    state_out: list[Var] = []
    kept: list[Var] = []
    for s in specs:
        gid, r, part = s.gid, roles[s.gid], parts[s.gid]
        about = f"{gid} ({r}, part {part!r})"
        kept.append(Var(v(gid, "Fired"), "USINT", "0", f"{about}: sequence number of its last firing here"))
        if r == "participant":
            decisions += [Var(v(gid, "Fire"), "BOOL", None, f"{about}: a Fire arrived"),
                          Var(v(gid, "FireSeq"), "USINT", None, f"{about}: its sequence number"),
                          Var(v(gid, "Release"), "BOOL", None, f"{about}: a Release arrived"),
                          Var(v(gid, "ReleaseSeq"), "USINT", None, f"{about}: its sequence number")]
            pulses.append(Var(v(gid, "Report"), "BOOL", None, f"{about}: send a Report (enabled, Seq)"))
        elif r == "initiator":
            decisions += [Var(v(gid, "Reply"), "BOOL", None, f"{about}: the peer's Reply arrived"),
                          Var(v(gid, "ReplySeq"), "USINT", None, f"{about}: its sequence number")]
            pulses.append(Var(v(gid, "Request"), "BOOL", None, f"{about}: send a Request (Seq) to the peer"))
        else:
            decisions += [Var(v(gid, "Request"), "BOOL", None, f"{about}: the peer's Request arrived"),
                          Var(v(gid, "RequestSeq"), "USINT", None, f"{about}: its sequence number")]
            pulses += [Var(v(gid, "Reply"), "BOOL", None, f"{about}: send a Reply (ReplySeq) to the peer"),
                       Var(v(gid, "ReplySeq"), "USINT", None, f"{about}: the Reply's sequence number")]
            kept.append(Var(v(gid, "Asked"), "USINT", "0", f"{about}: the peer's open Request, 0 for none"))
        if r != "responder":
            state_out += [Var(v(gid, "Pending"), "BOOL", "FALSE",
                              f"{about}: reported or requested, places reserved until the answer"),
                          Var(v(gid, "Seq"), "USINT", "0", f"{about}: the sequence number reported")]
    inputs += decisions
    commands = code.command_outputs(name)
    fired = code.fired_outputs(tuple(t.name for t in net.transitions))
    rot_kept, rot_temp = code.rotation_vars()
    responders = sorted(g for g in parts if roles[g] == "responder")
    ready = {g: namer.name(f"{ids[g]}_Ready") for g in responders}

    body: list[str] = ["(* pulses last one scan *)"]
    body += [f"{x.name} := FALSE;" for x in (*commands, *pulses, *fired) if x.type == "BOOL"]
    body += [f"{code.cmd_sent} := FALSE;", f"{code.fault} := FALSE;"]

    def fired_here(gid: str) -> list[str]:
        lines = [f"{v(gid, 'Fired')} := {next_seq(v(gid, 'Fired'))};"]
        if roles[gid] != "responder":
            lines.append(f"{v(gid, 'Pending')} := FALSE;")
        lines += [f"{v(o, 'Pending')} := FALSE; (* {o} shares input places with {gid} *)"
                  for o in parts if o in conflicts[gid] and roles[o] != "responder"]
        return lines

    def on_decision(gid: str, flag: str, seq: str) -> list[str]:
        lines = [f"IF {v(gid, flag)} AND {v(gid, 'Pending')} AND {v(gid, seq)} = {v(gid, 'Seq')} THEN"]
        lines += [INDENT + s for s in fired_here(gid) + code.commit(parts[gid])]
        return [*lines, "END_IF;"]

    body.append("(* decisions first: they concern places reserved in earlier scans *)")
    for gid in parts:
        if roles[gid] == "participant":
            body += on_decision(gid, "Fire", "FireSeq")
    for gid in parts:
        if roles[gid] == "participant":
            body += [f"IF {v(gid, 'Release')} AND {v(gid, 'Pending')} AND "
                     f"{v(gid, 'ReleaseSeq')} = {v(gid, 'Seq')} THEN",
                     f"{INDENT}{v(gid, 'Pending')} := FALSE;", "END_IF;"]
    for gid in parts:
        if roles[gid] == "initiator":
            body += on_decision(gid, "Reply", "ReplySeq")
        elif roles[gid] == "responder":
            body += [f"IF {v(gid, 'Request')} THEN",
                     f"{INDENT}IF {v(gid, 'RequestSeq')} = {v(gid, 'Fired')} THEN (* our Reply was lost *)",
                     f"{INDENT * 2}{v(gid, 'Reply')} := TRUE;",
                     f"{INDENT * 2}{v(gid, 'ReplySeq')} := {v(gid, 'RequestSeq')};",
                     f"{INDENT}ELSIF {v(gid, 'RequestSeq')} = {next_seq(v(gid, 'Fired'))} THEN",
                     f"{INDENT * 2}{v(gid, 'Asked')} := {v(gid, 'RequestSeq')};",
                     f"{INDENT}END_IF;", "END_IF;"]
    body += [f"IF NOT {run} THEN", f"{INDENT}RETURN;", "END_IF;"]
    reserved = [(v(g, "Pending"), parts[g]) for g in parts if roles[g] != "responder"]
    body += code.scan(set(parts.values()), reserved)

    if responders:
        body.append("(* direct parts a peer asked for, fireable now *)")
        body += code.refresh_done()
        for gid in responders:
            t = net.transition(parts[gid])
            body.append(f"{ready[gid]} := {v(gid, 'Asked')} <> 0 AND "
                        f"{v(gid, 'Asked')} = {next_seq(v(gid, 'Fired'))} AND {code.fireable(t)};")
        for gid in responders:
            body += [f"IF {ready[gid]} THEN",
                     f"{INDENT}{v(gid, 'ReplySeq')} := {v(gid, 'Asked')};",
                     f"{INDENT}{v(gid, 'Asked')} := 0;"]
            body += [INDENT + s for s in fired_here(gid) + code.commit(parts[gid])]
            body += [f"{INDENT}{v(gid, 'Reply')} := TRUE;", "END_IF;"]

    announced = [g for g in parts if roles[g] != "responder"]
    if announced:
        body.append("(* announce the parts that became fireable, and reserve their places *)")
        body += code.refresh_done()
        for gid in announced:
            t = net.transition(parts[gid])
            pulse = "Report" if roles[gid] == "participant" else "Request"
            body += [f"IF NOT {v(gid, 'Pending')} AND {code.fireable(t)} THEN",
                     f"{INDENT}{v(gid, 'Seq')} := {next_seq(v(gid, 'Fired'))};",
                     f"{INDENT}{v(gid, 'Pending')} := TRUE;",
                     f"{INDENT}{v(gid, pulse)} := TRUE;", "END_IF;"]

    local = [Var(code.cmd_sent, "BOOL", "FALSE", "a command went out in this scan")]
    if code.done_var:
        local.append(Var(code.done_var, "BOOL", "FALSE", f"gate {name}.done as the scan sees it now"))
    temps = [*code.used_temps(), *rot_temp,
             *(Var(ready[g], "BOOL", None, f"{g}: asked for and fireable") for g in responders)]
    doc = (f"Machine controller {name} (node {controller.node_id}, scan {controller.cycle_s * 1000:g} ms), "
           f"local net {net.name!r}.")
    blocks = (
        VarBlock(Section.INPUT, tuple(inputs), doc="gates from the input image, decisions from the bus"),
        VarBlock(Section.OUTPUT, (*commands, *pulses,
                                  Var(code.fault, "BOOL", None, "a reserved part lost its places: fault it"),
                                  Var(code.firings, "UDINT", "0", "firings so far")),
                 doc="commands (output arcs) and frames to send, each TRUE for one scan"),
        VarBlock(Section.OUTPUT, tuple(state_out), retain=True, doc="reports and requests not answered yet"),
        VarBlock(Section.OUTPUT, fired, doc="transitions fired in this scan"),
        VarBlock(Section.LOCAL, (*code.marking_vars(), *kept, *rot_kept), retain=True,
                 doc="the marking and the protocol's rounds: the retained state"),
        VarBlock(Section.LOCAL, tuple(local)),
        VarBlock(Section.TEMP, tuple(temps)),
    )
    return FunctionBlock(fb_name, doc, blocks, tuple(body))
