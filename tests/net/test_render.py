"""Net pictures: the layered layout, the SVG drawing and the DOT text."""

from __future__ import annotations

import itertools
import xml.etree.ElementTree as ET
from pathlib import Path

from hypothesis import given, settings
from hypothesis import strategies as st

from plcnet.net.formats import load_net
from plcnet.net.model import Arc, Command, Gate, GateKind, Net, Place, Semantics, Transition
from plcnet.net.render import render_dot, render_svg
from plcnet.net.render.layout import Extent, layered_layout
from plcnet.net.render.svg import GATE_INK, HIGHLIGHT

ROOT = Path(__file__).resolve().parents[2]
SVG = "{http://www.w3.org/2000/svg}"


def table1() -> Net:
    return load_net(ROOT / "cells" / "paper" / "table1.yaml")


def gated_net() -> Net:
    places = [
        Place("idle", 1, "waiting"),
        Place("busy", 0, "", (Command.of("R", "move", {"target": "S32"}), Command.of("MC", "clamp"))),
        Place("stock", 7),
        Place("pair", 3),
    ]
    transitions = [
        Transition(
            "go",
            (Arc("idle"),),
            (Arc("busy"),),
            tuple(Gate(f"s_{kind.name.lower()}", kind) for kind in GateKind),
        ),
        Transition("back", (Arc("busy"),), (Arc("idle"),), (Gate("R.done", GateKind.EXTERNAL_PERMISSIVE),)),
        Transition("take", (Arc("stock", 2), Arc("pair")), (Arc("pair"),)),
    ]
    return Net.build("gated", places, transitions, semantics=Semantics.PT)


def parse_svg(text: str) -> ET.Element:
    root = ET.fromstring(text)
    assert root.tag == f"{SVG}svg"
    return root


def groups(root: ET.Element, cls: str) -> list[ET.Element]:
    return [g for g in root.iter(f"{SVG}g") if g.get("class") == cls]


def classes(element: ET.Element) -> set[str]:
    return set((element.get("class") or "").split())


# --- layout ------------------------------------------------------------------------------------


def test_a_chain_runs_left_to_right() -> None:
    nodes = list("abcde")
    edges = list(itertools.pairwise(nodes))
    layout = layered_layout(nodes, edges, dict.fromkeys(nodes, Extent(20, 10, 10)), roots=["a"])
    xs = [layout.positions[n][0] for n in nodes]
    assert xs == sorted(xs) and len(set(xs)) == 5
    assert [layout.layers[n] for n in nodes] == [0, 1, 2, 3, 4]


def test_a_cycle_is_broken_at_the_edge_back_to_the_root() -> None:
    nodes = ["p", "t", "q", "u"]
    edges = [("p", "t"), ("t", "q"), ("q", "u"), ("u", "p")]
    layout = layered_layout(nodes, edges, dict.fromkeys(nodes, Extent(20, 10, 10)), roots=["p"])
    assert [layout.layers[n] for n in nodes] == [0, 1, 2, 3]
    back = layout.routes[3]
    assert back[0] == layout.positions["u"] and back[-1] == layout.positions["p"]
    assert len(back) == 4  # two bend points, in the layers it crosses on the way back
    assert [x for x, _ in back] == [layout.positions[n][0] for n in ("u", "q", "t", "p")]


def test_ordering_removes_an_avoidable_crossing() -> None:
    nodes = ["a", "b", "c", "d"]
    edges = [("a", "d"), ("b", "c")]
    layout = layered_layout(nodes, edges, dict.fromkeys(nodes, Extent(20, 10, 10)), roots=["a", "b"])
    y = {n: layout.positions[n][1] for n in nodes}
    assert (y["a"] < y["b"]) == (y["d"] < y["c"])


def test_attached_nodes_sit_below_their_anchor() -> None:
    nodes = ["p", "t", "box"]
    extents = {"p": Extent(30, 15, 15), "t": Extent(10, 17, 17), "box": Extent(80, 11, 11)}
    layout = layered_layout(nodes, [("p", "t"), ("p", "box")], extents, roots=["p"], attached={"box": "p"})
    (px, py), (bx, by) = layout.positions["p"], layout.positions["box"]
    assert bx == px and by >= py + 15 + 11
    assert layout.routes[1] == (layout.positions["p"], layout.positions["box"])


def boxes_overlap(a: tuple[float, float, Extent], b: tuple[float, float, Extent]) -> bool:
    (ax, ay, ea), (bx, by, eb) = a, b
    apart_x = abs(ax - bx) >= (ea.width + eb.width) / 2
    apart_y = ay + ea.below <= by - eb.above or by + eb.below <= ay - ea.above
    return not (apart_x or apart_y)


