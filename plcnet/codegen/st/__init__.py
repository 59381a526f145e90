"""Structured Text (IEC 61131-3) controllers of a cell, and a PLCopen XML project holding them.

`write_project(plan, out_dir, nodes)` writes one FUNCTION_BLOCK per controller of the plan
(`FB_<name>.st`: each machine's local net controller, and the system controller with the
coordinator) and one PLCopen TC6 XML v2.01 project (`<cell>.plcopen.xml`) with the same POUs.
The package sits beside `plcnet.runtime`: it reads plans (net, control), it never runs them.

What a block is and what stays the PLC's. The block is the scan of one controller's net with
its side of the global-transition protocols, exactly as `plcnet.control` decides them: the
marking, the arbitration order and rotation, reservation, sequence numbers, which part fires on
which decision. Everything on the bus stays the PLC program's: decoding frames into the inputs
(alive counter and CRC-8 checked), turning the output pulses into frames, heartbeats, device
silence and stall timers, retries, Resync, reset and the RUN/HOLD/FAULT state. The PLC calls the
block once per scan cycle with the input image of that scan.

Machine controller `FB_<M>`:
- VAR_INPUT `Run`: the node is in RUN (decisions are still acted on when it is not; the net does
  not scan and nothing new is announced). One BOOL `S_<signal>` per gate signal of the net
  (`R.done` is `S_R_done`: the PLC computes it as plcnet does, done only for the command it sent
  last; the block itself reads it as 0 from the moment it sends a new command).
- VAR_OUTPUT one pulse `C_<place>` per output arc to its own machine: TRUE in the scan a token
  entered the place; the PLC sends the Command frame (the comment names code and parameters).
- per global transition G it takes part in, by its role:
  - coordinated: inputs `G_Fire`/`G_FireSeq` and `G_Release`/`G_ReleaseSeq` (a decision frame
    for G with its sequence number, TRUE for the scan it is delivered to); outputs `G_Report`
    (pulse: send Report enabled with `G_Seq`), `G_Pending` and `G_Seq` (retained: reported and
    reserved until the Fire; a Resync asks the PLC to send the Reports of all pending ones again);
  - direct, initiator: input `G_Reply`/`G_ReplySeq`; outputs `G_Request` (pulse: send the Sync
    request with `G_Seq`), `G_Pending`, `G_Seq` (the PLC repeats the request while pending, at
    the retry period);
  - direct, responder: input `G_Request`/`G_RequestSeq`; outputs `G_Reply` (pulse) and
    `G_ReplySeq`;
  at most one decision frame per G and scan (the PLC keeps a second for the next scan).
- `T_<transition>` pulses say what fired in the scan, `Firings` counts firings, `Fault` says a
  reserved part lost its places (a broken reservation: the PLC faults the node).

System controller `FB_system`: inputs `Run` (no hold, no fault), `Down_<M>` per machine
(silent or faulted, from the PLC's heartbeat watch) and per coordinated G and machine
participant M `G_M_Report`/`G_M_Seq` (M's Report enabled for G); outputs `G_Fire` (pulse: send
Fire with `G_Seq`), `G_Refire` (a participant reported the round just fired: send that Fire
again), `G_Seq` retained, `T_<part>` pulses, `Firings`, `GlobalFirings` and `Fault`.

Names: every identifier is an IEC identifier mapped from the net's name (`plcnet.codegen.st.names`),
with the net's own name in the comment beside its declaration. The retained state (the marking,
the rounds, the reservations, the rotations' turns) is in RETAIN blocks.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from datetime import UTC, datetime
from pathlib import Path

from plcnet.codegen.st.machine import machine_block
from plcnet.codegen.st.names import Namer
from plcnet.codegen.st.plcopen import project_xml
from plcnet.codegen.st.pou import FunctionBlock
from plcnet.codegen.st.system import system_block
from plcnet.control.plan import SYSTEM, CellPlan
from plcnet.errors import InputError

__all__ = ["blocks_for", "project_file_name", "write_project"]


def blocks_for(plan: CellPlan, nodes: Sequence[str] | None = None) -> list[FunctionBlock]:
    """The function blocks of the named controllers (all of them for None), in plan order."""
    names = plan.names
    wanted = list(names) if nodes is None else list(dict.fromkeys(nodes))
    unknown = [n for n in wanted if n not in names]
    if unknown:
        raise InputError(f"unknown controller {unknown[0]!r} (the cell's controllers: {', '.join(names)})",
                         file=plan.cell.file or None)
    namer = Namer()
    fb_names = {c.name: namer.name(c.name, "FB") for c in plan.controllers}
    out = []
    for controller in plan.controllers:
        if controller.name not in wanted:
            continue
        build = system_block if controller.name == SYSTEM else machine_block
        out.append(build(plan, controller, fb_names[controller.name]))
    return out


def project_file_name(plan: CellPlan) -> str:
    return Namer().name(plan.cell.name or "cell") + ".plcopen.xml"


def _created() -> str:
    """Now, or SOURCE_DATE_EPOCH for a reproducible build."""
    epoch = os.environ.get("SOURCE_DATE_EPOCH")
    moment = datetime.fromtimestamp(int(epoch), UTC) if epoch else datetime.now(UTC)
    return moment.replace(microsecond=0, tzinfo=None).isoformat()


def write_project(plan: CellPlan, out_dir: str | Path, nodes: Sequence[str] | None = None) -> list[Path]:
    """Write `FB_<name>.st` per controller and the PLCopen XML project; return the paths written."""
    import plcnet

    blocks = blocks_for(plan, nodes)
    out = Path(out_dir)
    xml = project_xml(
        plan.cell.name or "cell", blocks, version=plcnet.__version__, created=_created(),
        description=f"plcnet controllers of cell {plan.cell.name!r}"
                    + (f" ({plan.cell.file})" if plan.cell.file else ""),
    )
    written: list[Path] = []
    try:
        out.mkdir(parents=True, exist_ok=True)
        for block in blocks:
            path = out / f"{block.name}.st"
            path.write_text(block.st_text(), encoding="utf-8")
            written.append(path)
        path = out / project_file_name(plan)
        path.write_bytes(xml)
        written.append(path)
    except OSError as exc:
        raise InputError(f"cannot write {exc.filename or out}: {exc.strerror or exc}") from None
    return written
