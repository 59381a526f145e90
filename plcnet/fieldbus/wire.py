"""Who should look at the bus now: in-process wake-ups for event-driven simulated nodes.

On the simulated clock a node scans only when something for it arrived. Every `BusPort` that
shares a `Wire` tells it about each frame it sent, and the wire wakes the nodes that listen to
that identifier. Frames that only refresh what a receiver already knows (cyclic status, heartbeats)
are sent without a wake-up: receivers read them at their next scan anyway. Frames from other
processes never pass a wire: those runs use the real clock, where every node scans every cycle.

On a simulated wire with timing (`plcnet.fieldbus.simbus`, bitrate above 0) a frame reaches its
receivers only when its last bit has passed, so a wake-up then, not at the send: `deferred` wires
note the frames to wake for and wake when the simulated wire says the frame `arrived`.
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Callable, Iterable

import can


class Wire:
    def __init__(self, deferred: bool = False) -> None:
        self._by_id: defaultdict[int, list[Callable[[], None]]] = defaultdict(list)
        self._any: list[Callable[[], None]] = []
        self.deferred = deferred
        self._waking: set[int] = set()  # ids of the sent messages to wake for when they arrive

    def listen(self, frame_ids: Iterable[int] | None, wake: Callable[[], None]) -> None:
        """Call `wake()` after every frame with one of `frame_ids` (None: every frame)."""
        if frame_ids is None:
            self._any.append(wake)
            return
        for frame_id in set(frame_ids):
            self._by_id[frame_id].append(wake)

    def sent(self, msg: can.Message) -> None:
        if self.deferred:
            self._waking.add(id(msg))
            return
        self._wake(msg)

    def arrived(self, frame: can.Message) -> None:
        """A simulated wire delivered `frame` (its `origin` is the message its node sent)."""
        origin = id(getattr(frame, "origin", frame))
        if origin in self._waking:
            self._waking.discard(origin)
            self._wake(frame)

    def _wake(self, msg: can.Message) -> None:
        for wake in self._by_id.get(msg.arbitration_id, ()):
            wake()
        for wake in self._any:
            wake()
