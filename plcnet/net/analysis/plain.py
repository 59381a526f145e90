"""The plain breadth-first search: frozenset or tuple markings, a dict of visited states, one
Python loop per state.

It is the reference the vectorised search is checked against (same semantics, same discovery
order) and the baseline the benchmark measures it against. Not used by `analyse`.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

from plcnet.net.analysis.compiled import gates_contradict
from plcnet.net.model import Net, Semantics


@dataclass(frozen=True)
class PlainGraph:
    """Markings in discovery order (frozensets for safe nets, token tuples for P/T nets)."""

    markings: list
    edges: list[tuple[int, int, int]]  # (source state, transition index, target state)
    complete: bool

    @property
    def deadlocks(self) -> int:
        sources = {src for src, _, _ in self.edges}
        return sum(1 for i in range(len(self.markings)) if i not in sources)


def plain_reachability(net: Net, state_limit: int = 5_000_000) -> PlainGraph:
    """Breadth-first search of the reachability graph, gates free, one state at a time."""
    if net.semantics is Semantics.SAFE:
        return _safe_search(net, state_limit)
    return _pt_search(net, state_limit)


def _safe_search(net: Net, state_limit: int) -> PlainGraph:
    rules = [
        (
            frozenset(t.input_places),
            frozenset(t.output_places) - frozenset(t.input_places),
            frozenset(t.output_places),
        )
        for t in net.transitions
    ]
    live_rules = [
        (i, rule)
        for i, (rule, t) in enumerate(zip(rules, net.transitions, strict=True))
        if not gates_contradict(t)
    ]
    start = net.initial_marking
    visited = {start: 0}
    markings = [start]
    edges: list[tuple[int, int, int]] = []
    queue = deque([start])
    complete = True
    while queue:
        marking = queue.popleft()
        source = visited[marking]
        for i, (inputs, pure_outputs, outputs) in live_rules:
            if inputs <= marking and not (pure_outputs & marking):
                successor = (marking - inputs) | outputs
                target = visited.get(successor)
                if target is None:
                    if len(markings) >= state_limit:
                        complete = False
                        continue
                    target = visited[successor] = len(markings)
                    markings.append(successor)
                    queue.append(successor)
                edges.append((source, i, target))
        if not complete:
            break
    return PlainGraph(markings, edges, complete)


def _pt_search(net: Net, state_limit: int) -> PlainGraph:
    index = net.place_index
    rules = []
    for i, t in enumerate(net.transitions):
        if gates_contradict(t):
            continue
        delta = [0] * len(net.places)
        for arc in t.inputs:
            delta[index[arc.place]] -= arc.weight
        for arc in t.outputs:
            delta[index[arc.place]] += arc.weight
        needs = [(index[arc.place], arc.weight) for arc in t.inputs]
        changes = [(p, d) for p, d in enumerate(delta) if d]
        rules.append((i, needs, changes))
    start = tuple(p.tokens for p in net.places)
    visited = {start: 0}
    markings = [start]
    edges: list[tuple[int, int, int]] = []
    queue = deque([start])
    complete = True
    while queue:
        marking = queue.popleft()
        source = visited[marking]
        for i, needs, changes in rules:
            if all(marking[p] >= w for p, w in needs):
                successor = list(marking)
                for p, d in changes:
                    successor[p] += d
                successor = tuple(successor)
                target = visited.get(successor)
                if target is None:
                    if len(markings) >= state_limit:
                        complete = False
                        continue
                    target = visited[successor] = len(markings)
                    markings.append(successor)
                    queue.append(successor)
                edges.append((source, i, target))
        if not complete:
            break
    return PlainGraph(markings, edges, complete)
