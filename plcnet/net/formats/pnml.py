"""PNML (ISO/IEC 15909-2) place/transition nets, so other Petri net tools can check our nets.

Import reads any P/T net: places, transitions, arcs (inscription = weight, missing = 1), initial
markings, `<name>` texts, nested pages flattened and reference places/transitions resolved.
Element ids become the model names (ids are unique in a PNML document) and `<name>` texts the
labels. Namespaced and un-namespaced documents are read alike; `<graphics>` and other tools'
`<toolspecific>` blocks are ignored. A file holding several `<net>`s is refused rather than read
in part: import must not silently drop structure. Parallel arcs between the same two nodes add
their weights, as multiset arcs do in P/T nets. Whitespace-only `<text>` counts as absent.

Export writes a standard P/T net and keeps what PNML cannot say (gates, output arcs, priorities,
arbitration, labels, names that are no XML ids, the semantics) in `<toolspecific tool="plcnet"
version="1">` blocks, so that export then import gives back an equal `Net`. A net without the
plcnet block on its `<net>` element came from another tool and is `Semantics.PT`. The blocks::

    <net ...><toolspecific tool="plcnet" version="1">
      <attributes name="paper" label="..." semantics="safe"/>
      <arbitration rule="priority"><member transition="2"/><member transition="3"/></arbitration>
    </toolspecific>
    <place id="p1"><toolspecific tool="plcnet" version="1">
      <attributes name="1" label="carrying in"/>
      <command machine="CV1" code="carry_in"><param name="speed" value="0.5"/></command>
    </toolspecific></place>      (param values are JSON)
    <transition id="t2"><toolspecific tool="plcnet" version="1">
      <attributes name="2" priority="1"/><gate signal="MC.busy" kind="internal-inhibitive"/>
    </toolspecific></transition>

Ids are the model names when those are valid XML ids, else derived ones (`p1` for place "1").
Nodes get `<graphics><position>` from our layered layout so that editors show a readable net.

The XML is parsed by expat with DTDs refused outright, so no entity can be declared or expanded.
"""

from __future__ import annotations

import json
import re
import xml.etree.ElementTree as ET
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from typing import Any
from xml.parsers import expat

from plcnet.errors import InputError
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
from plcnet.net.render.layout import Extent, layered_layout

PNML_NAMESPACE = "http://www.pnml.org/version-2009/grammar/pnml"
PTNET_TYPE = "http://www.pnml.org/version-2009/grammar/ptnet"
TOOL = "plcnet"
TOOL_VERSION = "1"

_NATURAL = re.compile(r"^\+?[0-9]+$")
_NCNAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_.-]*$")
_XML_FORBIDDEN = re.compile("[\x00-\x08\x0b\x0c\x0e-\x1f\ud800-\udfff\ufffe\uffff]")
_COLORED_ELEMENTS = {"hlinitialMarking", "hlinscription", "declaration", "type"}


# ---------------------------------------------------------------------------------------------
# Parsing with line numbers


class _Document:
    """An element tree plus the line each element starts on, for error messages."""

    def __init__(self, root: ET.Element, lines: dict[ET.Element, int], file: str) -> None:
        self.root = root
        self.lines = lines
        self.file = file

    def error(self, element: ET.Element | None, message: str) -> InputError:
        line = self.lines.get(element) if element is not None else None
        return InputError(message, self.file, str(line) if line else None)


class _Refused(Exception):
    """Raised from inside expat callbacks to stop at a DTD or entity declaration."""


def _local(name: str) -> str:
    return name.rpartition("}")[2]


def _parse(text: str, file: str) -> _Document:
    """Parse with expat, recording each element's line; DTDs and entities are refused."""
    builder = ET.TreeBuilder()
    lines: dict[ET.Element, int] = {}
    parser = expat.ParserCreate(namespace_separator="}")
    parser.SetParamEntityParsing(expat.XML_PARAM_ENTITY_PARSING_NEVER)

    def start(name: str, attrs: dict[str, str]) -> None:
        element = builder.start(_local(name), {_local(k): v for k, v in attrs.items()})
        lines[element] = parser.CurrentLineNumber

    def refuse(*_: Any) -> None:
        raise _Refused(parser.CurrentLineNumber)

    parser.StartElementHandler = start
    parser.EndElementHandler = lambda name: builder.end(_local(name))
    parser.CharacterDataHandler = builder.data
    parser.StartDoctypeDeclHandler = refuse
    parser.EntityDeclHandler = refuse
    parser.ExternalEntityRefHandler = refuse
    try:
        parser.Parse(text.removeprefix("\ufeff"), True)
    except _Refused as exc:
        raise InputError(
            "DTDs and entity declarations are not accepted in PNML", file, str(exc.args[0])
        ) from None
    except expat.ExpatError as exc:
        raise InputError(
            f"not well-formed XML: {expat.ErrorString(exc.code)}", file, f"{exc.lineno}:{exc.offset + 1}"
        ) from None
    return _Document(builder.close(), lines, file)


