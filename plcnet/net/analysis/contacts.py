"""Contacts on guard places, tallied apart from unsafeness.

A contact is a reachable marking where a transition has its inputs marked but a pure output
place is already marked, so axiom 1 blocks it. On most places that is a design error (the
standard rule would put a second token there: the net is not safe). A guard place is marked to
block on purpose, like a machine's busy place: a transition a marked guard blocks is the net
working as designed (whatever else is marked: the guard says "not now"), so the search counts it
here instead of reporting an overflow. A place that would overflow once the guard clears is found
in the marking where it is clear.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class GuardContact:
    """`count` distinct (marking, transition) pairs were blocked by guard place `place`; the first
    one found is firing `transition` at state `state` (indices into the compiled net and graph).
    """

    place: int
    state: int
    transition: int
    count: int


class ContactTally:
    """Adds up the contacts of each expanded chunk, in discovery order, per guard place."""

    def __init__(self, guards: np.ndarray) -> None:
        self.guards = np.flatnonzero(guards)  # guards: one bool per place
        self.count = np.zeros(len(self.guards), dtype=np.int64)
        self.first_state = np.full(len(self.guards), -1, dtype=np.int64)
        self.first_transition = np.full(len(self.guards), -1, dtype=np.int64)

    def add(
        self,
        first_id: int,
        contacts: tuple[np.ndarray, np.ndarray, np.ndarray],
        tokens: Callable[[np.ndarray], np.ndarray],
    ) -> None:
        """`contacts` as `Expansion.contacts`; rows are numbered from state `first_id`."""
        rows, transitions, hits = contacts
        by_guard = tokens(hits)[:, self.guards] > 0  # (pairs, guards)
        self.count += by_guard.sum(axis=0)
        for g in np.flatnonzero((self.first_state < 0) & by_guard.any(axis=0)):
            i = int(np.argmax(by_guard[:, g]))
            self.first_state[g] = first_id + int(rows[i])
            self.first_transition[g] = int(transitions[i])

    def finish(self) -> tuple[GuardContact, ...]:
        """The guard places that had contacts, in place order."""
        return tuple(
            GuardContact(int(self.guards[g]), int(self.first_state[g]), int(self.first_transition[g]),
                         int(self.count[g]))
            for g in np.flatnonzero(self.count)
        )
