"""The engine against the paper's axioms (§2), its Table 2 sequence and the scan semantics."""

from __future__ import annotations

from pathlib import Path

import pytest

from plcnet.errors import EngineError, NetError
from plcnet.net.engine import Engine, Firing
from plcnet.net.formats import load_net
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

PAPER_NET = Path(__file__).resolve().parents[2] / "cells" / "paper" / "table1.yaml"
PAPER_SEQUENCE = ["1", "2", "3", "1", "4", "5", "2", "6"]


def net_of(
    transitions: dict[str, tuple[str, str] | Transition],
    marked: str = "",
    places: str = "",
    rules: tuple[ConflictRule, ...] = (),
    commands: dict[str, tuple[Command, ...]] | None = None,
) -> Net:
    """A small safe net: transitions as ("in places", "out places") strings of one-letter places."""
    built = []
    for name, spec in transitions.items():
        if isinstance(spec, Transition):
            built.append(spec)
        else:
            ins, outs = spec
            built.append(Transition(name, tuple(map(Arc, ins)), tuple(map(Arc, outs))))
    names = dict.fromkeys(places)
    for t in built:
        names.update(dict.fromkeys(p for p in (*t.input_places, *t.output_places)))
    commands = commands or {}
    return Net.build(
        "test",
        [Place(p, 1 if p in marked else 0, commands=commands.get(p, ())) for p in names],
        built,
        rules,
    )


def gated(name: str, ins: str, outs: str, *gates: Gate, priority: int = 0) -> Transition:
    return Transition(name, tuple(map(Arc, ins)), tuple(map(Arc, outs)), gates, priority)


# -- the paper's Table 1 / Table 2 -----------------------------------------------------------


def test_paper_sequence_reaches_the_markings_the_axioms_give():
    """Table 1 (`t: out,-in`) with initial marking {6,8,9} (CV1 free, MC free, CV2 free):

    1: 1,-6       takes 6, marks 1      {6,8,9}   -> {1,8,9}
    2: 2,-1,7,-8  takes 1,8, marks 2,7  {1,8,9}   -> {2,7,9}
    3: -2,3,6,-7  takes 2,7, marks 3,6  {2,7,9}   -> {3,6,9}
    1             takes 6, marks 1      {3,6,9}   -> {1,3,9}
    4: -3,4,7,-9  takes 3,9, marks 4,7  {1,3,9}   -> {1,4,7}
    5: -4,5,-7,8  takes 4,7, marks 5,8  {1,4,7}   -> {1,5,8}
    2             takes 1,8, marks 2,7  {1,5,8}   -> {2,5,7}
    6: -5,9       takes 5, marks 9      {2,5,7}   -> {2,7,9}

    Each step is enabled: its inputs are marked and its outputs empty in the marking before it.
    The paper's Table 2 prints the resource columns 6-9 differently (e.g. 6 still marked after
    transition 1 took it), which no firing rule of its own §2 produces; the operation places 1-5
    agree with it.
    """
    engine = Engine(load_net(PAPER_NET))
    assert engine.marking == {"6", "8", "9"}
    markings = [engine.fire(name).marking for name in PAPER_SEQUENCE]
    assert markings == [
        {"1", "8", "9"},
        {"2", "7", "9"},
        {"3", "6", "9"},
        {"1", "3", "9"},
        {"1", "4", "7"},
        {"1", "5", "8"},
        {"2", "5", "7"},
        {"2", "7", "9"},
    ]
    operations = [m & {"1", "2", "3", "4", "5"} for m in markings]
    assert operations == [{"1"}, {"2"}, {"3"}, {"1", "3"}, {"1", "4"}, {"1", "5"}, {"2", "5"}, {"2"}]
    assert engine.marking == markings[-1]


def test_paper_transition_one_cannot_fire_twice_in_a_row():
    engine = Engine(load_net(PAPER_NET))
    engine.fire("1")
    with pytest.raises(EngineError) as caught:
        engine.fire("1")
    message = str(caught.value)
    assert "'1'" in message and "{1,8,9}" in message
    assert "output place '1' is marked" in message and "input place '6' is empty" in message


