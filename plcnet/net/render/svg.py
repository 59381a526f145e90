"""A net as an SVG picture, drawn the way the paper draws it, without graphviz.

Places are circles with their tokens as dots (a number above five), transitions are bars,
arcs carry arrowheads and their weight when above one. Gate arcs are short stubs onto the top of
their transition with the signal's name: a filled dot ends a permissive gate, a small circle an
inhibitive one; internal gates are solid, external ones dashed. Output arcs are dashed arrows
from a place to a machine box holding the command. A legend at the bottom says all that.

Every place is one `<g class="place">`, every transition one `<g class="transition">`, every
output arc's box one `<g class="command">`, each with `data-name` and a `<title>` tooltip.
"""

from __future__ import annotations

import math
import re
import xml.etree.ElementTree as ET
from collections.abc import Mapping

from plcnet.net.model import Command, GateKind, Net, Place, Transition
from plcnet.net.render.layout import Extent, Layout, Point, layered_layout

PLACE_R = 15.0
BAR_W = 7.0
BAR_H = 34.0
TOKEN_R = 3.0
FONT = 12.0
SMALL = 10.0
GATE_STEP = 14.0
GATE_LENGTH = 24.0
GATE_SLANT = math.radians(50)
INK = "#222222"
GATE_INK = "#1f5fa8"
COMMAND_INK = "#8a5a00"
HIGHLIGHT = "#c0392b"

_XML_FORBIDDEN = re.compile("[\x00-\x08\x0b\x0c\x0e-\x1f\ud800-\udfff\ufffe\uffff]")

_STYLE = (
    "text{font-family:Helvetica,Arial,sans-serif;font-size:12px;fill:#222222}"
    " .small{font-size:10px} .label{font-style:italic;fill:#555555}"
    " .gate-signal{fill:#1f5fa8} .command-text{fill:#8a5a00}"
    " .tag{fill:#ffffff;font-weight:bold;font-size:10px} .title{font-size:15px;font-weight:bold}"
)

LEGEND_TEXT = (
    "Legend: circle = place (dots = tokens, a number above five); bar = transition; "
    "arrow = arc (a number on it = its weight); blue stub onto a transition = gate arc, "
    "ending in a filled dot = permissive (allows when the signal is 1), in a small circle = "
    "inhibitive (blocks when the signal is 1); solid = internal (part of enabling), dashed = "
    "external (part of firing); dashed brown arrow to a box = output arc, the command sent to the "
    "machine when a token enters the place; red bar with a tag = highlighted (e.g. global) transition."
)


def _clean(text: str) -> str:
    return _XML_FORBIDDEN.sub("\ufffd", text)


def text_width(text: str, size: float = FONT) -> float:
    """A sans-serif text's width estimated from its length (no font metrics here)."""
    return len(text) * size * 0.6


def command_text(command: Command) -> str:
    params = ", ".join(f"{key}={value}" for key, value in command.params)
    return f"{command.machine}: {command.code}" + (f"({params})" if params else "")


def _num(value: float) -> str:
    return f"{value:.1f}".rstrip("0").rstrip(".")


def _el(parent: ET.Element, tag: str, text: str | None = None, **attributes: object) -> ET.Element:
    element = ET.SubElement(
        parent, tag, {k.rstrip("_").replace("_", "-"): _attr(v) for k, v in attributes.items()}
    )
    if text is not None:
        element.text = _clean(text)
    return element


def _attr(value: object) -> str:
    return _num(value) if isinstance(value, float) else _clean(str(value))


# ---------------------------------------------------------------------------------------------
# Sizes


def _place_extent(place: Place) -> Extent:
    below = PLACE_R + 4 + FONT + (FONT if place.label else 0)
    width = max(2 * PLACE_R + 6, text_width(place.name), text_width(place.label, SMALL + 1))
    return Extent(width, PLACE_R + 2, below)


