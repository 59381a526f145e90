"""PNML import from other tools' files, export, and the export -> import round trip."""

from __future__ import annotations

import os
import re
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from plcnet.errors import InputError
from plcnet.net.formats import load_net, save_net
from plcnet.net.formats.pnml import PNML_NAMESPACE, PTNET_TYPE, dump_pnml, load_pnml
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

CORPUS = Path(os.environ.get("PLCNET_PNML_CORPUS") or Path(__file__).parents[1] / "data" / "pnml")
CORPUS_FILES = sorted(CORPUS.glob("*/*.pnml"))
NS = {"p": PNML_NAMESPACE}

needs_corpus = pytest.mark.skipif(not CORPUS_FILES, reason=f"no PNML corpus at {CORPUS}")


def pnml(body: str, net_type: str = PTNET_TYPE, namespace: bool = True) -> str:
    xmlns = f' xmlns="{PNML_NAMESPACE}"' if namespace else ""
    head = f'<pnml{xmlns}>\n<net id="n" type="{net_type}">\n<page id="pg">\n'
    return f"{head}{body}\n</page>\n</net>\n</pnml>\n"


def error_of(text: str, file: str = "bad.pnml") -> str:
    with pytest.raises(InputError) as info:
        load_pnml(text, file)
    message = str(info.value)
    assert "\n" not in message
    assert message.startswith(f"{file}:")
    return message


# --- other tools' files -----------------------------------------------------------------------


@needs_corpus
def test_the_corpus_is_there() -> None:
    assert {p.parent.name for p in CORPUS_FILES} == {"mcc", "pnmlframework", "textbook"}
    assert len(CORPUS_FILES) >= 30


@needs_corpus
@pytest.mark.parametrize("path", CORPUS_FILES, ids=lambda p: f"{p.parent.name}/{p.stem}")
def test_every_corpus_file_imports_with_the_structure_the_xml_holds(path: Path) -> None:
    net = load_net(path)
    root = ET.parse(path).getroot()
    places = root.findall(".//p:place", NS)
    transitions = root.findall(".//p:transition", NS)
    arcs = root.findall(".//p:arc", NS)
    assert [p.name for p in net.places] == [e.get("id") for e in places]
    assert [t.name for t in net.transitions] == [e.get("id") for e in transitions]
    assert sum(len(t.inputs) + len(t.outputs) for t in net.transitions) == len(arcs)
    assert net.semantics is Semantics.PT
    total_weight = sum(
        int(a.findtext("p:inscription/p:text", "1", NS).strip() or 1) for a in arcs
    )
    assert sum(arc.weight for t in net.transitions for arc in (*t.inputs, *t.outputs)) == total_weight
    tokens = sum(int(e.findtext("p:initialMarking/p:text", "0", NS).strip() or 0) for e in places)
    assert sum(p.tokens for p in net.places) == tokens
    assert load_pnml(dump_pnml(net), "again.pnml") == net


@needs_corpus
def test_sample_pt_net_of_the_standard() -> None:
    net = load_net(CORPUS / "pnmlframework" / "samplePTnet.pnml")
    assert net.name == "n1"
    assert net.places == (Place("p1", 3, "ready"),)
    assert net.transitions == (Transition("t1", inputs=(Arc("p1", 2),)),)
    assert net.semantics is Semantics.PT


@needs_corpus
@pytest.mark.parametrize(
    ("file", "places", "transitions", "arcs"),
    [("Philosophers-PT-000005", 25, 25, 80), ("DrinkVendingMachine-PT-02", 24, 72, 440)],
)
def test_mcc_counts(file: str, places: int, transitions: int, arcs: int) -> None:
    net = load_net(CORPUS / "mcc" / f"{file}.pnml")
    text = (CORPUS / "mcc" / f"{file}.pnml").read_text()
    assert (len(net.places), len(net.transitions)) == (places, transitions)
    assert (text.count("<place "), text.count("<transition "), text.count("<arc ")) == (
        places,
        transitions,
        arcs,
    )
    assert sum(len(t.inputs) + len(t.outputs) for t in net.transitions) == arcs


