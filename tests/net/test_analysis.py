"""The analysis on the paper's net, worked out by hand, and on small nets made to fail one way."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from plcnet.errors import NetError
from plcnet.net.analysis import (
    StateLimitReached,
    add_capacity_place,
    analyse,
    is_conservative,
    place_invariants,
    reachable_markings,
    transition_invariants,
)
from plcnet.net.analysis.invariants import InvariantLimit, semiflows
from plcnet.net.formats import load_net
from plcnet.net.model import Arc, Gate, GateKind, Net, Place, Semantics, Transition


def net(
    arcs: dict[str, tuple[list, list]],
    marked: dict[str, int] | list[str],
    semantics: Semantics = Semantics.SAFE,
    gates: dict[str, tuple[Gate, ...]] | None = None,
    name: str = "n",
) -> Net:
    """Transitions as name -> (inputs, outputs); an entry is a place or (place, weight)."""

    def arc(entry) -> Arc:
        return Arc(entry[0], entry[1]) if isinstance(entry, tuple) else Arc(entry)

    tokens = dict.fromkeys(marked, 1) if isinstance(marked, list) else dict(marked)
    names: dict[str, None] = {}
    for ins, outs in arcs.values():
        for entry in (*ins, *outs):
            names[entry[0] if isinstance(entry, tuple) else entry] = None
    names.update(dict.fromkeys(tokens))
    places = [Place(p, tokens.get(p, 0)) for p in names]
    transitions = [
        Transition(t, tuple(arc(e) for e in ins), tuple(arc(e) for e in outs), (gates or {}).get(t, ()))
        for t, (ins, outs) in arcs.items()
    ]
    return Net.build(name, places, transitions, semantics=semantics)


def contradicting_gates(signal: str) -> tuple[Gate, ...]:
    return (Gate(signal, GateKind.INTERNAL_PERMISSIVE), Gate(signal, GateKind.EXTERNAL_INHIBITIVE))


TABLE1 = Path(__file__).parents[2] / "cells" / "paper" / "table1.yaml"

# Table 1: T1 6->1, T2 1,8->2,7, T3 2,7->3,6, T4 3,9->4,7, T5 4,7->5,8, T6 5->9, marking {6,8,9}.
# By hand, firing every enabled transition (paper's rule: inputs marked, outputs empty):
#   M0 {6,8,9}  -T1-> M1 {1,8,9}
#   M1 {1,8,9}  -T2-> M2 {2,7,9}
#   M2 {2,7,9}  -T3-> M3 {3,6,9}
#   M3 {3,6,9}  -T1-> M4 {1,3,9}   -T4-> M5 {4,6,7}
#   M4 {1,3,9}  -T4-> M6 {1,4,7}           (T2 waits for 8: MC busy)
#   M5 {4,6,7}  -T1-> M6 {1,4,7}   -T5-> M7 {5,6,8}
#   M6 {1,4,7}  -T5-> M8 {1,5,8}
#   M7 {5,6,8}  -T1-> M8 {1,5,8}   -T6-> M0
#   M8 {1,5,8}  -T2-> M9 {2,5,7}   -T6-> M1
#   M9 {2,5,7}  -T3-> M10 {3,5,6}  -T6-> M2
#   M10 {3,5,6} -T1-> M11 {1,3,5}  -T6-> M3
#   M11 {1,3,5} -T6-> M4
# 12 markings, 1+1+1+2+1+2+1+2+2+2+2+1 = 18 edges, every marking enables something (no
# deadlock), M0 is reached again from every marking (reversible, one strongly connected
# component holding all six transitions: live). No marking has a transition with its inputs
# marked and an output already marked, so the net is safe.
TABLE1_MARKINGS = {
    frozenset(m.split())
    for m in (
        "6 8 9", "1 8 9", "2 7 9", "3 6 9", "1 3 9", "4 6 7",
        "1 4 7", "5 6 8", "1 5 8", "2 5 7", "3 5 6", "1 3 5",
    )
}  # fmt: skip
# Place invariants (y·C = 0), read off the cell: CV1 holds one workpiece or is free (1+2+6),
# the MC is loading, processing, unloading or free (2+3+4+8), the robot is busy, or the MC is
# processing or free (3+7+8), CV2 (4+5+9), and the sum 1+5+6+7+9 = 2. Each is minimal.
TABLE1_P_INVARIANTS = {
    (frozenset(["1", "2", "6"]), 1),
    (frozenset(["2", "3", "4", "8"]), 1),
    (frozenset(["3", "7", "8"]), 1),
    (frozenset(["4", "5", "9"]), 1),
    (frozenset(["1", "5", "6", "7", "9"]), 2),
}


def test_table1_by_hand() -> None:
    table1 = load_net(TABLE1)
    report = analyse(table1)
    assert (report.places, report.transitions) == (9, 6)
    assert (report.states, report.edges) == (12, 18)
    assert report.complete and report.safe and report.unsafe is None
    assert report.deadlocks == 0 and report.deadlock_path is None
    assert report.live is True and report.reversible is True
    assert report.dead_transitions == ()
    assert set(reachable_markings(table1)) == TABLE1_MARKINGS
    found = {(inv.support, inv.value) for inv in report.place_invariants}
    assert found == TABLE1_P_INVARIANTS
    assert all(set(inv.as_dict().values()) == {1} for inv in report.place_invariants)
    # One production cycle fires each transition once and gives the initial marking back.
    assert [inv.as_dict() for inv in report.transition_invariants] == [dict.fromkeys("123456", 1)]
    assert report.passed
    json = report.to_json()
    assert json["states"] == 12 and json["live"] is True and len(json["place_invariants"]) == 5


def test_table1_resources_are_conserved() -> None:
    table1 = load_net(TABLE1)
    assert is_conservative(table1, ["3", "7", "8"])
    assert is_conservative(table1, {"1": 1, "5": 1, "6": 1, "7": 1, "9": 1})
    assert not is_conservative(table1, ["7"])
    assert not is_conservative(table1, ["6", "8", "9"])


def test_unsafe_net_reports_the_path_transition_and_place() -> None:
    # t1 a->b, t2 c->b from {a, c}: after t1, t2 has c marked but b already marked.
    unsafe = net({"t1": (["a"], ["b"]), "t2": (["c"], ["b"])}, ["a", "c"])
    report = analyse(unsafe)
    assert report.safe is False
    assert report.unsafe.path == ("t1",)
    assert (report.unsafe.transition, report.unsafe.place) == ("t2", "b")
    # Exploration goes on under the paper's rule: {a,c} -> {b,c} | {a,b}, both then stuck.
    assert report.states == 3 and report.deadlocks == 2
    assert not report.passed
    assert report.to_json()["unsafe"] == {"path": ["t1"], "transition": "t2", "place": "b"}


def test_deadlock_with_its_path() -> None:
    # a -t1-> b (stuck) or a -t2-> c -t3-> a.
    stuck = net({"t1": (["a"], ["b"]), "t2": (["a"], ["c"]), "t3": (["c"], ["a"])}, ["a"])
    report = analyse(stuck)
    assert report.states == 3 and report.edges == 3
    assert report.deadlocks == 1 and report.deadlock_path == ("t1",)
    assert report.live is False and report.reversible is False and report.safe is True


def test_not_live_not_reversible_without_deadlock() -> None:
    # a -t1-> b, then b and c alternate for ever: t1 never fires again, a never comes back.
    lasso = net({"t1": (["a"], ["b"]), "t2": (["b"], ["c"]), "t3": (["c"], ["b"])}, ["a"])
    report = analyse(lasso)
    assert report.deadlocks == 0 and report.dead_transitions == ()
    assert report.live is False and report.reversible is False
    assert report.graph.expanded == 3


def test_dead_transition_and_contradicting_gates() -> None:
    n = net(
        {"go": (["a"], ["b"]), "back": (["b"], ["a"]), "never": (["c"], ["a"]),
         "blocked": (["a"], ["d"])},
        ["a"],
        gates={"blocked": contradicting_gates("s"), "go": (Gate("s", GateKind.INTERNAL_INHIBITIVE),)},
    )  # fmt: skip
    report = analyse(n)
    assert report.dead_transitions == ("never", "blocked")
    assert report.states == 2 and report.live is False and report.reversible is True
    assert any("blocked" in note for note in report.notes)


def test_self_loop_place_stays_marked() -> None:
    # r is read by t1 (input and output): it must not block t1 and stays marked.
    loop = net({"t1": (["a", "r"], ["b", "r"]), "t2": (["b"], ["a"])}, ["a", "r"])
    report = analyse(loop)
    assert report.states == 2 and report.safe and report.live and report.reversible
    assert set(reachable_markings(loop)) == {frozenset("ar"), frozenset("br")}
    without = analyse(net({"t1": (["a", "r"], ["b", "r"]), "t2": (["b"], ["a"])}, ["a"]))
    assert without.states == 1 and without.deadlocks == 1 and without.dead_transitions == ("t1", "t2")


def test_source_and_sink_transitions() -> None:
    # Paper's rule: the source may fire only while a is empty, the sink empties a.
    n = net({"src": ([], ["a"]), "sink": (["a"], [])}, [])
    report = analyse(n)
    assert report.states == 2 and report.edges == 2
    assert report.live and report.reversible and report.deadlocks == 0
    # Once a is marked the source has all (no) inputs marked and a marked output: the standard
    # rule would put a second token in a, so this is not safe.
    assert report.safe is False
    assert (report.unsafe.path, report.unsafe.transition, report.unsafe.place) == (
        ("src",), "src", "a",
    )  # fmt: skip
    # With the sink the only way out of a, guarded by a, the source stays within one token.
    guarded = net({"src": (["free"], ["a"]), "sink": (["a"], ["free"])}, ["free"])
    assert analyse(guarded).passed


def test_pt_source_is_unbounded_and_the_state_limit_says_so() -> None:
    n = net({"src": ([], ["a"]), "sink": (["a", "b"], [])}, {"b": 0}, Semantics.PT)
    report = analyse(n, state_limit=300)  # the counts outgrow 8 bits on the way
    assert report.complete is False and report.states == 300
    assert report.safe is False and report.unsafe.path == ("src",)
    assert report.live is None and report.reversible is None and report.dead_transitions is None
    assert report.bound == 299
    assert any("state limit 300 reached" in note for note in report.notes)
    assert not report.passed
    with pytest.raises(StateLimitReached):
        list(reachable_markings(n, state_limit=10))


def test_pt_weights_by_hand() -> None:
    # t1 takes 2 from a and puts 1 in b; t2 takes b and puts 3 in a. From a=3:
    # {a3} -t1-> {a1,b1} -t2-> {a4} -t1-> {a2,b1} -t2-> {a5}... bounded by nothing? No: t2
    # needs b, which only t1 makes, and a grows by 1 per round: unbounded; so cap it with c.
    n = net(
        {"t1": ([("a", 2), "c"], ["b"]), "t2": (["b"], [("a", 2), "c"])},
        {"a": 3, "c": 1},
        Semantics.PT,
    )
    # {a3,c1} -t1-> {a1,b1} -t2-> {a3,c1}: two markings, a 3-token place from the start.
    report = analyse(n)
    assert (report.states, report.edges) == (2, 2)
    assert report.safe is False and report.unsafe.path == () and report.unsafe.place == "a"
    assert report.unsafe.transition is None and report.bound == 3
    assert report.live and report.reversible
    # 1·a + 2·b and b + c are place invariants; their sums are 3 and 1.
    found = {tuple(sorted(inv.as_dict().items())): inv.value for inv in report.place_invariants}
    assert found == {(("a", 1), ("b", 2)): 3, (("b", 1), ("c", 1)): 1}


def test_ordinary_pt_net_switches_to_counting_on_a_second_token() -> None:
    # {a,c} -t1-> {b,c} -t2-> {b:2}; {a,c} -t2-> {a,b} -t1-> {b:2}.
    n = net({"t1": (["a"], ["b"]), "t2": (["c"], ["b"])}, ["a", "c"], Semantics.PT)
    report = analyse(n)
    assert report.graph.encoding.name.startswith("counts")
    assert (report.states, report.edges, report.deadlocks) == (4, 4, 1)
    assert report.unsafe.path == ("t1",) and report.unsafe.transition == "t2"
    assert report.unsafe.place == "b" and report.bound == 2
    assert report.deadlock_path == ("t1", "t2")


def test_capacity_place_limits_a_subsystem() -> None:
    # gen keeps s marked and starts a run (a), mid moves it on (b), done ends it.
    n = net({"gen": (["s"], ["s", "a"]), "mid": (["a"], ["b"]), "done": (["b"], [])}, ["s"])
    assert frozenset("sab") in set(reachable_markings(n))  # two runs under way at once
    capped = add_capacity_place(n, "gen", "done")
    assert "cap_gen_done" in capped.place_index and len(capped.places) == 4
    markings = set(reachable_markings(capped))
    assert markings == {frozenset({"s", "cap_gen_done"}), frozenset("sa"), frozenset("sb")}
    report = analyse(capped)
    supports = {inv.support for inv in report.place_invariants}
    assert frozenset({"a", "b", "cap_gen_done"}) in supports
    assert report.live and report.safe
    assert is_conservative(capped, ["a", "b", "cap_gen_done"])
    with pytest.raises(NetError):
        add_capacity_place(n, "gen", "done", capacity=2)
    with pytest.raises(NetError):
        add_capacity_place(capped, "gen", "done")
    with pytest.raises(NetError):
        add_capacity_place(n, "gen", "nope")
    pt = add_capacity_place(
        net({"gen": (["s"], ["s", "a"]), "done": (["a"], [])}, ["s"], Semantics.PT),
        "gen", "done", capacity=2, name="slots",
    )  # fmt: skip
    assert analyse(pt).bound == 2 and analyse(pt).states == 3


def test_conservative_over_the_reachable_set_when_structure_does_not_prove_it() -> None:
    # `never` would change a+b, but c is never marked, so a+b is constant where it matters.
    n = net({"t1": (["a"], ["b"]), "t2": (["b"], ["a"]), "never": (["c"], ["a", "b"])}, ["a"])
    report = analyse(n)
    assert is_conservative(n, ["a", "b"], report)
    assert is_conservative(n, ["a", "b"])
    assert not is_conservative(n, ["a"], report)
    with pytest.raises(NetError):
        is_conservative(n, ["zz"])


def test_invariants_solve_their_equations_and_hold_on_every_reachable_marking() -> None:
    n = load_net(TABLE1)
    report = analyse(n)
    tokens = report.graph.tokens()
    index = n.place_index
    for inv in place_invariants(n):
        y = np.zeros(len(n.places), dtype=np.int64)
        for name, w in inv.weights:
            y[index[name]] = w
        assert set(tokens @ y) == {inv.value}
    incidence = report.graph.compiled.incidence
    for inv in transition_invariants(n):
        x = np.zeros(len(n.transitions), dtype=np.int64)
        for name, w in inv.weights:
            x[n.transition_index[name]] = w
        assert not np.any(x @ incidence)


def test_invariant_size_limit_is_reported() -> None:
    # Six rows gaining and six losing in both columns: 6 x 6 minimal combinations.
    matrix = np.array([[1] * 6 + [-1] * 6] * 2).T
    assert len(semiflows(matrix, 1000)) == 36
    with pytest.raises(InvariantLimit, match="exceed the limit of 10"):
        semiflows(matrix, 10)
    # Each t_i moves p_i into all six q_j: 11 candidate rows when the first column goes.
    big = net({f"t{i}": ([f"p{i}"], [f"q{j}" for j in range(6)]) for i in range(6)}, [])
    report = analyse(big, invariant_limit=3)
    assert report.place_invariants is None
    assert report.transition_invariants == ()  # no firing count reproduces a marking
    assert [note for note in report.notes if "not computed" in note] == [
        "place invariants: 11 candidate rows exceed the limit of 3 (1 of 6 columns eliminated);"
        " not computed"
    ]


# Two workpieces share a robot with a busy place: each start marks "busy", each end clears it.
BUSY_ARCS = {
    "start1": (["a1"], ["w1", "busy"]),
    "start2": (["a2"], ["w2", "busy"]),
    "end1": (["w1", "busy"], ["d1"]),
    "end2": (["w2", "busy"], ["d2"]),
}


def test_a_marked_guard_place_blocks_by_design_and_is_a_contact_not_unsafe() -> None:
    shared = net(BUSY_ARCS, ["a1", "a2"])
    plain = analyse(shared)
    assert plain.safe is False and plain.contacts == ()
    assert (plain.unsafe.path, plain.unsafe.transition, plain.unsafe.place) == (("start1",), "start2", "busy")
    guarded = analyse(shared, guards={"busy"})
    assert guarded.safe is True and guarded.unsafe is None
    # After start1, start2 waits for the robot, and after start2, start1 does: two contacts.
    (contact,) = guarded.contacts
    assert (contact.place, contact.transition, contact.path) == ("busy", "start2", ("start1",))
    assert contact.count == 2
    # Guards change the verdict, never the graph.
    assert (guarded.states, guarded.edges, guarded.deadlocks) == (plain.states, plain.edges, plain.deadlocks)
    assert guarded.to_json()["contacts"] == [
        {"place": "busy", "transition": "start2", "path": ["start1"], "count": 2}
    ]
    assert guarded.to_json()["safe"] is True and plain.to_json()["contacts"] == []


def test_a_contact_on_a_place_that_is_no_guard_is_still_unsafe() -> None:
    # Both starts also mark "x", which is no guard, and the ends leave it marked: once end1 has
    # cleared the guard, start2 would put a second token into x.
    arcs = dict(BUSY_ARCS, start1=(["a1"], ["w1", "busy", "x"]), start2=(["a2"], ["w2", "busy", "x"]))
    report = analyse(net(arcs, ["a1", "a2"]), guards={"busy"})
    assert report.safe is False and not report.passed
    assert (report.unsafe.path, report.unsafe.transition, report.unsafe.place) == (
        ("start1", "end1"), "start2", "x")
    assert [c.place for c in report.contacts] == ["busy"]  # before end1 the guard blocked it
    # Guarding a place that never blocks changes nothing: the busy contact is still unsafe.
    other = analyse(net(BUSY_ARCS, ["a1", "a2"]), guards={"d1"})
    assert other.safe is False and other.unsafe.place == "busy" and other.contacts == ()


def test_a_marked_guard_blocks_whatever_else_is_marked() -> None:
    # A source transition that starts a busy machine's run: a marked guard blocks it, and so does
    # its marked subtask place, which the guard covers (busy = run's places): a contact, not unsafe.
    arcs = {"start": ([], ["w", "busy"]), "end": (["w", "busy"], [])}
    report = analyse(net(arcs, []), guards={"busy"})
    assert report.safe is True and report.passed
    assert [(c.place, c.transition, c.path) for c in report.contacts] == [("busy", "start", ("start",))]
    assert analyse(net(arcs, [])).safe is False  # without the guard: the standard rule overflows


def test_a_guard_contact_does_not_hide_a_later_unsafe_firing() -> None:
    # The busy contact comes first (after start1); "y" overflows only after end1.
    arcs = dict(BUSY_ARCS, end1=(["w1", "busy"], ["d1", "y"]), late=(["d1"], ["y"]))
    report = analyse(net(arcs, ["a1", "a2"]), guards={"busy"})
    assert report.safe is False
    assert (report.unsafe.transition, report.unsafe.place) == ("late", "y")
    assert [c.place for c in report.contacts] == ["busy"]


def test_guards_must_be_places_of_a_safe_net() -> None:
    with pytest.raises(ValueError, match="'nowhere' is not a place"):
        analyse(net(BUSY_ARCS, ["a1", "a2"]), guards={"nowhere"})
    with pytest.raises(ValueError, match="P/T"):
        analyse(net(BUSY_ARCS, ["a1", "a2"], Semantics.PT), guards={"busy"})