# -- axiom 1: places -------------------------------------------------------------------------


def test_enabled_needs_every_input_marked():
    engine = Engine(net_of({"t": ("ab", "c")}, marked="a"))
    assert engine.enabled == frozenset()
    engine.put("b")
    assert engine.enabled == {"t"}


def test_marked_output_place_blocks():
    engine = Engine(net_of({"t": ("a", "b")}, marked="ab"))
    assert not engine.is_enabled("t")
    assert engine.why_not("t") == ("output place 'b' is marked",)
    engine.take("b")
    assert engine.is_enabled("t")


def test_firing_empties_inputs_and_marks_outputs():
    commands = {"c": (Command.of("R", "move", {"to": "S32"}),), "d": (Command.of("MC", "clamp"),)}
    engine = Engine(net_of({"t": ("ab", "dc")}, marked="ab", commands=commands))
    firing = engine.fire("t")
    assert engine.marking == {"c", "d"}
    expected = Firing(
        "t", ("a", "b"), ("d", "c"), commands["d"] + commands["c"], engine.marking_bits, ("a", "b", "d", "c")
    )
    assert firing == expected
    assert firing.emptied == ("a", "b")
    assert firing.marked == ("d", "c")  # net place order: d was declared before c
    assert firing.commands == commands["d"] + commands["c"]
    assert firing.marking == {"c", "d"}


def test_source_transition_needs_only_its_outputs_empty():
    engine = Engine(net_of({"src": ("", "a"), "use": ("a", "")}))
    assert engine.enabled == {"src"}
    assert engine.fire("src").emptied == ()
    assert engine.enabled == {"use"}
    assert not engine.is_enabled("src")


def test_sink_transition_consumes_and_marks_nothing():
    engine = Engine(net_of({"sink": ("ab", "")}, marked="ab"))
    firing = engine.fire("sink")
    assert firing.marked == () and firing.commands == ()
    assert engine.marking == frozenset()
    assert engine.enabled == frozenset()


def test_self_loop_place_must_be_marked_and_stays_marked():
    engine = Engine(net_of({"t": ("ab", "bc")}, marked="a"))
    assert not engine.is_enabled("t")
    assert engine.why_not("t") == ("self-loop place 'b' is empty",)
    engine.put("b")
    assert engine.is_enabled("t")  # b is an output too, but marked: the empty rule skips it
    firing = engine.fire("t")
    assert engine.marking == {"b", "c"}
    assert firing.emptied == ("a",) and firing.marked == ("c",)


def test_pure_self_loop_stays_enabled():
    engine = Engine(net_of({"read": ("a", "a")}, marked="a"))
    engine.fire("read")
    assert engine.marking == {"a"}
    assert engine.is_fireable("read")


# -- axioms 1 and 2: gates -------------------------------------------------------------------


@pytest.mark.parametrize(
    ("kind", "stopping", "enabling"),
    [
        (GateKind.INTERNAL_PERMISSIVE, False, True),
        (GateKind.INTERNAL_INHIBITIVE, True, True),
        (GateKind.EXTERNAL_PERMISSIVE, False, False),
        (GateKind.EXTERNAL_INHIBITIVE, True, False),
    ],
)
def test_each_gate_kind(kind: GateKind, stopping: bool, enabling: bool):
    """Internal gates decide enabling (axiom 1), external ones only firing (axiom 2)."""
    engine = Engine(net_of({"t": gated("t", "a", "b", Gate("s", kind))}, marked="a"), {"s": stopping})
    assert engine.is_enabled("t") is not enabling
    assert not engine.is_fireable("t")
    with pytest.raises(EngineError, match=f"{kind.value} gate 's' reads {int(stopping)}"):
        engine.fire("t")
    assert engine.set_signal("s", not stopping) == {"t"}
    assert engine.is_enabled("t") and engine.is_fireable("t")
    assert engine.set_signal("s", stopping) == {"t"}
    assert engine.is_enabled("t") is not enabling
    assert not engine.is_fireable("t")


