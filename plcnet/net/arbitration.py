"""Conflict arbitration: one total order over a net's transitions, updated as rotation rules turn.

The engine's scan, `Engine.choose` and a coordinator all need the same decision, so it lives here
once. Every transition gets a rank (lower wins). Transitions in no rule keep their net declaration
position; the members of a rule form a block at the position of their earliest declared member and
are ordered inside it by the rule:

- ORDER: the rule's listed order;
- PRIORITY: `Transition.priority` highest first, ties by listed order;
- ROTATION: round robin, starting after the member that won last (initially the first listed).

A transition listed in several rules is governed by the first rule that lists it.

The arbiter numbers transitions by their initial rank (`order[k]` is the net declaration index of
transition number k), so while no rule rotates, a transition's number is its rank and the scan
sorts its candidates as plain ints. Rotation changes `rank`, a list indexed by number.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

from plcnet.net.model import Arbitration, Net


@dataclass
class _RotationBlock:
    """A ROTATION rule's members (transition indices, listed order) and its rank range."""

    members: tuple[int, ...]  # transition numbers, in the rule's listed order
    base: int
    last_winner: int = -1  # position in `members` of the last winner; -1 before any


class Arbiter:
    """The net's arbitration rules as ranks; the only state is each rotation's last winner."""

    def __init__(self, net: Net) -> None:
        index = net.transition_index
        governed: dict[int, int] = {}  # transition index -> rule number
        members: list[list[int]] = []
        for number, rule in enumerate(net.arbitration):
            block: list[int] = []
            for name in rule.transitions:
                j = index[name]
                if j not in governed:
                    governed[j] = number
                    block.append(j)
            members.append(block)

        units: list[tuple[int, list[int], int | None]] = []  # (position, ordered members, rule)
        for j in range(len(net.transitions)):
            if j not in governed:
                units.append((j, [j], None))
        for number, block in enumerate(members):
            if not block:
                continue
            rule = net.arbitration[number].rule
            if rule is Arbitration.PRIORITY:
                listed = {j: k for k, j in enumerate(block)}
                ordered = sorted(block, key=lambda j: (-net.transitions[j].priority, listed[j]))
            else:
                ordered = list(block)
            units.append((min(block), ordered, number if rule is Arbitration.ROTATION else None))
        units.sort(key=lambda unit: unit[0])

        self.order: tuple[int, ...] = tuple(j for _, ordered, _ in units for j in ordered)
        self.rank: list[int] = list(range(len(self.order)))
        self._blocks: list[_RotationBlock] = []
        self._block_of: dict[int, tuple[_RotationBlock, int]] = {}
        position = 0
        for _, ordered, rotation in units:
            if rotation is not None:
                block = _RotationBlock(tuple(range(position, position + len(ordered))), position)
                self._blocks.append(block)
                for k, number in enumerate(block.members):
                    self._block_of[number] = (block, k)
            position += len(ordered)

    @property
    def rotates(self) -> bool:
        """Whether any rule rotates (only then does firing change the ranks)."""
        return bool(self._blocks)

    def choose(self, candidates: Iterable[int]) -> int | None:
        """The winner among `candidates` (transition numbers), or None when there are none."""
        return min(candidates, key=self.rank.__getitem__, default=None)

    def fired(self, j: int) -> None:
        """Record that transition number `j` fired on its own: its rotation turns past it."""
        entry = self._block_of.get(j)
        if entry is not None:
            block, k = entry
            block.last_winner = k
            self._rerank(block)

    def scan_fired(self, fired: Iterable[int]) -> None:
        """Record one scan's firings, given in rank order.

        Each rotation turns past its *first* winner of the scan: when several non-conflicting
        members fire in one scan, turning past the last of them could let a member that loses the
        same conflict every scan wait forever; turning past the first cannot.
        """
        turned: set[int] = set()
        for j in fired:
            entry = self._block_of.get(j)
            if entry is not None and id(entry[0]) not in turned:
                turned.add(id(entry[0]))
                entry[0].last_winner = entry[1]
                self._rerank(entry[0])

    @property
    def winners(self) -> tuple[int, ...]:
        """Each rotation's last winner (its position in the rule), the arbiter's whole state."""
        return tuple(block.last_winner for block in self._blocks)

    def restore(self, winners: Iterable[int]) -> None:
        """Take back the state `winners` gave (a restarted controller's retained arbitration)."""
        winners = tuple(int(w) for w in winners)
        if len(winners) != len(self._blocks) or any(
            not -1 <= w < len(block.members) for w, block in zip(winners, self._blocks, strict=False)
        ):
            raise ValueError(f"arbitration state {list(winners)} does not fit the net's rotations")
        for block, winner in zip(self._blocks, winners, strict=True):
            block.last_winner = winner
            self._rerank(block)

    def _rerank(self, block: _RotationBlock) -> None:
        size = len(block.members)
        for k, j in enumerate(block.members):
            self.rank[j] = block.base + (k - block.last_winner - 1) % size