def _gate_room(transition: Transition) -> tuple[float, float]:
    """Height and half-width the gate stubs and their slanted signal names need."""
    if not transition.gates:
        return 0.0, 0.0
    longest = max(text_width(g.signal, SMALL) for g in transition.gates)
    span = (len(transition.gates) - 1) * GATE_STEP / 2
    rise = GATE_LENGTH + 6 + longest * math.sin(GATE_SLANT) + 4
    return rise, span + 4 + longest * math.cos(GATE_SLANT)


def _transition_extent(transition: Transition, tag: str | None) -> Extent:
    rise, half = _gate_room(transition)
    below = BAR_H / 2 + 4 + FONT + (FONT if transition.label else 0) + (17 if tag else 0)
    width = max(
        BAR_W + 6,
        text_width(transition.name),
        text_width(transition.label, SMALL + 1),
        2 * half,
        text_width(tag or "", SMALL) + 12,
    )
    return Extent(width, BAR_H / 2 + rise, below)


def _command_extent(command: Command) -> Extent:
    return Extent(text_width(command_text(command), SMALL) + 14, 11, 11)


# ---------------------------------------------------------------------------------------------
# Geometry


def _clip(center: Point, toward: Point, shape: tuple[str, float, float]) -> Point:
    """Where the line from `center` to `toward` leaves the node's shape."""
    dx, dy = toward[0] - center[0], toward[1] - center[1]
    if dx == 0 and dy == 0:
        return center
    kind, half_w, half_h = shape
    if kind == "circle":
        length = math.hypot(dx, dy)
        return center[0] + half_w * dx / length, center[1] + half_w * dy / length
    scale = min(half_w / abs(dx) if dx else math.inf, half_h / abs(dy) if dy else math.inf)
    return center[0] + dx * min(scale, 1.0), center[1] + dy * min(scale, 1.0)


def _path(points: list[Point], bend: float) -> tuple[str, Point]:
    """SVG path data through the points (one curved segment when `bend`) and its midpoint."""
    if bend and len(points) == 2:
        (x0, y0), (x1, y1) = points
        length = math.hypot(x1 - x0, y1 - y0) or 1.0
        cx = (x0 + x1) / 2 + bend * (y1 - y0) / length
        cy = (y0 + y1) / 2 - bend * (x1 - x0) / length
        mid = (0.25 * x0 + 0.5 * cx + 0.25 * x1, 0.25 * y0 + 0.5 * cy + 0.25 * y1)
        c1 = (x0 + 2 * (cx - x0) / 3, y0 + 2 * (cy - y0) / 3)  # the quadratic curve as a cubic
        c2 = (x1 + 2 * (cx - x1) / 3, y1 + 2 * (cy - y1) / 3)
        cubic = f"C{_num(c1[0])},{_num(c1[1])} {_num(c2[0])},{_num(c2[1])} {_num(x1)},{_num(y1)}"
        return f"M{_num(x0)},{_num(y0)} {cubic}", mid
    data = f"M{_num(points[0][0])},{_num(points[0][1])}"
    if len(points) == 2:
        data += f" L{_num(points[1][0])},{_num(points[1][1])}"
    else:  # Catmull-Rom through the bend points, as cubic Bezier segments
        padded = [points[0], *points, points[-1]]
        for i in range(1, len(padded) - 2):
            (ax, ay), (bx, by), (cx, cy), (dx, dy) = padded[i - 1 : i + 3]
            c1 = (bx + (cx - ax) / 6, by + (cy - ay) / 6)
            c2 = (cx - (dx - bx) / 6, cy - (dy - by) / 6)
            data += f" C{_num(c1[0])},{_num(c1[1])} {_num(c2[0])},{_num(c2[1])} {_num(cx)},{_num(cy)}"
    k = (len(points) - 1) // 2
    (ax, ay), (bx, by) = points[k], points[k + 1]
    return data, ((ax + bx) / 2, (ay + by) / 2)