@settings(max_examples=40, deadline=None)
@given(
    st.integers(2, 25).flatmap(
        lambda n: st.tuples(
            st.just(n),
            st.lists(st.tuples(st.integers(0, n - 1), st.integers(0, n - 1)), max_size=3 * n),
            st.lists(
                st.tuples(st.integers(8, 90), st.integers(4, 40), st.integers(4, 40)), min_size=n, max_size=n
            ),
        )
    )
)
def test_nodes_never_overlap_and_routes_join_their_ends(case) -> None:
    count, pairs, sizes = case
    nodes = list(range(count))
    edges = [(u, v) for u, v in pairs if u != v]
    extents = {n: Extent(*size) for n, size in zip(nodes, sizes, strict=True)}
    layout = layered_layout(nodes, edges, extents, roots=[0])
    placed = [(*layout.positions[n], extents[n]) for n in nodes]
    for a, b in itertools.combinations(placed, 2):
        assert not boxes_overlap(a, b)
    for (u, v), route in zip(edges, layout.routes, strict=True):
        assert route[0] == layout.positions[u] and route[-1] == layout.positions[v]
        xs = [x for x, _ in route]
        assert xs == sorted(xs) or xs == sorted(xs, reverse=True)  # no zigzag through layers
    for n in nodes:
        x, y = layout.positions[n]
        assert x - extents[n].width / 2 >= 0 and x + extents[n].width / 2 <= layout.width
        assert y - extents[n].above >= 0 and y + extents[n].below <= layout.height


# --- SVG ---------------------------------------------------------------------------------------


def test_svg_of_table1_has_one_element_per_place_and_transition() -> None:
    net = table1()
    root = parse_svg(render_svg(net))
    places, transitions = groups(root, "place"), groups(root, "transition")
    assert [g.get("data-name") for g in places] == [p.name for p in net.places]
    assert [g.get("data-name") for g in transitions] == [t.name for t in net.transitions]
    arcs = [p for p in root.iter(f"{SVG}path") if p.get("class") == "arc"]
    assert len(arcs) == sum(len(t.inputs) + len(t.outputs) for t in net.transitions)
    assert all(a.get("marker-end") == "url(#plcnet-arrow)" for a in arcs)
    tokens = {g.get("data-name"): len([c for c in g if c.get("class") == "token"]) for g in places}
    assert tokens == {p.name: p.tokens for p in net.places}


def test_tokens_weights_and_big_markings() -> None:
    root = parse_svg(render_svg(gated_net()))
    by_name = {g.get("data-name"): g for g in groups(root, "place")}
    assert [c.get("class") for c in by_name["pair"]].count("token") == 3
    assert [c.get("class") for c in by_name["stock"]].count("token") == 0
    assert "7" in [t.text for t in by_name["stock"].iter(f"{SVG}text")]
    weights = [t.text for t in root.iter(f"{SVG}text") if "weight" in classes(t)]
    assert weights == ["2"]


def test_gate_arcs_are_drawn_by_kind() -> None:
    root = parse_svg(render_svg(gated_net()))
    go = next(g for g in groups(root, "transition") if g.get("data-name") == "go")
    gates = [g for g in go.iter(f"{SVG}g") if "gate" in classes(g)]
    assert [g.get("data-signal") for g in gates] == [f"s_{k.name.lower()}" for k in GateKind]
    for gate, kind in zip(gates, GateKind, strict=True):
        assert kind.value in classes(gate)
        (end,) = [c for c in gate if c.get("class") == "gate-end"]
        assert end.get("fill") == (GATE_INK if kind.permissive else "#ffffff")
        (line,) = gate.iter(f"{SVG}line")
        assert (line.get("stroke-dasharray") is None) == kind.internal
        assert any(t.text == gate.get("data-signal") for t in gate.iter(f"{SVG}text"))


def test_output_arcs_go_to_machine_boxes() -> None:
    root = parse_svg(render_svg(gated_net()))
    boxes = groups(root, "command")
    assert [(b.get("data-name"), b.get("data-machine")) for b in boxes] == [("busy", "R"), ("busy", "MC")]
    texts = [t.text for b in boxes for t in b.iter(f"{SVG}text")]
    assert texts == ["R: move(target=S32)", "MC: clamp"]
    output_arcs = [p for p in root.iter(f"{SVG}path") if p.get("class") == "output-arc"]
    assert len(output_arcs) == 2 and all(p.get("stroke-dasharray") for p in output_arcs)


