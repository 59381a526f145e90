"""A layered (Sugiyama-style) left-to-right layout of a directed graph, without graphviz.

Steps: break cycles with a topological order that starts at the given roots (for a net: the
initially marked places), assign longest-path layers, put dummy nodes on
edges that span several layers, order each layer by barycenters (down and up sweeps, keeping the
order with the fewest crossings), then place nodes vertically near the mean of their neighbours
with no overlap (isotonic regression on the order). Deterministic: the same graph gives the same
picture. Nodes are any hashable keys; the renderer supplies their sizes as `Extent`s.
"""

from __future__ import annotations

from bisect import bisect_right
from collections import deque
from collections.abc import Hashable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from itertools import pairwise

Key = Hashable
Point = tuple[float, float]


@dataclass(frozen=True)
class Extent:
    """A node's room around its anchor point: full width, height above and below the anchor."""

    width: float
    above: float
    below: float


@dataclass(frozen=True)
class Layout:
    """Anchor positions, one polyline per input edge (through its dummy points), overall size."""

    positions: Mapping[Key, Point]
    routes: tuple[tuple[Point, ...], ...]
    layers: Mapping[Key, int]
    width: float
    height: float


@dataclass(frozen=True)
class _Dummy:
    """A bend point of a long edge, one per layer it crosses."""

    edge: int
    step: int


def layered_layout(
    nodes: Sequence[Key],
    edges: Sequence[tuple[Key, Key]],
    extents: Mapping[Key, Extent],
    roots: Iterable[Key] = (),
    attached: Mapping[Key, Key] | None = None,
    layer_gap: float = 56.0,
    node_gap: float = 22.0,
    margin: float = 20.0,
    sweeps: int = 12,
) -> Layout:
    """Lay out `nodes` left to right; `attached` nodes sit right below their anchor node."""
    attached = dict(attached or {})
    free = [n for n in nodes if n not in attached]
    inner = [i for i, (u, v) in enumerate(edges) if u not in attached and v not in attached and u != v]
    dag = _break_cycles(free, [edges[i] for i in inner], roots)
    layer = _longest_path_layers(free, dag)
    chains, layer_of = _add_dummies(dag, layer)
    order = _order_layers(free, chains, layer_of, sweeps)
    anchored: dict[Key, list[Key]] = {}
    for node in nodes:
        if node in attached:
            anchored.setdefault(attached[node], []).append(node)
    slot = _slot_extents(free, anchored, extents, node_gap)
    xs = _layer_x(order, slot, layer_gap, margin)
    ys = _place_vertically(order, chains, slot, node_gap)
    points: dict[Key, Point] = {}  # every row member, dummies included
    for index, row in enumerate(order):
        for node in row:
            points[node] = (xs[index], ys[node])
    for anchor, children in anchored.items():
        x, y = points[anchor]
        offset = extents[anchor].below
        for child in children:
            offset += node_gap * 0.6 + extents[child].above
            points[child] = (x, y + offset)
            offset += extents[child].below
    members = [n for row in order for n in row]
    top = min((points[n][1] - _room(n, slot).above for n in members), default=0.0)
    shift = margin - top
    points = {n: (x, y + shift) for n, (x, y) in points.items()}
    routes = []
    chain_of = {inner[k]: chain for k, chain in chains.items()}
    for index, (u, v) in enumerate(edges):
        chain = chain_of.get(index)
        middle = [points[d] for d in chain[1:-1]] if chain else []
        if chain and chain[0] != u:
            middle.reverse()
        routes.append((points[u], *middle, points[v]))
    positions = {n: points[n] for n in nodes}
    right = max((x + extents[n].width / 2 for n, (x, _) in positions.items()), default=0.0)
    bottom = max((points[n][1] + _room(n, slot).below for n in members), default=0.0)
    layers = {n: layer_of[n] for n in free}
    layers.update({n: layer_of[attached[n]] for n in attached if attached[n] in layer_of})
    return Layout(positions, tuple(routes), layers, right + margin, bottom + margin)