def test_unset_signals_read_zero():
    net = net_of(
        {
            "p": gated("p", "a", "b", Gate("x", GateKind.INTERNAL_PERMISSIVE)),
            "i": gated("i", "c", "d", Gate("x", GateKind.INTERNAL_INHIBITIVE)),
        },
        marked="ac",
    )
    engine = Engine(net)
    assert engine.signal("x") is False
    assert engine.fireable == {"i"}


def test_set_signal_re_evaluates_only_the_gated_transitions():
    net = net_of(
        {
            "t1": gated("t1", "a", "b", Gate("go", GateKind.EXTERNAL_PERMISSIVE)),
            "t2": gated("t2", "c", "d", Gate("stop", GateKind.INTERNAL_INHIBITIVE)),
            "t3": ("e", "f"),
        },
        marked="ace",
    )
    engine = Engine(net)
    assert engine.fireable == {"t2", "t3"}
    assert engine.set_signal("go", True) == {"t1"}
    assert engine.set_signal("go", True) == frozenset()  # no change, nothing re-evaluated
    assert engine.set_signal("unrelated", True) == frozenset()
    assert engine.set_signals({"go": False, "stop": True}) == {"t1", "t2"}
    assert engine.fireable == {"t3"}
    assert engine.enabled == {"t1", "t3"}


def test_two_gates_of_one_signal_count_separately():
    both = gated(
        "t",
        "a",
        "b",
        Gate("s", GateKind.INTERNAL_PERMISSIVE),
        Gate("s", GateKind.EXTERNAL_INHIBITIVE),
    )
    engine = Engine(net_of({"t": both}, marked="a"))
    assert not engine.is_enabled("t")
    engine.set_signal("s", True)
    assert engine.is_enabled("t") and not engine.is_fireable("t")


def test_gates_free_ignores_every_gate():
    t = gated("t", "a", "b", Gate("s", GateKind.INTERNAL_PERMISSIVE), Gate("j", GateKind.EXTERNAL_INHIBITIVE))
    engine = Engine(net_of({"t": t}, marked="a"), {"j": True}, gates_free=True)
    assert engine.fireable == {"t"}
    assert engine.set_signal("s", True) == frozenset()
    assert engine.signal("s") is True
    engine.fire("t")


# -- external marking changes and refusals ---------------------------------------------------


def test_put_in_a_marked_place_names_the_place():
    engine = Engine(net_of({"t": ("a", "b")}, marked="a"))
    with pytest.raises(EngineError, match=r"'a'.*never holds two tokens in a place"):
        engine.put("a")
    assert engine.marking == {"a"}


def test_put_and_take_return_the_transitions_touching_the_place():
    engine = Engine(net_of({"t": ("a", "b"), "u": ("b", "c"), "v": ("c", "d")}, marked="a"))
    assert engine.put("b") == {"t", "u"}
    assert engine.fireable == frozenset({"u"})
    assert engine.take("a") == {"t"}
    with pytest.raises(EngineError, match="'a' holds no token"):
        engine.take("a")
    with pytest.raises(NetError, match="unknown place 'zz'"):
        engine.put("zz")


def test_unknown_transition_is_a_net_error():
    engine = Engine(net_of({"t": ("a", "b")}, marked="a"))
    with pytest.raises(NetError, match="unknown transition 'x'"):
        engine.fire("x")
    with pytest.raises(NetError, match="unknown transition 'x'"):
        engine.scan(exclude=["x"])


def test_pt_net_is_refused():
    net = Net.build(
        "pt",
        [Place("a", 2), Place("b")],
        [Transition("t", (Arc("a", 2),), (Arc("b"),))],
        semantics=Semantics.PT,
    )
    with pytest.raises(NetError, match="safe nets only"):
        Engine(net)


# -- arbitration -----------------------------------------------------------------------------


