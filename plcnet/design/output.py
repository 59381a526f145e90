"""A design as files and as plain data: every level a net file that `plcnet check`, `fire` and
`graph` read, plus the coordinator table, and the summary `plcnet design --json` prints.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml

from plcnet.design.coordinator import coordinator_table
from plcnet.design.refine import Design
from plcnet.errors import InputError
from plcnet.net.formats import save_net
from plcnet.net.model import Arc, ConflictRule, Net, Place, Transition

COORDINATOR_FILE = "coordinator.yaml"


def write_design(design: Design, directory: str | Path) -> list[Path]:
    """task.yaml, conceptual.yaml, detailed.yaml, local/<NAME>.yaml and coordinator.yaml."""
    root = Path(directory)
    written: list[Path] = []
    try:
        (root / "local").mkdir(parents=True, exist_ok=True)
        for name, net in (("task", design.task), ("conceptual", design.conceptual),
                          ("detailed", design.detailed)):
            written.append(root / f"{name}.yaml")
            save_net(net, written[-1])
        for who, net in design.local.items():
            written.append(root / "local" / f"{who}.yaml")
            save_net(net, written[-1])
        written.append(root / COORDINATOR_FILE)
        table = {"cell": design.cell.name, "global_transitions": coordinator_table(design.globals)}
        written[-1].write_text(yaml.safe_dump(table, sort_keys=False, width=100), encoding="utf-8")
    except OSError as exc:
        raise InputError(f"cannot write the design: {exc.strerror or exc}", str(root)) from None
    return written


def design_summary(design: Design) -> dict[str, Any]:
    """What `plcnet design --json` prints: the G-table by participants, `via`, and net sizes."""
    return {
        "cell": design.cell.name,
        "global_transitions": {g.gid: list(g.participants) for g in design.globals},
        "via": {g.gid: g.via for g in design.globals},
        "labels": {g.gid: g.label for g in design.globals},
        "parts": {g.gid: dict(g.parts) for g in design.globals},
        "nets": {
            name: {"places": len(net.places), "transitions": len(net.transitions)}
            for name, net in (("task", design.task), ("conceptual", design.conceptual),
                              ("detailed", design.detailed),
                              *((f"local/{who}", net) for who, net in design.local.items()))
        },
        "steps": [
            {"step": s.number, "substituted": [[x.place, x.library] for x in s.substitutions],
             "states": s.check.report.states, "safe": s.check.report.safe, "live": s.check.report.live}
            for s in design.steps
        ],
    }


def level_picture(design: Design, level: str) -> tuple[Net, dict[str, str]]:
    """The net to draw for a level and its global transitions' tags. The local level is drawn as
    one picture: every controller's net side by side, names prefixed with the controller."""
    if level == "conceptual":
        return design.conceptual, design.tags("conceptual")
    if level == "detailed":
        return design.detailed, design.tags("detailed")
    places: list[Place] = []
    transitions: list[Transition] = []
    rules: list[ConflictRule] = []
    tags: dict[str, str] = {}
    for who, net in design.local.items():
        def named(name: str, who: str = who) -> str:
            return f"{who}/{name}"

        places += [Place(named(p.name), p.tokens, p.label, p.commands) for p in net.places]
        transitions += [
            Transition(named(t.name), tuple(Arc(named(a.place)) for a in t.inputs),
                       tuple(Arc(named(a.place)) for a in t.outputs), t.gates, t.priority, t.label)
            for t in net.transitions
        ]
        rules += [ConflictRule(tuple(named(n) for n in r.transitions), r.rule) for r in net.arbitration]
        tags.update({named(name): gid for name, gid in design.tags("local", who).items()})
    net = Net.build(f"{design.cell.name}-local", places, transitions, rules,
                    label=f"{design.cell.name}: local nets (system controller and machines)")
    return net, tags