def _bend_control(points: list[Point], bend: float) -> Point:
    (x0, y0), (x1, y1) = points
    length = math.hypot(x1 - x0, y1 - y0) or 1.0
    return (x0 + x1) / 2 + bend * (y1 - y0) / length, (y0 + y1) / 2 - bend * (x1 - x0) / length


# ---------------------------------------------------------------------------------------------
# Drawing


def render_svg(net: Net, highlight: Mapping[str, str] | None = None, title: str | None = None) -> str:
    """The net as a standalone SVG document; `highlight` tags transitions (e.g. "G1")."""
    highlight = dict(highlight or {})
    nodes: list[tuple[str, ...]] = []
    extents: dict[tuple[str, ...], Extent] = {}
    shapes: dict[tuple[str, ...], tuple[str, float, float]] = {}
    for place in net.places:
        key = ("place", place.name)
        nodes.append(key)
        extents[key] = _place_extent(place)
        shapes[key] = ("circle", PLACE_R, PLACE_R)
    for transition in net.transitions:
        key = ("transition", transition.name)
        nodes.append(key)
        extents[key] = _transition_extent(transition, highlight.get(transition.name))
        shapes[key] = ("rect", BAR_W / 2, BAR_H / 2)
    edges: list[tuple[tuple[str, ...], tuple[str, ...]]] = []
    weights: list[int] = []
    for transition in net.transitions:
        t_key = ("transition", transition.name)
        for arc in transition.inputs:
            edges.append((("place", arc.place), t_key))
            weights.append(arc.weight)
        for arc in transition.outputs:
            edges.append((t_key, ("place", arc.place)))
            weights.append(arc.weight)
    attached: dict[tuple[str, ...], tuple[str, ...]] = {}
    for place in net.places:
        for index, command in enumerate(place.commands):
            key = ("command", place.name, str(index))
            nodes.append(key)
            extents[key] = _command_extent(command)
            shapes[key] = ("rect", extents[key].width / 2, 11)
            attached[key] = ("place", place.name)
            edges.append((("place", place.name), key))
            weights.append(0)
    roots = [("place", p.name) for p in net.places if p.tokens]
    roots += [("transition", t.name) for t in net.transitions if t.is_source]
    layout = layered_layout(nodes, edges, extents, roots, attached)
    return _draw(net, layout, edges, weights, shapes, highlight, title)


def _draw(
    net: Net,
    layout: Layout,
    edges: list[tuple[tuple[str, ...], tuple[str, ...]]],
    weights: list[int],
    shapes: dict[tuple[str, ...], tuple[str, float, float]],
    highlight: dict[str, str],
    title: str | None,
) -> str:
    legend_width, legend_height = 560.0, 128.0
    top = 34.0 if title else 0.0
    width = max(layout.width, legend_width + 40)
    height = top + layout.height + legend_height
    svg = ET.Element(
        "svg",
        {
            "xmlns": "http://www.w3.org/2000/svg",
            "width": _num(width),
            "height": _num(height),
            "viewBox": f"0 0 {_num(width)} {_num(height)}",
            "class": "plcnet-net",
        },
    )
    _el(svg, "title", title or net.label or net.name)
    _el(svg, "desc", LEGEND_TEXT)
    defs = _el(svg, "defs")
    _el(defs, "style", _STYLE)
    for marker_id, color in (("plcnet-arrow", INK), ("plcnet-arrow-command", COMMAND_INK)):
        marker = _el(
            defs, "marker", id=marker_id, viewBox="0 0 10 10", refX=9.5, refY=5,
            markerWidth=8, markerHeight=8, markerUnits="userSpaceOnUse", orient="auto",
        )
        _el(marker, "path", d="M0,0 L10,5 L0,10 z", fill=color)
    _el(svg, "rect", x=0, y=0, width=_num(width), height=_num(height), fill="#ffffff")
    if title:
        _el(svg, "text", title, x=20.0, y=22.0, class_="title")
    canvas = _el(svg, "g", transform=f"translate(0,{_num(top)})")
    arcs = _el(canvas, "g", class_="arcs")
    pairs = {(u, v) for (u, v), route in zip(edges, layout.routes, strict=True) if len(route) == 2}
    for (u, v), route, weight in zip(edges, layout.routes, weights, strict=True):
        bend = 12.0 if len(route) == 2 and (v, u) in pairs else 0.0
        _draw_arc(arcs, list(route), shapes[u], shapes[v], weight, bend, command=v[0] == "command")
    for place in net.places:
        _draw_place(canvas, place, layout.positions[("place", place.name)])
    for transition in net.transitions:
        key = ("transition", transition.name)
        _draw_transition(canvas, transition, layout.positions[key], highlight.get(transition.name))
    for place in net.places:
        for index, command in enumerate(place.commands):
            key = ("command", place.name, str(index))
            _draw_command(canvas, place, command, layout.positions[key], shapes[key][1])
    _draw_legend(svg, 20.0, top + layout.height + 6)
    ET.indent(svg, space=" ")
    return ET.tostring(svg, "unicode") + "\n"