@needs_corpus
def test_weights_above_one_survive_import() -> None:
    net = load_net(CORPUS / "mcc" / "DrinkVendingMachine-PT-02.pnml")
    assert not net.is_ordinary
    assert max(a.weight for t in net.transitions for a in (*t.inputs, *t.outputs)) > 1


@needs_corpus
def test_woped_labels_and_toolspecific_blocks() -> None:
    net = load_net(CORPUS / "pnmlframework" / "Client-Server-WoPeD.pnml")
    assert {p.name for p in net.places} == {f"p{i}" for i in range(1, 7)}
    assert net.initial_tokens == {"p3": 1, "p1": 1}
    assert all(p.label == "" for p in net.places)  # the <name> repeats the id


# --- reading PNML features ---------------------------------------------------------------------


def test_unnamespaced_document_reads_like_a_namespaced_one() -> None:
    body = """<place id="a"><name><text>start</text></name>
<initialMarking><text> 1 </text></initialMarking></place>
<transition id="t"/><arc id="x" source="a" target="t"/>"""
    assert load_pnml(pnml(body, namespace=False), "f") == load_pnml(pnml(body), "f")


def test_nested_pages_and_reference_nodes_are_flattened() -> None:
    text = f"""<?xml version="1.0"?>
<pnml xmlns="{PNML_NAMESPACE}"><net id="n" type="{PTNET_TYPE}">
  <page id="top">
    <place id="p"><initialMarking><text>2</text></initialMarking></place>
    <transition id="t"><name><text>go</text></name></transition>
    <page id="inner">
      <referencePlace id="rp" ref="p"/>
      <referencePlace id="rrp" ref="rp"/>
      <referenceTransition id="rt" ref="t"/>
      <place id="q"/>
      <page id="deeper">
        <arc id="a1" source="rrp" target="rt"><inscription><text>2</text></inscription></arc>
      </page>
      <arc id="a2" source="rt" target="q"/>
    </page>
  </page>
</net></pnml>"""
    net = load_pnml(text, "pages.pnml")
    assert [p.name for p in net.places] == ["p", "q"]
    assert net.transitions == (Transition("t", (Arc("p", 2),), (Arc("q"),), label="go"),)


def test_parallel_arcs_add_their_weights() -> None:
    body = """<place id="p"/><transition id="t"/>
<arc id="a1" source="p" target="t"/>
<arc id="a2" source="p" target="t"><inscription><text>2</text></inscription></arc>"""
    assert load_pnml(pnml(body), "f").transition("t").inputs == (Arc("p", 3),)


def test_graphics_and_foreign_toolspecific_are_ignored() -> None:
    body = """<place id="p"><graphics><position x="1" y="2"/></graphics>
<toolspecific tool="other" version="9"><anything><deep/></anything></toolspecific></place>
<transition id="t">
<toolspecific tool="WoPeD" version="1.0"><operator type="101" id="t"/></toolspecific></transition>
<arc id="a" source="t" target="p"><graphics/></arc>"""
    net = load_pnml(pnml(body), "f")
    assert net == Net.build("n", [Place("p")], [Transition("t", (), (Arc("p"),))], semantics=Semantics.PT)


# --- refusing bad files ------------------------------------------------------------------------


def test_arc_between_two_places_names_the_arc_and_line() -> None:
    body = '<place id="p"/>\n<place id="q"/>\n<arc id="bad" source="p" target="q"/>'
    message = error_of(pnml(body))
    assert message.startswith("bad.pnml:6:")
    assert "'bad'" in message and "two places" in message


def test_arc_between_two_transitions() -> None:
    message = error_of(pnml('<transition id="t"/><transition id="u"/>\n<arc id="tt" source="t" target="u"/>'))
    assert "bad.pnml:5:" in message and "two transitions" in message


def test_arc_to_unknown_node() -> None:
    message = error_of(pnml('<place id="p"/>\n<arc id="a7" source="p" target="ghost"/>'))
    assert message.startswith("bad.pnml:5:") and "'a7'" in message and "'ghost'" in message


def test_arc_from_dangling_reference() -> None:
    body = '<transition id="t"/>\n<referencePlace id="r" ref="nowhere"/>\n<arc id="a" source="r" target="t"/>'
    message = error_of(pnml(body))
    assert "'nowhere'" in message and "via r" in message