# ---------------------------------------------------------------------------------------------
# Import


@dataclass
class _Node:
    """A place or transition being read: its element, final name and collected parts."""

    kind: str  # "place" or "transition"
    element: ET.Element
    name: str
    label: str = ""
    inputs: dict[str, int] = field(default_factory=dict)  # place name -> weight (transitions)
    outputs: dict[str, int] = field(default_factory=dict)


def load_pnml(text: str, file: str) -> Net:
    """Read the one P/T net of a PNML document; every problem is an `InputError` at its line."""
    doc = _parse(text, file)
    if doc.root.tag != "pnml":
        raise doc.error(doc.root, f"not a PNML document: the root element is <{doc.root.tag}>")
    nets = [child for child in doc.root if child.tag == "net"]
    if not nets:
        raise doc.error(doc.root, "no <net> in the PNML document")
    if len(nets) > 1:
        raise doc.error(
            nets[1], f"{len(nets)} nets in one PNML file; plcnet reads one net per file"
        )
    return _read_net(doc, nets[0])


def _arc_kind(arc: ET.Element) -> str | None:
    """An arc's kind as tools write it: a `type` attribute, or a `<type value="..."/>` child."""
    if arc.get("type") is not None:
        return arc.get("type")
    for child in arc:
        if child.tag == "type":
            return child.get("value") or (child.findtext("text") or child.text or "").strip() or "typed"
    return None


def _read_net(doc: _Document, net_el: ET.Element) -> Net:
    net_type = net_el.get("type", "")
    if not _is_pt_type(net_type):
        raise doc.error(
            net_el,
            f"net type {net_type!r} is not a P/T net; plcnet imports place/transition nets only "
            "(colored and high-level nets are refused)",
        )
    ours = _our_block(doc, net_el)
    objects = list(_objects(doc, net_el))
    for element in objects:
        kind = _arc_kind(element) if element.tag == "arc" else None
        if kind is not None and kind.strip().lower() not in ("", "normal"):
            raise doc.error(element, f"arc {element.get('id', '?')!r} is of type {kind!r}: plcnet imports "
                                     "ordinary P/T arcs only (an inhibitor, reset or read arc changes "
                                     "what its transition needs)")
        if element.tag in _COLORED_ELEMENTS or any(c.tag in _COLORED_ELEMENTS for c in element):
            raise doc.error(element, "high-level (colored) content in a P/T net is not supported")

    by_id: dict[str, ET.Element] = {}
    for element in objects:
        node_id = element.get("id")
        if not node_id:
            raise doc.error(element, f"<{element.tag}> without an id")
        if node_id in by_id:
            raise doc.error(element, f"duplicate id {node_id!r}")
        by_id[node_id] = element

    nodes: dict[str, _Node] = {}
    for element in objects:
        if element.tag in ("place", "transition"):
            nodes[element.get("id", "")] = _read_node(doc, element, ours is not None)
    for element in objects:
        if element.tag == "arc":
            _read_arc(doc, element, by_id, nodes)

    places = [_place(doc, n) for n in nodes.values() if n.kind == "place"]
    transitions = [_transition(doc, n) for n in nodes.values() if n.kind == "transition"]
    name = net_el.get("id", "net")
    label = _name_text(net_el)
    if label == name:
        label = ""
    semantics = Semantics.PT
    rules: list[ConflictRule] = []
    if ours is not None:
        name, label, semantics, rules = _net_extras(doc, ours, name)
    try:
        return Net.build(name, places, transitions, rules, semantics, label)
    except InputError as exc:
        element = _element_named(exc.where, nodes.values())
        if element is None:  # not `or`: an element without children is false
            element = ours
        if element is None:
            raise exc.located(doc.file) from None
        message = f"{exc.where}: {exc.message}" if exc.where else exc.message
        raise doc.error(element, message) from None


def _element_named(where: str | None, nodes: Iterable[_Node]) -> ET.Element | None:
    """The element behind a model error's "place X" / "transition X", for its line number."""
    kind, _, name = (where or "").partition(" ")
    return next((n.element for n in nodes if n.kind == kind and n.name == name), None)


def _is_pt_type(net_type: str) -> bool:
    lowered = net_type.strip().rstrip("/").lower()
    return lowered.endswith("ptnet") or lowered.endswith("ptnetb")