def _draw_arc(
    parent: ET.Element,
    route: list[Point],
    source_shape: tuple[str, float, float],
    target_shape: tuple[str, float, float],
    weight: int,
    bend: float,
    command: bool,
) -> None:
    if len(route) < 2 or route[0] == route[-1]:
        return
    first_toward = _bend_control(route, bend) if bend else route[1]
    last_toward = _bend_control(route, bend) if bend else route[-2]
    points = [_clip(route[0], first_toward, source_shape), *route[1:-1]]
    points.append(_clip(route[-1], last_toward, target_shape))
    data, mid = _path(points, bend)
    if command:
        _el(
            parent, "path", d=data, fill="none", stroke=COMMAND_INK, stroke_width=1.2,
            stroke_dasharray="5 3", marker_end="url(#plcnet-arrow-command)", class_="output-arc",
        )
        return
    _el(
        parent, "path", d=data, fill="none", stroke=INK, stroke_width=1.2,
        stroke_linejoin="round", marker_end="url(#plcnet-arrow)", class_="arc",
    )
    if weight > 1:
        _text_background(parent, str(weight), mid[0], mid[1] - 4, SMALL)
        _el(parent, "text", str(weight), x=mid[0], y=mid[1] - 4, text_anchor="middle", class_="small weight")


def _text_background(parent: ET.Element, text: str, x: float, baseline: float, size: float) -> None:
    """A white patch behind centred text so that arcs passing under it do not cross it out."""
    width = text_width(text, size) + 4
    _el(parent, "rect", x=x - width / 2, y=baseline - size * 0.9, width=width, height=size * 1.15,
        fill="#ffffff", fill_opacity=0.85, class_="text-bg")


def _token_offsets(count: int) -> list[Point]:
    d = 5.5
    return {
        1: [(0.0, 0.0)],
        2: [(-d, 0.0), (d, 0.0)],
        3: [(-d, d * 0.6), (d, d * 0.6), (0.0, -d * 0.8)],
        4: [(-d, -d), (d, -d), (-d, d), (d, d)],
        5: [(-d, -d), (d, -d), (0.0, 0.0), (-d, d), (d, d)],
    }.get(count, [])


