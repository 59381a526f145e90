"""A net as Graphviz DOT text, for people who have graphviz (`dot -Tpdf net.dot`).

The same conventions as the SVG picture: circles for places (tokens as dots), bars for
transitions, weights on arcs above one; gate arcs from a signal node, ending in a dot
(permissive) or a small circle (inhibitive), solid when internal and dashed when external;
dashed output arcs to a machine box holding the command; tagged transitions in red.
"""

from __future__ import annotations

from collections.abc import Mapping

from plcnet.net.model import Net, Place
from plcnet.net.render.svg import command_text

LEGEND = (
    "circle = place (dots = tokens); bar = transition; arc label = weight; gate arcs end in a "
    "dot (permissive) or a circle (inhibitive), solid = internal, dashed = external; dashed box "
    "arrow = output arc with its command; red = tagged transition"
)


def quote(text: str) -> str:
    """A DOT double-quoted string: backslashes, quotes and line breaks escaped."""
    escaped = text.replace("\\", "\\\\").replace('"', '\\"')
    escaped = escaped.replace("\r\n", "\\n").replace("\n", "\\n").replace("\r", "\\n")
    return f'"{escaped}"'


def _tokens(place: Place) -> str:
    if not place.tokens:
        return ""
    return "\u25cf" * place.tokens if place.tokens <= 5 else str(place.tokens)


def render_dot(net: Net, highlight: Mapping[str, str] | None = None, title: str | None = None) -> str:
    """DOT text of the net; `highlight` tags transitions (e.g. "G1") like `render_svg` does."""
    highlight = dict(highlight or {})
    lines = [
        f"// {LEGEND}",
        f"digraph {quote(net.name)} {{",
        "  rankdir=LR;",
        '  node [fontname="Helvetica", fontsize=11];',
        '  edge [fontname="Helvetica", fontsize=10];',
    ]
    if title or net.label:
        lines.append(f"  label={quote(title or net.label)}; labelloc=t;")
    for place in net.places:
        xlabel = place.name + (f"\n{place.label}" if place.label else "")
        lines.append(
            f"  {quote('p:' + place.name)} [shape=circle, width=0.45, fixedsize=true, "
            f"label={quote(_tokens(place))}, xlabel={quote(xlabel)}];"
        )
    for transition in net.transitions:
        tag = highlight.get(transition.name)
        xlabel = transition.name + (f"\n{transition.label}" if transition.label else "")
        xlabel += f"\n[{tag}]" if tag else ""
        color = "#c0392b" if tag else "black"
        lines.append(
            f"  {quote('t:' + transition.name)} [shape=box, style=filled, fillcolor={quote(color)}, "
            f"color={quote(color)}, width=0.08, height=0.5, fixedsize=true, label=\"\", "
            f"xlabel={quote(xlabel)}];"
        )
    for transition in net.transitions:
        t_id = quote("t:" + transition.name)
        for arc in transition.inputs:
            weight = f" [label={arc.weight}]" if arc.weight > 1 else ""
            lines.append(f"  {quote('p:' + arc.place)} -> {t_id}{weight};")
        for arc in transition.outputs:
            weight = f" [label={arc.weight}]" if arc.weight > 1 else ""
            lines.append(f"  {t_id} -> {quote('p:' + arc.place)}{weight};")
    for signal in net.signals:
        lines.append(
            f"  {quote('s:' + signal)} [shape=plaintext, fontcolor=\"#1f5fa8\", label={quote(signal)}];"
        )
    for transition in net.transitions:
        for gate in transition.gates:
            head = "dot" if gate.kind.permissive else "odot"
            style = "solid" if gate.kind.internal else "dashed"
            lines.append(
                f"  {quote('s:' + gate.signal)} -> {quote('t:' + transition.name)} "
                f"[arrowhead={head}, style={style}, color=\"#1f5fa8\", tooltip={quote(gate.kind.value)}];"
            )
    for place in net.places:
        for index, command in enumerate(place.commands):
            box = quote(f"c:{place.name}:{index}")
            lines.append(
                f"  {box} [shape=box, style=\"rounded,filled\", fillcolor=\"#fff6e0\", "
                f"color=\"#8a5a00\", label={quote(command_text(command))}];"
            )
            lines.append(f"  {quote('p:' + place.name)} -> {box} [style=dashed, color=\"#8a5a00\"];")
    lines.append("}")
    return "\n".join(lines) + "\n"