def shared_input(rule: Arbitration | None, priorities: dict[str, int] | None = None) -> Net:
    """Three transitions competing for the token in r, each returning it via its own place.

    Each has an internal permissive gate `<name>.ok`, so a test can take one out of the game.
    """
    priorities = priorities or {}
    transitions = {
        name: gated(name, "r", name.upper(), Gate(f"{name}.ok"), priority=priorities.get(name, 0))
        for name in ("x", "y", "z")
    }
    transitions.update({f"{n}_back": (n.upper(), "r") for n in ("x", "y", "z")})
    rules = () if rule is None else (ConflictRule(("z", "x", "y"), rule),)
    return net_of(transitions, marked="r", rules=rules)


def players(net: Net) -> Engine:
    return Engine(net, {signal: True for signal in net.signals})


def winners(engine: Engine, rounds: int) -> list[str]:
    """Who takes r in each round (a scan that takes it, then a scan that gives it back)."""
    won = []
    for _ in range(rounds):
        (taken,) = engine.scan()
        won.append(taken.transition)
        (back,) = engine.scan()
        assert back.transition == f"{taken.transition}_back"
    return won


def test_without_rules_declaration_order_wins():
    engine = players(shared_input(None))
    assert engine.choose(["z", "y", "x"]) == "x"
    assert winners(engine, 3) == ["x", "x", "x"]


def test_order_rule_uses_the_listed_order():
    engine = players(shared_input(Arbitration.ORDER))
    assert engine.choose(["x", "y", "z"]) == "z"
    assert engine.choose(["y", "x"]) == "x"
    assert winners(engine, 3) == ["z", "z", "z"]


def test_priority_rule_prefers_the_highest_then_the_listed_order():
    engine = players(shared_input(Arbitration.PRIORITY, {"y": 5, "x": 1}))
    assert engine.choose(["x", "y", "z"]) == "y"
    assert engine.choose(["x", "z"]) == "x"
    engine = players(shared_input(Arbitration.PRIORITY))  # all equal: listed order
    assert engine.choose(["x", "y", "z"]) == "z"


def test_rotation_rule_is_fair_round_robin():
    engine = players(shared_input(Arbitration.ROTATION))
    assert winners(engine, 7) == ["z", "x", "y", "z", "x", "y", "z"]


def test_rotation_turns_past_a_transition_fired_by_hand():
    engine = players(shared_input(Arbitration.ROTATION))
    engine.fire("x")
    engine.fire("x_back")
    assert engine.choose(["x", "y", "z"]) == "y"
    assert winners(engine, 2) == ["y", "z"]


def test_rotation_skips_members_that_are_not_fireable():
    engine = players(shared_input(Arbitration.ROTATION))
    engine.set_signal("y.ok", False)
    assert winners(engine, 4) == ["z", "x", "z", "x"]


def test_rotation_stays_fair_when_several_members_fire_in_one_scan():
    # a and b compete for r; c is in the same rule but independent, so it fires with either.
    net = net_of(
        {
            "a": ("r", "A"),
            "b": ("r", "B"),
            "c": ("s", "C"),
            "A_": ("A", "r"),
            "B_": ("B", "r"),
            "C_": ("C", "s"),
        },
        marked="rs",
        rules=(ConflictRule(("a", "b", "c"), Arbitration.ROTATION),),
    )
    engine = Engine(net)
    taken = []
    for _ in range(6):
        fired = {f.transition for f in engine.scan()}
        taken += sorted(fired & {"a", "b"})
        engine.scan()
    assert taken.count("a") >= 2 and taken.count("b") >= 2


def test_choose_of_nothing_is_none():
    assert players(shared_input(None)).choose([]) is None


# -- scan ------------------------------------------------------------------------------------


def test_scan_fires_a_maximal_set_that_shares_no_place():
    # a feeds t1 and t2 (conflict), b feeds t3 (independent), c feeds t4 which shares d with t3.
    net = net_of({"t1": ("a", "e"), "t2": ("a", "f"), "t3": ("b", "d"), "t4": ("c", "d")}, marked="abc")
    engine = Engine(net)
    firings = engine.scan()
    assert [f.transition for f in firings] == ["t1", "t3"]
    assert engine.marking == {"c", "d", "e"}
    assert firings[0].marking == {"b", "c", "e"}  # the interleaving: t1 first, then t3
    assert firings[1].marking == engine.marking


