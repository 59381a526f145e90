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

The freshness value is one counter per sender (per endpoint), advanced with every frame it
sends. It starts at the larger of the retained value and the wall clock in 10 µs ticks since
2020 (48 bits last until 2109), so it never repeats across restarts, even of a cell started cold
from an old recording's key: no sender sends 100,000 frames a second. The whole value is in
every frame, so a receiver needs no synchronisation (devices hear no heartbeats, controllers
not each other's). A receiver keeps the last freshness it accepted per identifier; a frame at
or below it is stale (a replay; the identifier's own order survives arbitration, which may
reorder a sender's different identifiers).
"""

from __future__ import annotations

import hmac
import time
from collections.abc import Callable
from enum import StrEnum

from cryptography.hazmat.primitives.ciphers.algorithms import AES128
from cryptography.hazmat.primitives.cmac import CMAC

KEY_BYTES = 16
FRESHNESS_BYTES = 6
MAC_BYTES = 6
TRAILER_BYTES = FRESHNESS_BYTES + MAC_BYTES
FRESHNESS_MODULO = 1 << (8 * FRESHNESS_BYTES)
FD_LENGTHS = (0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64)
EPOCH_NS = 1_577_836_800 * 10**9  # 2020-01-01T00:00:00Z
TICK_NS = 10_000  # one freshness tick of the start floor: 10 µs


class Verdict(StrEnum):
    """Why a secured frame was refused (`Reason` values of the endpoint)."""

    BAD_MAC = "bad_mac"
    STALE = "stale"


def secured_length(length: int) -> int:
    """The FD length of a secured frame whose classic payload has `length` bytes."""
    need = length + TRAILER_BYTES
    return next(size for size in FD_LENGTHS if size >= need)


def clock_floor() -> int:
    """The freshness a sender starts from at the earliest: the wall clock in 10 µs ticks."""
    return max(0, (time.time_ns() - EPOCH_NS) // TICK_NS) % FRESHNESS_MODULO


class Authenticator:
    """One endpoint's SecOC: signs what it sends (one freshness counter), checks what it receives.

    `floor` gives the freshness a sender starts from (tests pass a fixed one for determinism).
    """

    verifies = True

    def __init__(self, key: bytes, floor: Callable[[], int] = clock_floor) -> None:
        if len(key) != KEY_BYTES:
            raise ValueError(f"a key has {KEY_BYTES} bytes, not {len(key)}")
        self._cmac = CMAC(AES128(key))
        self._next = floor()
        self._last: dict[int, int] = {}  # frame id -> last freshness accepted
        self.checked = 0

    def mac(self, frame_id: int, signed: bytes) -> bytes:
        """The truncated MAC of a frame: CMAC over its id and the bytes before the MAC."""
        cmac = self._cmac.copy()
        cmac.update(frame_id.to_bytes(2, "big"))
        cmac.update(signed)
        return cmac.finalize()[:MAC_BYTES]

    @property
    def freshness(self) -> int:
        """The freshness the next frame sent will carry (what a restart must keep)."""
        return self._next

    def continue_from(self, freshness: int) -> None:
        """Send on from a retained freshness, never below what this endpoint would send anyway."""
        self._next = max(self._next, int(freshness) % FRESHNESS_MODULO)

    def seal(self, frame_id: int, payload: bytes) -> bytes:
        """The secured frame's data: payload, padding, freshness, MAC."""
        length = secured_length(len(payload))
        fresh = self._next
        self._next = (fresh + 1) % FRESHNESS_MODULO
        signed = payload.ljust(length - TRAILER_BYTES, b"\0") + fresh.to_bytes(FRESHNESS_BYTES, "big")
        return signed + self.mac(frame_id, signed)

    def open(self, frame_id: int, data: bytes, length: int) -> tuple[bytes, None] | tuple[None, str]:
        """The classic payload of a secured frame (`length` bytes), or why it was refused.

        Freshness is checked after the MAC, so that a frame no key holder made is `bad_mac`
        whatever freshness it claims, and `stale` means a key holder's frame seen before.
        """
        split = len(data) - MAC_BYTES
        signed = bytes(data[:split])
        self.checked += 1
        if not self.genuine(frame_id, signed, bytes(data[split:])):
            return None, Verdict.BAD_MAC
        fresh = int.from_bytes(signed[-FRESHNESS_BYTES:], "big")
        last = self._last.get(frame_id)
        if last is not None and fresh <= last:
            return None, Verdict.STALE
        self._last[frame_id] = fresh
        return signed[:length], None

    def genuine(self, frame_id: int, signed: bytes, mac: bytes) -> bool:
        """Whether `mac` is the frame's MAC under this key."""
        return hmac.compare_digest(self.mac(frame_id, signed), mac)

    def last_accepted(self) -> dict[int, int]:
        """The last freshness accepted per identifier (a restarted receiver keeps refusing replays)."""
        return dict(self._last)

    def remember(self, last: dict[int, int]) -> None:
        for frame_id, fresh in last.items():
            self._last[int(frame_id)] = max(self._last.get(int(frame_id), 0), int(fresh))