def _break_cycles(
    nodes: Sequence[Key], edges: Sequence[tuple[Key, Key]], roots: Iterable[Key]
) -> list[tuple[int, Key, Key]]:
    """Edges as (index, tail, head), each pointing forward in a topological order with cycles broken.

    The order starts at the roots (a net's marked places) and takes a node once all its
    predecessors are taken; when every remaining node still waits for one, it takes the node with
    the most outgoing minus incoming remaining edges (Eades, Lin and Smyth). A transition then
    comes after all of its input places, and only arcs that close a cycle point backwards.
    """
    successors: dict[Key, list[Key]] = {n: [] for n in nodes}
    predecessors: dict[Key, list[Key]] = {n: [] for n in nodes}
    waiting = dict.fromkeys(nodes, 0)  # incoming edges from nodes not yet taken
    outgoing = dict.fromkeys(nodes, 0)  # outgoing edges to nodes not yet taken
    for u, v in edges:
        successors[u].append(v)
        predecessors[v].append(u)
        waiting[v] += 1
        outgoing[u] += 1
    known = set(nodes)
    ready: deque[Key] = deque(r for r in roots if r in known)
    ready.extend(n for n in nodes if waiting[n] == 0)
    rank: dict[Key, int] = {}
    remaining = list(nodes)
    while len(rank) < len(nodes):
        if ready:
            node = ready.popleft()
            if node in rank:
                continue
        else:
            remaining = [n for n in remaining if n not in rank]
            node = max(remaining, key=lambda n: outgoing[n] - waiting[n])
        rank[node] = len(rank)
        for child in successors[node]:
            waiting[child] -= 1
            if child not in rank and waiting[child] == 0:
                ready.append(child)
        for parent in predecessors[node]:
            outgoing[parent] -= 1
    return [(i, u, v) if rank[u] < rank[v] else (i, v, u) for i, (u, v) in enumerate(edges)]


def _longest_path_layers(nodes: Sequence[Key], dag: list[tuple[int, Key, Key]]) -> dict[Key, int]:
    successors: dict[Key, list[Key]] = {n: [] for n in nodes}
    predecessors: dict[Key, list[Key]] = {n: [] for n in nodes}
    for _, u, v in dag:
        successors[u].append(v)
        predecessors[v].append(u)
    remaining = {n: len(predecessors[n]) for n in nodes}
    ready = [n for n in nodes if remaining[n] == 0]
    topo: list[Key] = []
    while ready:
        node = ready.pop(0)
        topo.append(node)
        for child in successors[node]:
            remaining[child] -= 1
            if remaining[child] == 0:
                ready.append(child)
    layer = dict.fromkeys(nodes, 0)
    for node in topo:
        for child in successors[node]:
            layer[child] = max(layer[child], layer[node] + 1)
    for node in reversed(topo):  # pull sources next to what they feed
        if not predecessors[node] and successors[node]:
            layer[node] = min(layer[c] for c in successors[node]) - 1
    return layer


def _add_dummies(
    dag: list[tuple[int, Key, Key]], layer: dict[Key, int]
) -> tuple[dict[int, list[Key]], dict[Key, int]]:
    """Each edge as a chain of nodes one layer apart, tail to head in layer order."""
    layer_of: dict[Key, int] = dict(layer)
    chains: dict[int, list[Key]] = {}
    for index, u, v in dag:
        chain: list[Key] = [u]
        for step in range(1, layer[v] - layer[u]):
            dummy = _Dummy(index, step)
            layer_of[dummy] = layer[u] + step
            chain.append(dummy)
        chain.append(v)
        chains[index] = chain
    return chains, layer_of


def _order_layers(
    nodes: Sequence[Key], chains: dict[int, list[Key]], layer_of: dict[Key, int], sweeps: int
) -> list[list[Key]]:
    """Rows of nodes per layer, ordered to keep edge crossings few."""
    depth = max(layer_of.values(), default=-1) + 1
    rows: list[list[Key]] = [[] for _ in range(depth)]
    seen: set[Key] = set()
    for node in nodes:  # first order: the nodes' own order, dummies after their chains' tails
        rows[layer_of[node]].append(node)
        seen.add(node)
    for chain in chains.values():
        for node in chain[1:-1]:
            if node not in seen:
                rows[layer_of[node]].append(node)
                seen.add(node)
    up: dict[Key, list[Key]] = {n: [] for n in layer_of}
    down: dict[Key, list[Key]] = {n: [] for n in layer_of}
    for chain in chains.values():
        for a, b in pairwise(chain):
            down[a].append(b)
            up[b].append(a)
    best = [list(r) for r in rows]
    best_crossings = _crossings(rows, down)
    for sweep in range(sweeps):
        downward = sweep % 2 == 0
        indices = range(1, depth) if downward else range(depth - 2, -1, -1)
        for i in indices:
            reference = rows[i - 1] if downward else rows[i + 1]
            neighbours = up if downward else down
            position = {n: k for k, n in enumerate(reference)}
            rows[i] = _by_barycenter(rows[i], neighbours, position)
        crossings = _crossings(rows, down)
        if crossings < best_crossings:
            best, best_crossings = [list(r) for r in rows], crossings
        if best_crossings == 0:
            break
    return best