def _objects(doc: _Document, container: ET.Element) -> Iterator[ET.Element]:
    """Every net object of a net or page, nested pages flattened, in document order."""
    for child in container:
        if child.tag == "page":
            yield from _objects(doc, child)
        elif child.tag in ("place", "transition", "arc", "referencePlace", "referenceTransition"):
            yield child


def _our_block(doc: _Document, element: ET.Element) -> ET.Element | None:
    for child in element:
        if child.tag == "toolspecific" and child.get("tool") == TOOL:
            if child.get("version") != TOOL_VERSION:
                raise doc.error(
                    child, f"plcnet toolspecific version {child.get('version')!r} is not supported"
                )
            return child
    return None


def _name_text(element: ET.Element) -> str:
    for child in element:
        if child.tag == "name":
            return _text_of(child) or ""
    return ""


def _text_of(element: ET.Element) -> str | None:
    """The `<text>` (PNML 2009) or `<value>` (older PNML) of an annotation, stripped."""
    for child in element:
        if child.tag in ("text", "value"):
            text = (child.text or "").strip()
            return text or None
    return None


def _natural(doc: _Document, element: ET.Element, what: str, owner: str) -> int | None:
    """The natural number in an annotation, or None when it is absent or empty."""
    for child in element:
        if child.tag == what:
            text = _text_of(child)
            if text is None:
                return None
            if not _NATURAL.match(text):
                raise doc.error(child, f"{owner}: {what} {text!r} is not a natural number")
            return int(text)
    return None


def _read_node(doc: _Document, element: ET.Element, ours: bool) -> _Node:
    node_id = element.get("id", "")
    block = _our_block(doc, element)
    if ours:
        header = _single(doc, block, "attributes") if block is not None else None
        name = header.get("name", node_id) if header is not None else node_id
        label = header.get("label", "") if header is not None else ""
    else:
        name = node_id
        label = _name_text(element)
        if label == node_id:
            label = ""
    return _Node(element.tag, element, name, label)


def _single(doc: _Document, block: ET.Element, tag: str) -> ET.Element | None:
    found = [child for child in block if child.tag == tag]
    if len(found) > 1:
        raise doc.error(found[1], f"more than one <{tag}> in a plcnet toolspecific block")
    return found[0] if found else None


def _resolve(doc: _Document, node_id: str, by_id: dict[str, ET.Element], arc: ET.Element) -> str:
    """Follow reference places/transitions to the node they stand for."""
    seen: list[str] = []
    while True:
        element = by_id.get(node_id)
        if element is None:
            arc_id = arc.get("id")
            origin = f" (via {' -> '.join(seen)})" if seen else ""
            raise doc.error(arc, f"arc {arc_id!r}: unknown node {node_id!r}{origin}")
        if element.tag not in ("referencePlace", "referenceTransition"):
            return node_id
        if node_id in seen:
            raise doc.error(element, f"reference cycle {' -> '.join([*seen, node_id])}")
        seen.append(node_id)
        ref = element.get("ref")
        if not ref:
            raise doc.error(element, f"<{element.tag}> {node_id!r} without a ref")
        target = by_id.get(ref)
        wanted = "place" if element.tag == "referencePlace" else "transition"
        if target is not None and target.tag not in (wanted, element.tag):
            raise doc.error(element, f"{element.tag} {node_id!r} refers to {target.tag} {ref!r}")
        node_id = ref


def _read_arc(
    doc: _Document, arc: ET.Element, by_id: dict[str, ET.Element], nodes: dict[str, _Node]
) -> None:
    arc_id = arc.get("id", "")
    ends = []
    for end in ("source", "target"):
        node_id = arc.get(end)
        if not node_id:
            raise doc.error(arc, f"arc {arc_id!r} without a {end}")
        resolved = _resolve(doc, node_id, by_id, arc)
        if resolved not in nodes:
            raise doc.error(arc, f"arc {arc_id!r}: {end} {node_id!r} is not a place or transition")
        ends.append(nodes[resolved])
    source, target = ends
    if source.kind == target.kind:
        raise doc.error(
            arc,
            f"arc {arc_id!r} connects two {source.kind}s "
            f"({source.element.get('id')!r} -> {target.element.get('id')!r})",
        )
    weight = _natural(doc, arc, "inscription", f"arc {arc_id!r}")
    if weight is None:
        weight = 1
    if weight < 1:
        raise doc.error(arc, f"arc {arc_id!r}: weight {weight}; an arc weight is at least 1")
    if source.kind == "place":
        target.inputs[source.name] = target.inputs.get(source.name, 0) + weight
    else:
        source.outputs[target.name] = source.outputs.get(target.name, 0) + weight