def test_non_integer_inscription() -> None:
    body = """<place id="p"/><transition id="t"/>
<arc id="w" source="p" target="t">
  <inscription><text>2.5</text></inscription></arc>"""
    message = error_of(pnml(body))
    assert message.startswith("bad.pnml:6:") and "'w'" in message and "'2.5'" in message


def test_zero_inscription_and_bad_marking() -> None:
    zero = """<place id="p"/><transition id="t"/>
<arc id="z" source="p" target="t"><inscription><text>0</text></inscription></arc>"""
    assert "weight 0" in error_of(pnml(zero))
    marking = '<place id="p">\n<initialMarking><text>many</text></initialMarking></place>'
    message = error_of(pnml(marking))
    assert message.startswith("bad.pnml:5:") and "'p'" in message and "'many'" in message


def test_several_nets_are_refused() -> None:
    one = f'<net id="a" type="{PTNET_TYPE}"><page id="x"/></net>'
    two = f'<net id="b" type="{PTNET_TYPE}"><page id="y"/></net>'
    message = error_of(f'<pnml xmlns="{PNML_NAMESPACE}">\n{one}\n{two}\n</pnml>')
    assert message.startswith("bad.pnml:3:") and "2 nets" in message


def test_colored_nets_are_refused() -> None:
    message = error_of(pnml('<place id="p"/>', net_type="http://www.pnml.org/version-2009/grammar/symmetricnet"))
    assert message.startswith("bad.pnml:2:") and "symmetricnet" in message and "P/T" in message
    hidden = '<place id="p"><hlinitialMarking><text>1</text></hlinitialMarking></place>'
    assert "colored" in error_of(pnml(hidden))


def test_duplicate_ids() -> None:
    assert "duplicate id 'p'" in error_of(pnml('<place id="p"/>\n<transition id="p"/>'))


def test_dtds_and_entities_are_refused() -> None:
    laughs = """<?xml version="1.0"?>
<!DOCTYPE pnml [<!ENTITY lol "lol"><!ENTITY lol2 "&lol;&lol;&lol;&lol;">]>
<pnml><net id="&lol2;" type="ptnet"/></pnml>"""
    assert "DTD" in error_of(laughs)
    external = '<?xml version="1.0"?>\n<!DOCTYPE pnml SYSTEM "file:///etc/passwd">\n<pnml/>'
    assert "DTD" in error_of(external)


def test_malformed_xml_and_wrong_documents() -> None:
    assert error_of("<pnml><net>").startswith("bad.pnml:1:")
    assert "the root element is <svg>" in error_of("<svg/>")
    assert "no <net>" in error_of("<pnml/>")


