"""Who should look at the bus now: in-process wake-ups for event-driven simulated nodes.

On the simulated clock a node scans only when something for it arrived. Every `BusPort` that
shares a `Wire` tells it about each frame it sent, and the wire wakes the nodes that listen to
that identifier. Frames that only refresh what a receiver already knows (cyclic status, heartbeats)
are sent without a wake-up: receivers read them at their next scan anyway. Frames from other
processes never pass a wire: those runs use the real clock, where every node scans every cycle.
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Callable, Iterable

import can


class Wire:
    def __init__(self) -> None:
        self._by_id: defaultdict[int, list[Callable[[], None]]] = defaultdict(list)
        self._any: list[Callable[[], None]] = []

    def listen(self, frame_ids: Iterable[int] | None, wake: Callable[[], None]) -> None:
        """Call `wake()` after every frame with one of `frame_ids` (None: every frame)."""
        if frame_ids is None:
            self._any.append(wake)
            return
        for frame_id in set(frame_ids):
            self._by_id[frame_id].append(wake)

    def sent(self, msg: can.Message) -> None:
        for wake in self._by_id.get(msg.arbitration_id, ()):
            wake()
        for wake in self._any:
            wake()