def test_a_token_moves_one_step_per_scan():
    engine = Engine(net_of({"t1": ("a", "b"), "t2": ("b", "c"), "t3": ("c", "d")}, marked="a"))
    steps = [[f.transition for f in engine.scan()] for _ in range(4)]
    assert steps == [["t1"], ["t2"], ["t3"], []]


def test_scan_evaluates_on_the_marking_at_its_start():
    # t2 would be enabled once t1 empties b; it must wait for the next scan.
    engine = Engine(net_of({"t1": ("b", "x"), "t2": ("a", "b")}, marked="ab"))
    assert [f.transition for f in engine.scan()] == ["t1"]
    assert [f.transition for f in engine.scan()] == ["t2"]


def test_scan_exclude_keeps_transitions_from_firing_but_not_their_places():
    engine = Engine(net_of({"g": ("a", "b"), "loc": ("a", "c"), "other": ("d", "e")}, marked="ad"))
    assert [f.transition for f in engine.scan(exclude=["g"])] == ["loc", "other"]


def test_scan_reserved_holds_the_places_of_a_waiting_transition():
    engine = Engine(net_of({"g": ("a", "b"), "loc": ("a", "c"), "other": ("d", "e")}, marked="ad"))
    assert [f.transition for f in engine.scan(reserved=["g"])] == ["other"]
    assert engine.marking == {"a", "e"}
    assert engine.fireable == {"g", "loc"}


def test_scan_respects_gates_and_changes_only_by_firing():
    net = net_of({"t": gated("t", "a", "b", Gate("go", GateKind.EXTERNAL_PERMISSIVE))}, marked="a")
    engine = Engine(net)
    assert engine.scan() == []
    engine.set_signal("go", True)
    assert [f.transition for f in engine.scan()] == ["t"]


def test_scan_is_deterministic():
    net = load_net(PAPER_NET)
    runs = []
    for _ in range(2):
        engine = Engine(net)
        runs.append([[f.transition for f in engine.scan()] for _ in range(12)])
    assert runs[0] == runs[1]
    assert any(runs[0])


def test_a_promised_part_fires_on_its_places_whatever_its_gates_read_now():
    """A reserved part of a global transition: the gate moved after the report, the places did not."""
    engine = Engine(net_of({"t": gated("t", "a", "b", Gate("s", GateKind.EXTERNAL_PERMISSIVE))}, marked="a"),
                    {"s": False})
    assert not engine.is_fireable("t")
    firing = engine.fire_promised("t")
    assert (firing.emptied, firing.marked, engine.marking) == (("a",), ("b",), frozenset({"b"}))
    lost = r"promised part 't' lost its places: empty \['a'\], marked \['b'\]"
    with pytest.raises(EngineError, match=lost):
        engine.fire_promised("t")


def test_an_engine_restored_from_marking_and_arbitration_goes_on_as_the_original():
    """A restarted controller's engine: the retained marking and rotation state, nothing else,
    give the same firings from there on as the engine that kept running."""
    original = players(shared_input(Arbitration.ROTATION))
    winners(original, 2)
    original.scan()  # z holds the token: mid-round
    restored = players(shared_input(Arbitration.ROTATION))
    restored.restore(original.marking, original.arbitration_state)
    assert restored.marking == original.marking
    assert restored.enabled == original.enabled and restored.fireable == original.fireable
    later = [f.transition for _ in range(9) for f in original.scan()]
    assert [f.transition for _ in range(9) for f in restored.scan()] == later


def test_a_restored_arbitration_state_must_fit_the_net():
    engine = players(shared_input(Arbitration.ROTATION))
    with pytest.raises(ValueError, match="does not fit"):
        engine.restore(engine.marking, (7,))
    with pytest.raises(ValueError, match="does not fit"):
        engine.restore(engine.marking, ())
    with pytest.raises(NetError, match="unknown place"):
        engine.restore(["nowhere"], engine.arbitration_state)