def _by_barycenter(row: list[Key], neighbours: dict[Key, list[Key]], position: dict[Key, int]) -> list[Key]:
    keyed = []
    for k, node in enumerate(row):
        linked = [position[n] for n in neighbours[node] if n in position]
        keyed.append((sum(linked) / len(linked) if linked else float(k), k, node))
    keyed.sort(key=lambda item: (item[0], item[1]))
    return [node for _, _, node in keyed]


def _crossings(rows: list[list[Key]], down: dict[Key, list[Key]]) -> int:
    """Edge crossings between adjacent layers, counted as inversions (n log n per layer pair)."""
    total = 0
    for upper, lower in pairwise(rows):
        position = {n: k for k, n in enumerate(lower)}
        targets = [t for node in upper for t in sorted(position[x] for x in down[node])]
        seen: list[int] = []
        for t in reversed(targets):
            total += bisect_right(seen, t - 1) if seen else 0
            seen.insert(bisect_right(seen, t), t)
    return total


def _slot_extents(
    nodes: Sequence[Key], anchored: dict[Key, list[Key]], extents: Mapping[Key, Extent], gap: float
) -> dict[Key, Extent]:
    """Each free node's room including the nodes attached below it; dummies take a thin slot."""
    slot: dict[Key, Extent] = {}
    for node in nodes:
        extent = extents[node]
        below = extent.below
        width = extent.width
        for child in anchored.get(node, ()):
            child_extent = extents[child]
            below += gap * 0.6 + child_extent.above + child_extent.below
            width = max(width, child_extent.width)
        slot[node] = Extent(width, extent.above, below)
    return slot


def _layer_x(order: list[list[Key]], slot: dict[Key, Extent], gap: float, margin: float) -> list[float]:
    widths = [max((slot[n].width for n in row if n in slot), default=0.0) for row in order]
    xs: list[float] = []
    x = margin
    for index, width in enumerate(widths):
        x += width / 2 if index == 0 else (widths[index - 1] + width) / 2 + gap
        xs.append(x)
    return xs


def _room(node: Key, slot: dict[Key, Extent]) -> Extent:
    return slot.get(node, Extent(0.0, 3.0, 3.0))


def _gap(a: Key, b: Key, slot: dict[Key, Extent], gap: float) -> float:
    """Space between row neighbours: bend points of long edges may run close together."""
    dummies = (a not in slot) + (b not in slot)
    return gap if dummies == 0 else gap / 2 if dummies == 1 else 4.0


def _place_vertically(
    order: list[list[Key]], chains: dict[int, list[Key]], slot: dict[Key, Extent], gap: float
) -> dict[Key, float]:
    """y of each node: stacked in row order, then pulled toward its neighbours' mean."""
    neighbours: dict[Key, list[Key]] = {n: [] for row in order for n in row}
    for chain in chains.values():
        for a, b in pairwise(chain):
            neighbours[a].append(b)
            neighbours[b].append(a)
    y: dict[Key, float] = {}
    heights = []
    for row in order:
        cursor = 0.0
        for k, node in enumerate(row):
            room = _room(node, slot)
            if k == 0:
                cursor += room.above
            else:
                previous = row[k - 1]
                cursor += _room(previous, slot).below + _gap(previous, node, slot, gap) + room.above
            y[node] = cursor
        heights.append(cursor + (_room(row[-1], slot).below if row else 0.0))
    tallest = max(heights, default=0.0)
    for row, height in zip(order, heights, strict=True):
        for node in row:
            y[node] += (tallest - height) / 2
    for _ in range(6):
        for row in order:
            wanted = []
            for node in row:
                linked = neighbours[node]
                wanted.append(sum(y[n] for n in linked) / len(linked) if linked else y[node])
            for node, value in zip(row, _no_overlap(row, wanted, slot, gap), strict=True):
                y[node] = value
    return y


def _no_overlap(row: list[Key], wanted: list[float], slot: dict[Key, Extent], gap: float) -> list[float]:
    """The closest positions (least squares) to `wanted` that keep the row's order and spacing."""
    offsets = [0.0]
    for a, b in pairwise(row):
        offsets.append(offsets[-1] + _room(a, slot).below + _gap(a, b, slot, gap) + _room(b, slot).above)
    targets = [w - o for w, o in zip(wanted, offsets, strict=True)]
    blocks: list[list[float]] = []  # [mean, count]
    for value in targets:
        blocks.append([value, 1])
        while len(blocks) > 1 and blocks[-2][0] > blocks[-1][0]:
            mean, count = blocks.pop()
            previous = blocks[-1]
            total = previous[1] + count
            previous[0] = (previous[0] * previous[1] + mean * count) / total
            previous[1] = total
    fitted: list[float] = []
    for mean, count in blocks:
        fitted.extend([mean] * int(count))
    return [f + o for f, o in zip(fitted, offsets, strict=True)]
