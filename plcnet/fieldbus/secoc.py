"""Frame authentication (AUTOSAR SecOC style): a truncated CMAC-AES-128 over id, payload, freshness.

Why: the alive counter and CRC-8 guard against faults, not against a node that means harm; a
rogue node can send a well-formed Fire with every counter value. A secured frame carries a MAC
that only holders of the cell's key can make, over a freshness value that never repeats, so a
forged frame fails the MAC and a recorded one played back fails the freshness.

Layout (CAN FD): a secured frame is the frame's classic payload as its DBC lays it out (CRC and
alive counter included), zero padding, then the trailer, in the smallest FD length that holds
them: the sender's 48-bit freshness value (big-endian) and the first 48 bits of
CMAC(key, id (2 bytes, big-endian) || every byte before the MAC). Classic CAN has no room: a
device Status uses 7 of its 8 bytes, which would leave a MAC of 8 bits.

The freshness value is the sender's (one per endpoint): the wall clock in 10 µs ticks since
2020 when it sends (48 bits last until 2109), or one more than its last when that is later, so it
never repeats, across restarts too (no sender sends 100,000 frames a second; the retained state
keeps it against a clock set back). The whole value is in every frame, so a receiver needs no
synchronisation by heartbeats (devices hear none, controllers not each other's), and it can tell
a frame made before it started: a receiver accepts a frame only if its freshness is above the
last it accepted of that identifier (a replay of a frame it saw; a sender's own order of one
identifier survives arbitration, which may reorder its different identifiers) and not below its
own start (`START_GRACE_S` earlier, for frames queued while it started): a recording played
back later is stale even where the receiver had not yet heard that identifier. The nodes' clocks
must agree (NTP) to better than the grace; a sender behind by more has its first frames after a
receiver's start refused as stale.
"""

from __future__ import annotations

import hmac
import time
from collections.abc import Callable
from enum import StrEnum

KEY_BYTES = 16
FRESHNESS_BYTES = 6
MAC_BYTES = 6
TRAILER_BYTES = FRESHNESS_BYTES + MAC_BYTES
FRESHNESS_MODULO = 1 << (8 * FRESHNESS_BYTES)
FD_LENGTHS = (0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64)
EPOCH_NS = 1_577_836_800 * 10**9  # 2020-01-01T00:00:00Z
START_GRACE_S = 1.0
RETAIN_BITS = 20  # the retained freshness moves in steps of 2**20 ticks (10.5 s)
TICK_NS = 10_000  # one freshness tick: 10 µs


class Verdict(StrEnum):
    """Why a secured frame was refused (`Reason` values of the endpoint)."""

    BAD_MAC = "bad_mac"
    STALE = "stale"


def secured_length(length: int) -> int:
    """The FD length of a secured frame whose classic payload has `length` bytes."""
    need = length + TRAILER_BYTES
    return next(size for size in FD_LENGTHS if size >= need)


def clock_ticks() -> int:
    """The wall clock in freshness ticks (10 µs since 2020): the least freshness sent now."""
    return max(0, (time.time_ns() - EPOCH_NS) // TICK_NS) % FRESHNESS_MODULO


class Authenticator:
    """One endpoint's SecOC: signs what it sends (one freshness counter), checks what it receives.

    `clock` gives the time in freshness ticks (default `clock_ticks`, looked up at each call).
    """

    def __init__(self, key: bytes, clock: Callable[[], int] | None = None) -> None:
        if len(key) != KEY_BYTES:
            raise ValueError(f"a key has {KEY_BYTES} bytes, not {len(key)}")
        # Imported here: a cell without keys never loads the crypto library (start-up time).
        from cryptography.hazmat.primitives.ciphers.algorithms import AES128
        from cryptography.hazmat.primitives.cmac import CMAC

        self._cmac = CMAC(AES128(key))
        self._clock = clock
        self._next = 0
        self.floor = max(0, self.ticks() - int(START_GRACE_S * 1e9) // TICK_NS)  # accepted from
        self._last: dict[int, int] = {}  # frame id -> last freshness accepted
        self.checked = 0

    def ticks(self) -> int:
        return self._clock() if self._clock is not None else clock_ticks()

    def mac(self, frame_id: int, signed: bytes) -> bytes:
        """The truncated MAC of a frame: CMAC over its id and the bytes before the MAC."""
        cmac = self._cmac.copy()
        cmac.update(frame_id.to_bytes(2, "big"))
        cmac.update(signed)
        return cmac.finalize()[:MAC_BYTES]

    @property
    def freshness(self) -> int:
        """The least freshness the next frame sent will carry (what a restart must keep)."""
        return self._next

    def continue_from(self, freshness: int) -> None:
        """Send on from a retained freshness (never below it, even with the clock set back)."""
        self._next = max(self._next, int(freshness) % FRESHNESS_MODULO)

    def retained_floor(self) -> int:
        """What a restart must keep: a freshness above every one sent so far, rounded up to the
        next 2**20 ticks (about 10 s), so the retained state changes that seldom."""
        return ((self._next >> RETAIN_BITS) + 1) << RETAIN_BITS

    def next_freshness(self) -> int:
        fresh = max(self._next, self.ticks())
        self._next = (fresh + 1) % FRESHNESS_MODULO
        return fresh

    def seal(self, frame_id: int, payload: bytes) -> bytes:
        """The secured frame's data: payload, padding, freshness, MAC."""
        length = secured_length(len(payload))
        fresh = self.next_freshness()
        signed = payload.ljust(length - TRAILER_BYTES, b"\0") + fresh.to_bytes(FRESHNESS_BYTES, "big")
        return signed + self.mac(frame_id, signed)

    def open(self, frame_id: int, data: bytes, length: int) -> tuple[bytes, None] | tuple[None, str]:
        """The classic payload of a secured frame (`length` bytes), or why it was refused.

        Freshness is checked after the MAC, so that a frame no key holder made is `bad_mac`
        whatever freshness it claims, and `stale` means a key holder's frame, made before.
        """
        split = len(data) - MAC_BYTES
        signed = bytes(data[:split])
        self.checked += 1
        if not self.genuine(frame_id, signed, bytes(data[split:])):
            return None, Verdict.BAD_MAC
        fresh = int.from_bytes(signed[-FRESHNESS_BYTES:], "big")
        if not self.fresh(frame_id, fresh, bytes(data)):
            return None, Verdict.STALE
        self._last[frame_id] = fresh
        return signed[:length], None

    def fresh(self, frame_id: int, freshness: int, data: bytes) -> bool:
        """Whether a genuine frame was made after this receiver started and after the last one
        of its identifier it accepted."""
        last = self._last.get(frame_id)
        return freshness >= self.floor and (last is None or freshness > last)

    def genuine(self, frame_id: int, signed: bytes, mac: bytes) -> bool:
        """Whether `mac` is the frame's MAC under this key."""
        return hmac.compare_digest(self.mac(frame_id, signed), mac)
