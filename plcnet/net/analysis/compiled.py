"""A net turned into arrays once, so every analysis reads the same numbers.

Gates are free inputs during analysis: any signal may take any value, so a gate never restricts
the reachability graph, except that a transition whose gates contradict each other on one signal
(one needs it 1, another 0) can never fire and is left out of the exploration.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from plcnet.net.model import Net, Semantics, Transition


def gates_contradict(transition: Transition) -> bool:
    """True when no value of some signal satisfies every gate of the transition on it."""
    needs: dict[str, set[bool]] = {}
    for gate in transition.gates:
        needs.setdefault(gate.signal, set()).add(gate.kind.permissive)
    return any(len(values) > 1 for values in needs.values())


@dataclass(frozen=True, eq=False)
class CompiledNet:
    """Pre/post weights as dense (transitions x places) integer matrices plus names."""

    net: Net
    pre: np.ndarray  # (T, P) int64: tokens a firing takes
    post: np.ndarray  # (T, P) int64: tokens a firing puts
    initial: np.ndarray  # (P,) int64
    fireable: np.ndarray  # (T,) bool: gates not contradictory

    @staticmethod
    def of(net: Net) -> CompiledNet:
        index = net.place_index
        n_t, n_p = len(net.transitions), len(net.places)
        pre = np.zeros((n_t, n_p), dtype=np.int64)
        post = np.zeros((n_t, n_p), dtype=np.int64)
        for i, transition in enumerate(net.transitions):
            for arc in transition.inputs:
                pre[i, index[arc.place]] += arc.weight
            for arc in transition.outputs:
                post[i, index[arc.place]] += arc.weight
        initial = np.array([p.tokens for p in net.places], dtype=np.int64)
        fireable = np.array([not gates_contradict(t) for t in net.transitions], dtype=bool)
        return CompiledNet(net, pre, post, initial, fireable)

    @property
    def safe_semantics(self) -> bool:
        return self.net.semantics is Semantics.SAFE

    @property
    def n_places(self) -> int:
        return len(self.net.places)

    @property
    def n_transitions(self) -> int:
        return len(self.net.transitions)

    @property
    def incidence(self) -> np.ndarray:
        """C = post - pre, (T, P): the change of the marking when a transition fires."""
        return self.post - self.pre

    @property
    def ordinary(self) -> bool:
        """All weights 1 and a 0/1 initial marking: markings fit in one bit per place."""
        return bool(np.all(self.pre <= 1) and np.all(self.post <= 1) and np.all(self.initial <= 1))

    def place_names(self) -> list[str]:
        return [p.name for p in self.net.places]

    def transition_names(self) -> list[str]:
        return [t.name for t in self.net.transitions]