def test_highlight_and_title_and_legend() -> None:
    root = parse_svg(render_svg(table1(), highlight={"2": "G1", "5": "G4"}, title="Cell <A & B>"))
    tagged = {g.get("data-name"): g for g in groups(root, "transition") if g.get("data-highlight")}
    assert {n: g.get("data-highlight") for n, g in tagged.items()} == {"2": "G1", "5": "G4"}
    for group in tagged.values():
        bar = next(r for r in group.iter(f"{SVG}rect") if r.get("class") == "bar")
        assert bar.get("fill") == HIGHLIGHT
    plain = next(g for g in groups(root, "transition") if g.get("data-name") == "1")
    assert next(r for r in plain.iter(f"{SVG}rect") if r.get("class") == "bar").get("fill") != HIGHLIGHT
    assert root.findtext(f"{SVG}title") == "Cell <A & B>"
    assert "permissive" in root.findtext(f"{SVG}desc") and "inhibitive" in root.findtext(f"{SVG}desc")
    legend_text = " ".join(t.text or "" for g in groups(root, "legend") for t in g.iter(f"{SVG}text"))
    for kind in GateKind:
        assert kind.value in legend_text
    assert "output arc" in legend_text


def test_awkward_names_stay_well_formed() -> None:
    net = Net.build(
        'odd "<&>"',
        [Place("p<1>", 1, "a & b\x07"), Place("q\"'", 0, "", (Command.of("M&", "c<", {"x": "<y>"}),))],
        [Transition("t&", (Arc("p<1>"),), (Arc("q\"'"),), (Gate("s<", GateKind.EXTERNAL_INHIBITIVE),))],
    )
    root = parse_svg(render_svg(net, highlight={"t&": "G<9>"}, title="x\x00y"))
    assert [g.get("data-name") for g in groups(root, "place")] == ["p<1>", "q\"'"]
    assert render_svg(net) == render_svg(net)  # deterministic


def test_a_hundred_node_ring_stays_a_readable_size() -> None:
    net = ring_net(50)
    root = parse_svg(render_svg(net))
    assert len(groups(root, "place")) == 50 and len(groups(root, "transition")) == 50
    width, height = float(root.get("width")), float(root.get("height"))
    assert width < 5000 and height < 5000


def ring_net(size: int) -> Net:
    """Philosophers-like: a ring of processes, each sharing a resource place with the next."""
    places = [Place(f"p{i}", 1 if i % 2 == 0 else 0) for i in range(size)]
    transitions = [
        Transition(f"t{i}", (Arc(f"p{i}"), Arc(f"p{(i + 2) % size}")), (Arc(f"p{(i + 1) % size}"),))
        for i in range(size)
    ]
    return Net.build("ring", places, transitions, semantics=Semantics.PT)


# --- DOT ---------------------------------------------------------------------------------------


def test_dot_text_names_every_node_and_arc() -> None:
    net = gated_net()
    text = render_dot(net, highlight={"back": "G2"}, title="gated")
    assert text.startswith("//") and 'digraph "gated" {' in text and text.rstrip().endswith("}")
    assert "rankdir=LR;" in text and 'label="gated"' in text
    for place in net.places:
        assert f'"p:{place.name}" [shape=circle' in text
    for transition in net.transitions:
        assert f'"t:{transition.name}" [shape=box' in text
    assert '"p:stock" -> "t:take" [label=2];' in text
    assert '"p:pair" -> "t:take";' in text and '"t:take" -> "p:pair";' in text
    assert '"s:s_internal_permissive" -> "t:go" [arrowhead=dot, style=solid' in text
    assert '"s:s_internal_inhibitive" -> "t:go" [arrowhead=odot, style=solid' in text
    assert '"s:s_external_permissive" -> "t:go" [arrowhead=dot, style=dashed' in text
    assert '"s:s_external_inhibitive" -> "t:go" [arrowhead=odot, style=dashed' in text
    assert 'label="R: move(target=S32)"' in text and '"p:busy" -> "c:busy:0" [style=dashed' in text
    assert 'xlabel="back\\n[G2]"' in text
    assert "\u25cf\u25cf\u25cf" in text  # three tokens in "pair"
    assert text.count(" -> ") == 7 + 5 + 2  # arcs, gates, output arcs


def test_dot_quotes_awkward_names() -> None:
    net = Net.build("n", [Place('a"b\\c', label="two\nlines")], [])
    text = render_dot(net)
    assert '"p:a\\"b\\\\c"' in text and 'xlabel="a\\"b\\\\c\\ntwo\\nlines"' in text


def test_a_place_that_is_input_and_output_gets_two_separate_curves() -> None:
    root = parse_svg(render_svg(gated_net()))
    arcs = [p.get("d") for p in root.iter(f"{SVG}path") if p.get("class") == "arc"]
    curved = [d for d in arcs if d.count(" C") == 1]  # one bent segment; long arcs have several
    assert len(curved) == 2 and curved[0] != curved[1]  # pair -> take and take -> pair
    starts = {d.split(" ")[0] for d in curved}
    assert len(starts) == 2