def test_the_command_line_reports_a_bad_file_in_one_line(tmp_path: Path, capsys) -> None:
    from plcnet.cli import main

    bad = tmp_path / "bad.pnml"
    bad.write_text(pnml('<place id="p"/>\n<place id="q"/>\n<arc id="pq" source="p" target="q"/>'))
    assert main(["tables", str(bad)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and f"{bad}:6:" in err and "'pq'" in err


@pytest.mark.parametrize("arc", [
    '<arc id="a" source="p" target="t" type="inhibitor"/>',
    '<arc id="a" source="p" target="t"><type value="reset"/></arc>',
])
def test_an_arc_that_is_not_a_pt_arc_is_refused_not_read_as_one(arc: str) -> None:
    """An inhibitor arc read as an input arc is a net that needs the token it must not have."""
    body = '<place id="p"/>\n<transition id="t"/>\n' + arc
    assert "arc 'a' is of type " in error_of(pnml(body)) and "ordinary P/T arcs only" in error_of(pnml(body))


@pytest.mark.parametrize(("body", "said"), [
    ('<place id="p"><initialMarking><text>3</text></initialMarking></place>\n<transition id="t"/>\n'
     '<arc id="a" source="p" target="t"/>',
     "place p holds 3 tokens: the Table 1 notation marks a place or not"),
    ('<place id="p"><initialMarking><text>1</text></initialMarking></place>\n<transition id="t"/>\n'
     '<arc id="a" source="p" target="t"><inscription><text>2</text></inscription></arc>',
     "transition t's arc with p weighs 2: the Table 1 notation has no arc weights"),
])
def test_tables_refuses_a_net_its_notation_cannot_hold(tmp_path: Path, capsys, body: str, said: str) -> None:
    """Printed without its weights or token counts the net would read back as another one (a P/T
    net with 14 states came back safe with 5)."""
    from plcnet.cli import main

    path = tmp_path / "pt.pnml"
    path.write_text(pnml(body))
    assert main(["tables", str(path)]) == 2
    captured = capsys.readouterr()
    assert captured.out == "" and captured.err == f"plcnet tables: {path}: {said}\n"


# --- export ------------------------------------------------------------------------------------


def paper_like_net() -> Net:
    places = [
        Place("1", 0, "carrying in", (Command.of("CV1", "carry_in", {"speed": 0.5}),)),
        Place("2", 0, "", (Command.of("R", "load", {"from": "S11", "to": "S32"}),)),
        Place("6", 1, "CV1 free"),
        Place("7", 0, "R busy"),
    ]
    transitions = [
        Transition("1", (Arc("6"),), (Arc("1"),), (Gate("CV1.part", GateKind.EXTERNAL_PERMISSIVE),)),
        Transition(
            "2",
            (Arc("1"),),
            (Arc("2"), Arc("7")),
            (Gate("MC.busy", GateKind.INTERNAL_INHIBITIVE), Gate("R.ready")),
            priority=2,
            label="start loading",
        ),
        Transition("3", (Arc("2"), Arc("7")), (Arc("6"),)),
    ]
    return Net.build("paper", places, transitions, [ConflictRule(("2", "3"), Arbitration.PRIORITY)])


def test_export_is_a_standard_pt_net() -> None:
    net = paper_like_net()
    root = ET.fromstring(dump_pnml(net))
    assert root.tag == f"{{{PNML_NAMESPACE}}}pnml"
    (net_el,) = root.findall("p:net", NS)
    assert net_el.get("type") == PTNET_TYPE
    ids = [e.get("id") for e in root.iter() if e.get("id") is not None]
    assert len(ids) == len(set(ids))
    assert all(re.fullmatch(r"[A-Za-z_][A-Za-z0-9_.-]*", i) for i in ids)
    kinds = {e.get("id"): e.tag.rpartition("}")[2] for e in root.iter() if e.get("id")}
    arcs = root.findall(".//p:arc", NS)
    assert len(arcs) == 8
    for arc in arcs:
        assert {kinds[arc.get("source")], kinds[arc.get("target")]} == {"place", "transition"}
    assert [e.findtext("p:name/p:text", None, NS) for e in root.findall(".//p:place", NS)] == [
        "carrying in", "2", "CV1 free", "R busy"
    ]


def test_export_without_our_blocks_is_the_same_pt_net() -> None:
    """What another tool sees (our toolspecific dropped) has the same places, arcs and tokens."""
    net = paper_like_net()
    root = ET.fromstring(dump_pnml(net))
    for parent in root.iter():
        for child in list(parent):
            if child.tag.endswith("toolspecific"):
                parent.remove(child)
    foreign = load_pnml(ET.tostring(root, "unicode"), "foreign.pnml")
    assert foreign.semantics is Semantics.PT
    assert [p.tokens for p in foreign.places] == [p.tokens for p in net.places]
    rename = {"p" + p.name: p.name for p in net.places}
    assert [
        ([rename[a.place] for a in t.inputs], [rename[a.place] for a in t.outputs])
        for t in foreign.transitions
    ] == [(list(t.input_places), list(t.output_places)) for t in net.transitions]
    assert foreign.transitions[1].label == "start loading"


def test_export_places_every_node_for_editors() -> None:
    root = ET.fromstring(dump_pnml(paper_like_net()))
    nodes = root.findall(".//p:place", NS) + root.findall(".//p:transition", NS)
    positions = [e.find("p:graphics/p:position", NS) for e in nodes]
    spots = {(int(p.get("x")), int(p.get("y"))) for p in positions}
    assert len(spots) == len(nodes) == 7 and all(x >= 0 and y >= 0 for x, y in spots)


def test_our_blocks_are_checked_against_the_model() -> None:
    text = dump_pnml(Net.build("n", [Place("a"), Place("b")], [Transition("t", (Arc("a"),), (Arc("b"),))]))
    weighted = text.replace(
        '<arc id="a-a-t" source="a" target="t" />',
        '<arc id="a-a-t" source="a" target="t"><inscription><text>2</text></inscription></arc>',
    )
    assert weighted != text
    message = error_of(weighted, "safe.pnml")
    assert re.match(r"safe\.pnml:\d+: transition t: arc weight 2 to 'a' in a safe net$", message)
    line = int(message.split(":")[1])
    assert '<transition id="t">' in weighted.splitlines()[line - 1]
    assert "version '7'" in error_of(text.replace('version="1"', 'version="7"'))
    rule = '<arbitration><member transition="zz"/></arbitration>'
    unknown = text.replace('semantics="safe" />', f'semantics="safe" />{rule}')
    assert "unknown transition 'zz'" in error_of(unknown)


def test_save_net_and_load_net_round_trip_a_file(tmp_path: Path) -> None:
    net = paper_like_net()
    save_net(net, tmp_path / "paper.pnml")
    assert load_net(tmp_path / "paper.pnml") == net


def test_export_refuses_characters_xml_cannot_carry() -> None:
    net = Net.build("n", [Place("p", label="bell\x07")], [])
    with pytest.raises(InputError, match="XML cannot carry"):
        dump_pnml(net)


# --- round trip over random nets ---------------------------------------------------------------

XML_TEXT = st.text(
    st.characters(blacklist_categories=("Cs", "Cc"), blacklist_characters="\ufffe\uffff")
    | st.sampled_from("\t\n\r <>&\"'"),
    max_size=12,
)
NAMES = st.text(st.sampled_from("abcXYZ019_-. <&é"), min_size=1, max_size=6)
PARAM_VALUES = st.recursive(
    st.none()
    | st.booleans()
    | st.integers(-(10**12), 10**12)
    | st.floats(allow_nan=False)
    | XML_TEXT,
    lambda children: st.lists(children, max_size=3) | st.dictionaries(XML_TEXT, children, max_size=3),
    max_leaves=6,
)
COMMANDS = st.builds(
    lambda machine, code, params: Command(machine, code, tuple(params.items())),
    XML_TEXT,
    XML_TEXT,
    st.dictionaries(XML_TEXT, PARAM_VALUES, max_size=3),
)
GATES = st.builds(Gate, XML_TEXT.filter(bool), st.sampled_from(list(GateKind)))


@st.composite
def random_nets(draw: st.DrawFn) -> Net:
    semantics = draw(st.sampled_from(list(Semantics)))
    safe = semantics is Semantics.SAFE
    place_names = draw(st.lists(NAMES, min_size=1, max_size=8, unique=True))
    places = [
        Place(
            name,
            draw(st.integers(0, 1 if safe else 4)),
            draw(XML_TEXT),
            tuple(draw(st.lists(COMMANDS, max_size=2))),
        )
        for name in place_names
    ]
    weights = st.just(1) if safe else st.integers(1, 5)
    transitions = []
    for name in draw(st.lists(NAMES, max_size=8, unique=True)):
        inputs = draw(st.lists(st.sampled_from(place_names), max_size=3, unique=True))
        outputs = draw(st.lists(st.sampled_from(place_names), max_size=3, unique=True))
        transitions.append(
            Transition(
                name,
                tuple(Arc(p, draw(weights)) for p in inputs),
                tuple(Arc(p, draw(weights)) for p in outputs),
                tuple(draw(st.lists(GATES, max_size=3))),
                draw(st.integers(-3, 3)),
                draw(XML_TEXT),
            )
        )
    names = [t.name for t in transitions]
    rules = []
    if names:
        for members in draw(st.lists(st.lists(st.sampled_from(names), min_size=1, max_size=4), max_size=3)):
            rules.append(ConflictRule(tuple(members), draw(st.sampled_from(list(Arbitration)))))
    return Net.build(draw(NAMES), places, transitions, rules, semantics, draw(XML_TEXT))


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(random_nets())
def test_export_then_import_gives_an_equal_net(net: Net) -> None:
    text = dump_pnml(net)
    ET.fromstring(text)  # well-formed for any XML parser, not just ours
    assert load_pnml(text, "random.pnml") == net
