"""Who should look at the bus now: in-process wake-ups for event-driven simulated nodes.

On the simulated clock a node scans only when something for it arrived. Every `BusPort` that
shares a `Wire` tells it about each frame it sent, and the wire wakes the nodes that listen to
that identifier. Frames that only refresh what a receiver already knows (cyclic status, heartbeats)
are sent without a wake-up: receivers read them at their next scan anyway, except a receiver that
listens to `every_frame` of an identifier (a machine controller to its device's Status: the time
it read the last one is what the device's silence is measured from). Frames from other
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
        self._every: defaultdict[int, list[Callable[[], None]]] = defaultdict(list)
        self._any: list[Callable[[], None]] = []
        self.deferred = deferred
        self._waking: dict[int, bool] = {}  # id of each sent message to wake for: whether it wakes all

    def listen(self, frame_ids: Iterable[int] | None, wake: Callable[[], None], *,
               every_frame: bool = False) -> None:
        """Call `wake()` after every frame with one of `frame_ids` that wakes (None: every frame);
        `every_frame`: after every one of them, also those that only refresh (for a receiver that
        acts on when it read a frame, not only on what it says)."""
        if frame_ids is None:
            self._any.append(wake)
            return
        listeners = self._every if every_frame else self._by_id
        for frame_id in set(frame_ids):
            listeners[frame_id].append(wake)

    def sent(self, msg: can.Message, wake: bool = True) -> None:
        """A port here sent `msg`; `wake=False`: it only refreshes what receivers know."""
        if not wake and msg.arbitration_id not in self._every:
            return
        if self.deferred:
            self._waking[id(msg)] = wake
            return
        self._wake(msg, wake)

    def arrived(self, frame: can.Message) -> None:
        """A simulated wire delivered `frame` (its `origin` is the message its node sent)."""
        wake = self._waking.pop(id(getattr(frame, "origin", frame)), None)
        if wake is not None:
            self._wake(frame, wake)

    def _wake(self, msg: can.Message, wake: bool) -> None:
        if wake:
            for listener in self._by_id.get(msg.arbitration_id, ()):
                listener()
            for listener in self._any:
                listener()
        for listener in self._every.get(msg.arbitration_id, ()):
            listener()
