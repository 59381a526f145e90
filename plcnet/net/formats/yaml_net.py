"""Net files in YAML: the paper's Table 1 form, the full form, or both mixed.

Table 1 form::

    name: paper-table1
    transitions:
      1: "1,-6"
      2: "2,-1,7,-8"
    marking: [6, 8, 9]

Full form (named places, output arcs, gates, priorities, arbitration)::

    name: robot-local
    places:
      idle: {tokens: 1, label: waiting for a request}
      at_S32: {commands: [{machine: R, code: move, params: {target: S32}}]}
    transitions:
      go: {in: [idle], out: [at_S32], gates: [{signal: MC.vice_open, kind: internal-permissive}]}
      back: {in: [at_S32], out: [idle], priority: 1,
             gates: [{signal: R.done, kind: external-permissive}]}
    arbitration:
      - {transitions: [go, back], rule: priority}
"""

from __future__ import annotations

from typing import Any

import yaml

from plcnet.errors import InputError
from plcnet.net.formats.table1 import parse_connection
from plcnet.net.model import (
    Arbitration,
    Arc,
    Command,
    ConflictRule,
    Gate,
    GateKind,
    Net,
    Place,
    Semantics,
    Transition,
)
from plcnet.yamldoc import Node, parse

_TOP_KEYS = {"name", "label", "semantics", "places", "transitions", "marking", "arbitration"}
_PLACE_KEYS = {"tokens", "label", "commands"}
_TRANSITION_KEYS = {"in", "out", "gates", "priority", "label", "weights"}
_COMMAND_KEYS = {"machine", "code", "params"}


def load_yaml_net(text: str, file: str) -> Net:
    """Parse a YAML net; every mistake is an `InputError` at its line in `file`."""
    return net_from_node(parse(text, file))


def net_from_node(root: Node) -> Net:
    top = root.mapping(_TOP_KEYS)
    if "transitions" not in top:
        raise root.error("a net needs 'transitions'")
    name = top["name"].text() if "name" in top else "net"
    semantics = _enum(top["semantics"], Semantics) if "semantics" in top else Semantics.SAFE

    places: dict[str, Place] = {}
    declared = "places" in top
    if declared:
        for place_name, node in top["places"].items():
            places[place_name] = _place(place_name, node)

    transitions: list[Transition] = []
    for t_name, node in top["transitions"].items():
        transition = _transition(t_name, node)
        for arc in (*transition.inputs, *transition.outputs):
            if arc.place not in places:
                if declared:
                    raise node.error(f"transition {t_name!r}: unknown place {arc.place!r}")
                places[arc.place] = Place(arc.place)
        transitions.append(transition)

    if "marking" in top:
        marking_node = top["marking"]
        for item in marking_node.sequence():
            marked = item.text()
            if marked not in places:
                raise item.error(f"marking names unknown place {marked!r}")
            places[marked] = Place(marked, 1, places[marked].label, places[marked].commands)

    ordered = list(places.values()) if declared else sorted(places.values(), key=_numeric_first)
    rules = [_rule(node) for node in top["arbitration"].sequence()] if "arbitration" in top else []
    label = top["label"].text() if "label" in top else ""
    try:
        return Net.build(name, ordered, transitions, rules, semantics, label)
    except InputError as exc:
        raise exc.located(root.file, exc.where or root.where) from None


def _numeric_first(place: Place) -> tuple[int, int | str]:
    return (0, int(place.name)) if place.name.isdigit() else (1, place.name)


def _enum(node: Node, kind: type) -> Any:
    text = node.text()
    try:
        return kind(text)
    except ValueError:
        choices = ", ".join(member.value for member in kind)
        raise node.error(f"unknown {kind.__name__.lower()} {text!r} (one of {choices})") from None


def _place(name: str, node: Node) -> Place:
    if node.value() is None:
        return Place(name)
    if node.is_scalar:
        return Place(name, node.integer())
    fields = node.mapping(_PLACE_KEYS)
    commands = tuple(_command(c) for c in fields["commands"].sequence()) if "commands" in fields else ()
    return Place(
        name,
        fields["tokens"].integer() if "tokens" in fields else 0,
        fields["label"].text() if "label" in fields else "",
        commands,
    )


