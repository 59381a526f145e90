"""Every PNML file of the shared corpus gets a complete answer from the analysis, checked
against the plain search where that is quick, and its paths and invariants replayed."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

from plcnet.errors import InputError
from plcnet.net.analysis import Report, analyse
from plcnet.net.analysis.plain import plain_reachability
from plcnet.net.formats import load_net
from plcnet.net.model import Net


def _corpus() -> Path:
    """The copy of the public corpus in tests/data/pnml (PLCNET_PNML_CORPUS overrides)."""
    return Path(os.environ.get("PLCNET_PNML_CORPUS") or Path(__file__).parents[1] / "data" / "pnml")


CORPUS = _corpus()
FILES = sorted(CORPUS.glob("*/*.pnml"))
LARGE = {"Anderson-PT-05.pnml", "ResAllocation-PT-R003C010.pnml"}  # ~10^6 states each
needs_corpus = pytest.mark.skipif(not FILES, reason=f"no PNML corpus at {CORPUS}")


def fire(net: Net, marking: dict[str, int], name: str) -> dict[str, int]:
    """Standard P/T firing, for replaying reported paths independently of the search."""
    transition = net.transition(name)
    assert all(marking.get(a.place, 0) >= a.weight for a in transition.inputs), name
    after = dict(marking)
    for arc in transition.inputs:
        after[arc.place] -= arc.weight
    for arc in transition.outputs:
        after[arc.place] = after.get(arc.place, 0) + arc.weight
    return after


def enabled(net: Net, marking: dict[str, int]) -> list[str]:
    return [t.name for t in net.transitions if all(marking.get(a.place, 0) >= a.weight for a in t.inputs)]


def check_report(net: Net, report: Report) -> None:
    assert report.complete, report.notes
    graph = report.graph
    y = np.zeros((len(net.places), len(report.place_invariants or ())), dtype=np.float64)
    for k, inv in enumerate(report.place_invariants or ()):
        for name, w in inv.weights:
            y[net.place_index[name], k] = w
    values = np.array([inv.value for inv in report.place_invariants or ()], dtype=np.float64)
    bound = 0
    for lo in range(0, graph.states, 50_000):  # chunks: the token matrix of 10^6 states is big
        tokens = graph.tokens(np.arange(lo, min(lo + 50_000, graph.states)))
        bound = max(bound, int(tokens.max(initial=0)))
        assert np.array_equal(
            tokens.astype(np.float64) @ y, np.broadcast_to(values, (len(tokens), len(values)))
        )
    incidence = graph.compiled.incidence
    for inv in report.transition_invariants or ():
        x = np.zeros(len(net.transitions), dtype=np.int64)
        for name, w in inv.weights:
            x[net.transition_index[name]] = w
        assert not np.any(x @ incidence), inv
    assert report.bound == bound
    if report.deadlocks:
        marking = dict(net.initial_tokens)
        for step in report.deadlock_path:
            marking = fire(net, marking, step)
        assert enabled(net, marking) == []
    else:
        assert np.all(graph.out_degree > 0)
    if report.unsafe and report.unsafe.transition:
        marking = dict(net.initial_tokens)
        for step in (*report.unsafe.path, report.unsafe.transition):
            marking = fire(net, marking, step)
        assert marking[report.unsafe.place] >= 2
    elif report.unsafe:
        assert net.place(report.unsafe.place).tokens >= 2
    assert report.safe == (report.bound <= 1)
    if report.live:
        assert report.deadlocks == 0 and report.dead_transitions == ()


@needs_corpus
@pytest.mark.parametrize("path", [f for f in FILES if f.name not in LARGE], ids=lambda f: f.name)
def test_every_corpus_net_gets_a_checked_answer(path: Path) -> None:
    try:
        net = load_net(path)
    except InputError as exc:  # a clear refusal is an answer too
        assert str(path) in str(exc)
        return
    report = analyse(net, state_limit=200_000)
    check_report(net, report)
    if report.states <= 10_000:
        plain = plain_reachability(net)
        assert (report.states, report.edges, report.deadlocks) == (
            len(plain.markings), len(plain.edges), plain.deadlocks,
        )  # fmt: skip
    # Facts the corpus README states about its nets.
    if path.parent.name == "mcc":
        assert report.safe is True
    if path.name in ("smart_pns_net1_N2.pnml", "smart_pns_net1_N3.pnml", "samplePTnet.pnml"):
        assert report.safe is False


@needs_corpus
@pytest.mark.parametrize("name", sorted(LARGE))
def test_the_largest_corpus_nets_finish(name: str) -> None:
    path = CORPUS / "mcc" / name
    if not path.exists():
        pytest.skip(f"{name} not in the corpus")
    net = load_net(path)
    report = analyse(net, invariants=False)  # invariants are checked on the smaller nets
    check_report(net, report)
    assert report.safe is True and report.states > 500_000