def _draw_place(parent: ET.Element, place: Place, at: Point) -> None:
    x, y = at
    group = _el(parent, "g", class_="place", data_name=place.name, data_tokens=place.tokens)
    tooltip = f"place {place.name}" + (f": {place.label}" if place.label else "")
    _el(group, "title", tooltip + (f" ({place.tokens} tokens)" if place.tokens else ""))
    _el(group, "circle", cx=x, cy=y, r=PLACE_R, fill="#ffffff", stroke=INK, stroke_width=1.5)
    if place.tokens > 5:
        _el(group, "text", str(place.tokens), x=x, y=y + 4, text_anchor="middle", class_="tokens")
    for dx, dy in _token_offsets(place.tokens):
        _el(group, "circle", cx=x + dx, cy=y + dy, r=TOKEN_R, fill=INK, class_="token")
    _text_background(group, place.name, x, y + PLACE_R + FONT + 2, FONT)
    _el(group, "text", place.name, x=x, y=y + PLACE_R + FONT + 2, text_anchor="middle", class_="name")
    if place.label:
        _text_background(group, place.label, x, y + PLACE_R + 2 * FONT + 2, SMALL + 1)
        _el(
            group, "text", place.label, x=x, y=y + PLACE_R + 2 * FONT + 2,
            text_anchor="middle", class_="small label",
        )


def _draw_transition(parent: ET.Element, transition: Transition, at: Point, tag: str | None) -> None:
    x, y = at
    attributes: dict[str, object] = {"class_": "transition", "data_name": transition.name}
    if tag:
        attributes["data_highlight"] = tag
    group = _el(parent, "g", **attributes)
    tooltip = f"transition {transition.name}" + (f": {transition.label}" if transition.label else "")
    gates = "; ".join(f"{g.signal} ({g.kind.value})" for g in transition.gates)
    _el(group, "title", tooltip + (f" [{tag}]" if tag else "") + (f"; gates: {gates}" if gates else ""))
    color = HIGHLIGHT if tag else INK
    _el(group, "rect", x=x - BAR_W / 2, y=y - BAR_H / 2, width=BAR_W, height=BAR_H, fill=color, class_="bar")
    _draw_gates(group, transition, x, y - BAR_H / 2)
    text_y = y + BAR_H / 2 + 4 + FONT - 2
    _text_background(group, transition.name, x, text_y, FONT)
    _el(group, "text", transition.name, x=x, y=text_y, text_anchor="middle", class_="name")
    if transition.label:
        text_y += FONT
        _text_background(group, transition.label, x, text_y, SMALL + 1)
        _el(group, "text", transition.label, x=x, y=text_y, text_anchor="middle", class_="small label")
    if tag:
        badge_w = text_width(tag, SMALL) + 8
        _el(
            group, "rect", x=x - badge_w / 2, y=text_y + 3, width=badge_w, height=13,
            rx=3, fill=HIGHLIGHT, class_="highlight-tag",
        )
        _el(group, "text", tag, x=x, y=text_y + 13, text_anchor="middle", class_="tag")


def _gate_marker(parent: ET.Element, kind: GateKind, x: float, y: float, legend: bool = False) -> None:
    fill = GATE_INK if kind.permissive else "#ffffff"
    _el(parent, "circle", cx=x, cy=y, r=3.2, fill=fill, stroke=GATE_INK, stroke_width=1.3,
        class_="legend-gate-end" if legend else "gate-end")


def _draw_gates(parent: ET.Element, transition: Transition, x: float, top: float) -> None:
    count = len(transition.gates)
    if not count:
        return
    first = x - (count - 1) * GATE_STEP / 2
    if count > 1:
        _el(parent, "line", x1=first, y1=top, x2=first + (count - 1) * GATE_STEP, y2=top,
            stroke=GATE_INK, stroke_width=1.5)
    for index, gate in enumerate(transition.gates):
        gx = first + index * GATE_STEP
        group = _el(parent, "g", class_=f"gate {gate.kind.value}", data_signal=gate.signal)
        _el(group, "title", f"{gate.kind.value} gate: {gate.signal}")
        dash = {} if gate.kind.internal else {"stroke_dasharray": "3 2"}
        _el(group, "line", x1=gx, y1=top - 3.2 - GATE_LENGTH, x2=gx, y2=top - 6.4,
            stroke=GATE_INK, stroke_width=1.3, **dash)
        _gate_marker(group, gate.kind, gx, top - 3.2)
        sx, sy = gx + 2, top - 3.2 - GATE_LENGTH - 3
        _el(group, "text", gate.signal, x=sx, y=sy, class_="small gate-signal",
            transform=f"rotate({_num(-math.degrees(GATE_SLANT))} {_num(sx)} {_num(sy)})")


