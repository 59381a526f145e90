"""Retained state (IEC 61131-3 RETAIN): what a controller must remember to survive a restart.

A controller's retained state is plain JSON data: its marking and arbitration, its protocol
memory (rounds fired, reports out, Fires acted on, sequence numbers, counts), the command in
flight and its sequence number. The same document serves three readers: the state file a
restarted process continues from (`plcnet.runtime.statefile`), the snapshot a recording holds
where a controller starts from one, and the replay that re-executes such a recording.

Gate values are deliberately not retained: they are inputs, read again from the bus after a
restart; a controller acting on gates it remembered would act on stale inputs.

The document names the design it belongs to (`design_digest`: a hash of every net and the
coordinator table), so a state file of another design, or of another controller, is refused with
one line instead of being applied to nets it does not fit.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Callable, Mapping
from typing import Any, Protocol

from plcnet.control.plan import CellPlan
from plcnet.errors import InputError
from plcnet.net.formats.yaml_net import net_to_data

FORMAT = 1


class RetainSink(Protocol):
    """Where a controller's retained state goes each time it changes (a state file, a test).

    `write(state, then)` makes `state` (None: unchanged) durable, then calls `then` (the scan's
    output image going out), in the order of the calls; it may do both later on a thread of its
    own, so a scan never waits on a disk. `flush` waits until everything written so far is done;
    `problem` says why the last write failed, if it did.
    """

    problem: str | None

    def write(self, state: Mapping[str, Any] | None, then: Callable[[], None] | None = None) -> None: ...

    def flush(self) -> None: ...


def design_digest(plan: CellPlan) -> str:
    """A short hash of what the controllers run: every net, node and global transition."""
    data = {
        "controllers": [
            {"name": c.name, "node": c.node_id, "cycle_s": c.cycle_s, "net": net_to_data(c.net)}
            for c in plan.controllers
        ],
        "globals": [
            {"gid": g.gid, "number": g.number, "participants": list(g.participants),
             "parts": [list(p) for p in g.parts], "via": g.via.value}
            for g in plan.globals
        ],
    }
    text = json.dumps(data, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def envelope(plan: CellPlan, digest: str, controller: str, state: Mapping[str, Any]) -> dict[str, Any]:
    """The document a state file and a recording's snapshot hold."""
    return {"format": FORMAT, "cell": plan.cell.name, "design": digest, "controller": controller,
            "state": dict(state)}


def retained_attachment(controller: str) -> str:
    """The attachment name of the state a recorded controller started from."""
    return f"retained/{controller}.json"


def opened(document: Any, digest: str, controller: str, where: str) -> dict[str, Any]:
    """The state inside `document`, after checking it belongs to this design and controller.

    `where` names the file (or recording) for the one-line error a mismatch gives.
    """
    if not isinstance(document, dict) or not isinstance(document.get("state"), dict):
        raise InputError("not a plcnet retained state (no 'state' object)", where)
    if document.get("format") != FORMAT:
        raise InputError(f"retained state format {document.get('format')!r}, this plcnet reads {FORMAT}",
                         where)
    if document.get("controller") != controller:
        raise InputError(f"retained state of controller {document.get('controller')!r}, not {controller!r}",
                         where)
    if document.get("design") != digest:
        raise InputError(
            f"retained state of another design ({document.get('design')}, this cell's is {digest}): "
            "the nets changed since it was written; remove it to start cold (then `plcnet home`)",
            where,
        )
    return document["state"]
