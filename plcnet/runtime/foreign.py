"""Which frames a bus monitor hears on a shared bus are this process's own, and which are foreign.

On a bus other processes can reach (SocketCAN, python-can-remote, hardware), a frame with the
identifier of a node of this process is usually that node's own, come back to the monitor: its
sender has recorded it already. But anyone on the bus can send that identifier too (a rogue on the
service port, a second controller configured as the same node, an old log played back), and the
nodes read such a frame as they read their own kind's. A recording that leaves it out cannot prove
the run: the scan that read it had an input that is nowhere on `/can/frames`.

`LocalEchoes` matches each frame the monitor hears with a local identifier against what the local
nodes sent (same identifier, form and bytes), in either order: the monitor's thread may hear the
echo before the sender's note of it. A heard frame that no local send matches within `GRACE_S` is
foreign, and so is every one still unmatched at the end. A local send never heard back within
`GRACE_S` is forgotten (an interface that does not echo other handles' frames), so memory stays
bounded. A foreign frame byte for byte equal to a local one sent within the grace (an unsecured
frame replayed) is taken for it, and the echo that follows is then the foreign one: one record
either way, its time off by less than the grace.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from collections.abc import Callable

import can

GRACE_S = 1.0

_Key = tuple[int, bool, bytes]  # identifier, FD, data


def _key(msg: can.Message) -> _Key:
    return msg.arbitration_id, bool(msg.is_fd), bytes(msg.data)


class _Heard:
    """A frame the monitor heard that no local send has matched yet."""

    __slots__ = ("key", "matched", "msg", "stamp", "when")

    def __init__(self, when: float, key: _Key, stamp: float, msg: can.Message) -> None:
        self.when, self.key, self.stamp, self.msg, self.matched = when, key, stamp, msg, False


class LocalEchoes:
    """See the module docstring; `clock` is monotonic seconds (a test may give its own). Each
    operation is constant time whatever a rogue floods the bus with: unmatched frames are kept
    by key and in the order they came, and a match is marked, not searched for."""

    def __init__(self, clock: Callable[[], float] = time.monotonic) -> None:
        self.clock = clock
        self._lock = threading.Lock()
        self._sent: dict[_Key, deque[float]] = {}  # local sends not heard back yet: when
        self._sent_order: deque[tuple[float, _Key]] = deque()
        self._heard: dict[_Key, deque[_Heard]] = {}  # heard, not matched yet, by key
        self._heard_order: deque[_Heard] = deque()

    def sent(self, msg: can.Message) -> None:
        """A node of this process sent `msg` (called from its scan, after the send)."""
        key, now = _key(msg), self.clock()
        with self._lock:
            heard = self._heard.get(key)
            if heard:  # heard before the sender's note: its echo
                heard.popleft().matched = True
                if not heard:
                    del self._heard[key]
                return
            self._sent.setdefault(key, deque()).append(now)
            self._sent_order.append((now, key))

    def heard(self, msg: can.Message, stamp: float) -> list[tuple[float, can.Message]]:
        """The monitor heard `msg` (a local identifier) at run time `stamp`. Returns the foreign
        frames found by now, each with its stamp, oldest first."""
        key, now = _key(msg), self.clock()
        with self._lock:
            waiting = self._sent.get(key)
            if waiting:
                waiting.popleft()
                if not waiting:
                    del self._sent[key]
            else:
                entry = _Heard(now, key, stamp, msg)
                self._heard.setdefault(key, deque()).append(entry)
                self._heard_order.append(entry)
            return self._expired(now - GRACE_S)

    def foreign(self, everything: bool = False) -> list[tuple[float, can.Message]]:
        """The heard frames no local send matched within the grace (`everything`: all still
        unmatched, at the end), each with its stamp, oldest first."""
        with self._lock:
            return self._expired(float("inf") if everything else self.clock() - GRACE_S)

    def _expired(self, before: float) -> list[tuple[float, can.Message]]:
        found = []
        while self._heard_order and self._heard_order[0].when <= before:
            entry = self._heard_order.popleft()
            if entry.matched:
                continue
            same = self._heard[entry.key]
            same.popleft()  # the oldest of its key, as it came first
            if not same:
                del self._heard[entry.key]
            found.append((entry.stamp, entry.msg))
        while self._sent_order and self._sent_order[0][0] <= before:
            _, key = self._sent_order.popleft()
            times = self._sent.get(key)
            if times and times[0] <= before:  # not heard back in time: forgotten
                times.popleft()
                if not times:
                    del self._sent[key]
        return found