def _draw_command(parent: ET.Element, place: Place, command: Command, at: Point, half_w: float) -> None:
    x, y = at
    group = _el(parent, "g", class_="command", data_name=place.name, data_machine=command.machine)
    text = command_text(command)
    _el(group, "title", f"output arc of place {place.name} to machine {text}")
    _el(group, "rect", x=x - half_w, y=y - 11, width=2 * half_w, height=22, rx=3,
        fill="#fff6e0", stroke=COMMAND_INK, stroke_width=1.2)
    _el(group, "text", text, x=x, y=y + 3.5, text_anchor="middle", class_="small command-text")


def _draw_legend(svg: ET.Element, x: float, y: float) -> None:
    legend = _el(svg, "g", class_="legend")
    _el(legend, "rect", x=x - 8, y=y, width=560, height=118, rx=4, fill="#fafafa", stroke="#cccccc")
    _el(legend, "text", "Legend", x=x, y=y + 15, class_="small", font_weight="bold")
    row = [y + 34, y + 58, y + 82, y + 106]
    # Column 1: place, transition, arc, output arc.
    _el(legend, "circle", cx=x + 10, cy=row[0] - 4, r=9, fill="#ffffff", stroke=INK, stroke_width=1.5)
    _el(legend, "circle", cx=x + 10, cy=row[0] - 4, r=TOKEN_R, fill=INK)
    _el(legend, "text", "place, dots = tokens", x=x + 26, y=row[0], class_="small")
    _el(legend, "rect", x=x + 7, y=row[1] - 14, width=BAR_W, height=20, fill=INK)
    _el(legend, "text", "transition", x=x + 26, y=row[1], class_="small")
    _el(legend, "path", d=f"M{_num(x)},{_num(row[2] - 4)} L{_num(x + 20)},{_num(row[2] - 4)}",
        stroke=INK, stroke_width=1.2, marker_end="url(#plcnet-arrow)")
    _el(legend, "text", "arc (number = weight)", x=x + 26, y=row[2], class_="small")
    _el(legend, "path", d=f"M{_num(x)},{_num(row[3] - 4)} L{_num(x + 20)},{_num(row[3] - 4)}",
        stroke=COMMAND_INK, stroke_width=1.2, stroke_dasharray="5 3",
        marker_end="url(#plcnet-arrow-command)")
    _el(legend, "text", "output arc to a machine (command)", x=x + 26, y=row[3], class_="small")
    # Column 2: the four gate arcs.
    gx = x + 210
    for kind, ry in zip(GateKind, row, strict=True):
        dash = {} if kind.internal else {"stroke_dasharray": "3 2"}
        _el(legend, "line", x1=gx, y1=ry - 4, x2=gx + 20, y2=ry - 4, stroke=GATE_INK,
            stroke_width=1.3, **dash)
        _gate_marker(legend, kind, gx + 23, ry - 4, legend=True)
        meaning = "allows when 1" if kind.permissive else "blocks when 1"
        _el(legend, "text", f"{kind.value} gate ({meaning})", x=gx + 32, y=ry, class_="small")
    # Column 3: highlight.
    hx = x + 460
    _el(legend, "rect", x=hx, y=row[0] - 14, width=BAR_W, height=20, fill=HIGHLIGHT)
    _el(legend, "rect", x=hx + 12, y=row[0] - 11, width=20, height=13, rx=3, fill=HIGHLIGHT)
    _el(legend, "text", "G", x=hx + 22, y=row[0] - 1, text_anchor="middle", class_="tag")
    _el(legend, "text", "tagged", x=hx + 38, y=row[0], class_="small")
    _el(legend, "text", "(global)", x=hx + 12, y=row[1], class_="small")