def _place(doc: _Document, node: _Node) -> Place:
    tokens = _natural(doc, node.element, "initialMarking", f"place {node.element.get('id')!r}")
    commands: list[Command] = []
    block = _our_block(doc, node.element)
    if block is not None:
        for child in block:
            if child.tag == "command":
                commands.append(_command(doc, child))
            elif child.tag != "attributes":
                raise doc.error(child, f"unknown <{child.tag}> in a plcnet place block")
    return Place(node.name, tokens or 0, node.label, tuple(commands))


def _command(doc: _Document, element: ET.Element) -> Command:
    machine, code = element.get("machine"), element.get("code")
    if machine is None or code is None:
        raise doc.error(element, "a plcnet <command> needs machine and code")
    params: list[tuple[str, Any]] = []
    for child in element:
        if child.tag != "param" or child.get("name") is None or child.get("value") is None:
            raise doc.error(child, "a <command> holds only <param name=... value=...>")
        try:
            params.append((child.get("name", ""), json.loads(child.get("value", ""))))
        except json.JSONDecodeError:
            raise doc.error(child, f"param {child.get('name')!r}: value is not JSON") from None
    return Command(machine, code, tuple(params))


def _transition(doc: _Document, node: _Node) -> Transition:
    priority = 0
    gates: list[Gate] = []
    block = _our_block(doc, node.element)
    if block is not None:
        for child in block:
            if child.tag == "attributes":
                priority = _integer(doc, child, "priority", 0)
            elif child.tag == "gate":
                gates.append(_gate(doc, child))
            else:
                raise doc.error(child, f"unknown <{child.tag}> in a plcnet transition block")
    return Transition(
        node.name,
        tuple(Arc(p, w) for p, w in node.inputs.items()),
        tuple(Arc(p, w) for p, w in node.outputs.items()),
        tuple(gates),
        priority,
        node.label,
    )


def _integer(doc: _Document, element: ET.Element, attribute: str, default: int) -> int:
    text = element.get(attribute)
    if text is None:
        return default
    try:
        return int(text)
    except ValueError:
        raise doc.error(element, f"{attribute} {text!r} is not an integer") from None


def _enum(doc: _Document, element: ET.Element, attribute: str, kind: type, default: Any) -> Any:
    text = element.get(attribute)
    if text is None:
        return default
    try:
        return kind(text)
    except ValueError:
        choices = ", ".join(member.value for member in kind)
        raise doc.error(element, f"unknown {attribute} {text!r} (one of {choices})") from None


def _gate(doc: _Document, element: ET.Element) -> Gate:
    signal = element.get("signal")
    if not signal:
        raise doc.error(element, "a plcnet <gate> needs a signal")
    return Gate(signal, _enum(doc, element, "kind", GateKind, GateKind.INTERNAL_PERMISSIVE))


def _net_extras(
    doc: _Document, block: ET.Element, default_name: str
) -> tuple[str, str, Semantics, list[ConflictRule]]:
    name, label, semantics = default_name, "", Semantics.SAFE
    rules: list[ConflictRule] = []
    for child in block:
        if child.tag == "attributes":
            name = child.get("name", default_name)
            label = child.get("label", "")
            semantics = _enum(doc, child, "semantics", Semantics, Semantics.SAFE)
        elif child.tag == "arbitration":
            members = []
            for member in child:
                if member.tag != "member" or member.get("transition") is None:
                    raise doc.error(member, "an <arbitration> holds only <member transition=...>")
                members.append(member.get("transition", ""))
            rules.append(
                ConflictRule(tuple(members), _enum(doc, child, "rule", Arbitration, Arbitration.ORDER))
            )
        else:
            raise doc.error(child, f"unknown <{child.tag}> in the plcnet net block")
    return name, label, semantics, rules


# ---------------------------------------------------------------------------------------------
# Export


class _Ids:
    """Document-wide unique XML ids: the model name itself when it is a valid, free NCName."""

    def __init__(self) -> None:
        self.used: set[str] = set()

    def claim(self, name: str, prefix: str) -> str:
        if _NCNAME.match(name) and name not in self.used:
            candidate = name
        else:
            base = prefix + re.sub(r"[^A-Za-z0-9_.-]", "_", name)
            candidate, counter = base, 1
            while candidate in self.used:
                counter += 1
                candidate = f"{base}-{counter}"
        self.used.add(candidate)
        return candidate


def _check_text(text: str, where: str) -> str:
    if _XML_FORBIDDEN.search(text):
        raise InputError(f"{text!r} holds a character XML cannot carry", where=where)
    return text