def _command(node: Node) -> Command:
    fields = node.mapping(_COMMAND_KEYS)
    for key in ("machine", "code"):
        if key not in fields:
            raise node.error(f"an output arc needs {key!r}")
    params = fields["params"].value() if "params" in fields else {}
    if not isinstance(params, dict):
        raise fields["params"].error("params must be a mapping")
    return Command.of(fields["machine"].text(), fields["code"].text(), params)


def _transition(name: str, node: Node) -> Transition:
    if node.is_scalar:
        try:
            inputs, outputs = parse_connection(node.text())
        except InputError as exc:
            raise node.error(f"transition {name!r}: {exc.message}") from None
        return Transition(name, tuple(map(Arc, inputs)), tuple(map(Arc, outputs)))
    fields = node.mapping(_TRANSITION_KEYS)
    weights = fields["weights"].value() if "weights" in fields else {}
    if not isinstance(weights, dict):
        raise fields["weights"].error("weights must map place names to integers")

    def arcs(key: str) -> tuple[Arc, ...]:
        if key not in fields:
            return ()
        return tuple(Arc(item.text(), int(weights.get(item.text(), 1))) for item in fields[key].sequence())

    gates = tuple(_gate(g) for g in fields["gates"].sequence()) if "gates" in fields else ()
    return Transition(
        name,
        arcs("in"),
        arcs("out"),
        gates,
        fields["priority"].integer() if "priority" in fields else 0,
        fields["label"].text() if "label" in fields else "",
    )


def _gate(node: Node) -> Gate:
    if node.is_scalar:
        return Gate(node.text())
    fields = node.mapping({"signal", "kind"})
    if "signal" not in fields:
        raise node.error("a gate needs 'signal'")
    kind = _enum(fields["kind"], GateKind) if "kind" in fields else GateKind.INTERNAL_PERMISSIVE
    return Gate(fields["signal"].text(), kind)


def _rule(node: Node) -> ConflictRule:
    fields = node.mapping({"transitions", "rule"})
    if "transitions" not in fields:
        raise node.error("an arbitration rule needs 'transitions'")
    names = tuple(item.text() for item in fields["transitions"].sequence())
    rule = _enum(fields["rule"], Arbitration) if "rule" in fields else Arbitration.ORDER
    return ConflictRule(names, rule)


def net_to_data(net: Net) -> dict[str, Any]:
    """The full form as plain data; `net_from_node` of its YAML gives back an equal net."""
    data: dict[str, Any] = {"name": net.name}
    if net.label:
        data["label"] = net.label
    if net.semantics is not Semantics.SAFE:
        data["semantics"] = net.semantics.value
    data["places"] = {p.name: _place_data(p) for p in net.places}
    data["transitions"] = {t.name: _transition_data(t) for t in net.transitions}
    if net.arbitration:
        data["arbitration"] = [
            {"transitions": list(r.transitions), "rule": r.rule.value} for r in net.arbitration
        ]
    return data


def _place_data(place: Place) -> dict[str, Any]:
    data: dict[str, Any] = {}
    if place.tokens:
        data["tokens"] = place.tokens
    if place.label:
        data["label"] = place.label
    if place.commands:
        data["commands"] = [
            {"machine": c.machine, "code": c.code, **({"params": dict(c.params)} if c.params else {})}
            for c in place.commands
        ]
    return data


def _transition_data(transition: Transition) -> dict[str, Any]:
    data: dict[str, Any] = {
        "in": list(transition.input_places),
        "out": list(transition.output_places),
    }
    weights = {a.place: a.weight for a in (*transition.inputs, *transition.outputs) if a.weight != 1}
    if weights:
        data["weights"] = weights
    if transition.gates:
        data["gates"] = [{"signal": g.signal, "kind": g.kind.value} for g in transition.gates]
    if transition.priority:
        data["priority"] = transition.priority
    if transition.label:
        data["label"] = transition.label
    return data


def dump_yaml_net(net: Net) -> str:
    return yaml.safe_dump(net_to_data(net), sort_keys=False, allow_unicode=True, width=100)