def _sub(parent: ET.Element, tag: str, **attributes: str) -> ET.Element:
    return ET.SubElement(parent, tag, {k: _check_text(v, tag) for k, v in attributes.items()})


def _name(parent: ET.Element, text: str) -> None:
    ET.SubElement(ET.SubElement(parent, "name"), "text").text = _check_text(text, parent.tag)


def _block(parent: ET.Element) -> ET.Element:
    return ET.SubElement(parent, "toolspecific", {"tool": TOOL, "version": TOOL_VERSION})


def _positions(net: Net) -> dict[tuple[str, str], tuple[float, float]]:
    """Where editors should draw each node: our layered layout, so imports are not a heap at 0,0."""
    nodes = [("place", p.name) for p in net.places] + [("transition", t.name) for t in net.transitions]
    edges = [(("place", a.place), ("transition", t.name)) for t in net.transitions for a in t.inputs]
    edges += [(("transition", t.name), ("place", a.place)) for t in net.transitions for a in t.outputs]
    extents = dict.fromkeys(nodes, Extent(40, 20, 30))
    roots = [("place", p.name) for p in net.places if p.tokens]
    return dict(layered_layout(nodes, edges, extents, roots).positions)


def _graphics(element: ET.Element, at: tuple[float, float]) -> None:
    graphics = ET.SubElement(element, "graphics")
    ET.SubElement(graphics, "position", {"x": str(round(at[0])), "y": str(round(at[1]))})


def dump_pnml(net: Net) -> str:
    """The net as a PNML P/T net document; `load_pnml` of it gives back an equal `Net`."""
    ids = _Ids()
    place_ids = {p.name: ids.claim(p.name, "p") for p in net.places}
    transition_ids = {t.name: ids.claim(t.name, "t") for t in net.transitions}
    root = ET.Element("pnml", {"xmlns": PNML_NAMESPACE})
    net_el = ET.SubElement(root, "net", {"id": ids.claim(net.name, "n"), "type": PTNET_TYPE})
    _name(net_el, net.label or net.name)
    page = ET.SubElement(net_el, "page", {"id": ids.claim("page", "page")})
    positions = _positions(net)

    for place in net.places:
        element = ET.SubElement(page, "place", {"id": place_ids[place.name]})
        _name(element, place.label or place.name)
        _graphics(element, positions[("place", place.name)])
        if place.tokens:
            marking = ET.SubElement(element, "initialMarking")
            ET.SubElement(marking, "text").text = str(place.tokens)
        if place.label or place.commands or place_ids[place.name] != place.name:
            block = _block(element)
            _sub(block, "attributes", name=place.name, **({"label": place.label} if place.label else {}))
            for command in place.commands:
                command_el = _sub(block, "command", machine=command.machine, code=command.code)
                for key, value in command.params:
                    _sub(command_el, "param", name=key, value=json.dumps(value, sort_keys=True))

    for transition in net.transitions:
        element = ET.SubElement(page, "transition", {"id": transition_ids[transition.name]})
        _name(element, transition.label or transition.name)
        _graphics(element, positions[("transition", transition.name)])
        renamed = transition_ids[transition.name] != transition.name
        if transition.label or transition.gates or transition.priority or renamed:
            block = _block(element)
            header = {"name": transition.name}
            if transition.label:
                header["label"] = transition.label
            if transition.priority:
                header["priority"] = str(transition.priority)
            _sub(block, "attributes", **header)
            for gate in transition.gates:
                _sub(block, "gate", signal=gate.signal, kind=gate.kind.value)

    for transition in net.transitions:
        t_id = transition_ids[transition.name]
        arcs = [(place_ids[a.place], t_id, a.weight) for a in transition.inputs]
        arcs += [(t_id, place_ids[a.place], a.weight) for a in transition.outputs]
        for source, target, weight in arcs:
            arc_id = ids.claim(f"a-{source}-{target}", "a")
            arc = ET.SubElement(page, "arc", {"id": arc_id, "source": source, "target": target})
            if weight != 1:
                ET.SubElement(ET.SubElement(arc, "inscription"), "text").text = str(weight)

    block = _block(net_el)
    header = {"name": net.name, "semantics": net.semantics.value}
    if net.label:
        header["label"] = net.label
    _sub(block, "attributes", **header)
    for rule in net.arbitration:
        rule_el = _sub(block, "arbitration", rule=rule.rule.value)
        for member in rule.transitions:
            _sub(rule_el, "member", transition=member)

    ET.indent(root)
    return '<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, "unicode") + "\n"
