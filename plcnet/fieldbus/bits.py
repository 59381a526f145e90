"""How long a CAN frame occupies the wire: its bits as a controller transmits them, stuff bits included.

Why: a simulated bus predicts load and latency only if each frame lasts as long as on the real
wire. A classic frame is SOF, identifier (11 bits, or 11 + SRR + IDE + 18 for an extended one),
RTR, IDE/r1, r0, DLC, the data, and a 15-bit CRC over all of these, with a stuff bit after every
five equal bits in that span; then, unstuffed, the CRC delimiter, ACK slot and delimiter, seven
bits of end of frame and three of intermission before the next frame may start. The stuff bits
depend on the actual bits, so they are counted on the frame itself, not estimated.

CAN FD frames are counted with the FD layout at the nominal rate up to the bit-rate switch and the
data rate after it (fixed stuff bits in the CRC field, dynamic stuffing before it, CRC-17 or
CRC-21); the stuff count ahead of the CRC field is counted on the bits, the fixed ones by rule.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator

import can

CRC15_POLY = 0x4599
TRAILER_BITS = 1 + 1 + 1 + 7 + 3  # CRC delimiter, ACK slot, ACK delimiter, EOF, intermission
ERROR_FRAME_BITS = 6 + 6 + 8 + 3  # error flag, echoed flags (worst case), delimiter, intermission
FD_LENGTHS = (0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64)


def _crc15_table() -> tuple[int, ...]:
    """CRC-15 of each byte value on a zero register, to take the CRC a byte at a time."""
    table = []
    for byte in range(256):
        register = byte << 7
        for _ in range(8):
            register = ((register << 1) ^ CRC15_POLY) if register & 0x4000 else register << 1
            register &= 0x7FFF
        table.append(register)
    return tuple(table)


_CRC15_TABLE = _crc15_table()


def _bits(value: int, width: int) -> Iterator[int]:
    for shift in range(width - 1, -1, -1):
        yield (value >> shift) & 1


def crc(bits: Iterable[int], poly: int, width: int) -> int:
    """CAN's CRC over a bit sequence (the polynomial without its top bit, initial value 0)."""
    register = 0
    top = 1 << (width - 1)
    mask = (1 << width) - 1
    for bit in bits:
        feedback = bit ^ (1 if register & top else 0)
        register = (register << 1) & mask
        if feedback:
            register ^= poly
    return register


def stuff_bits(bits: Iterable[int]) -> int:
    """How many stuff bits a transmitter inserts in `bits` (after each run of five equal bits,
    counting the stuff bit itself in the next run)."""
    count = 0
    run = 0
    last = -1
    for bit in bits:
        if bit == last:
            run += 1
        else:
            last, run = bit, 1
        if run == 5:
            count += 1
            last, run = 1 - bit, 1  # the stuff bit, the complement, starts the next run
    return count


def _dlc_code(msg: can.Message) -> int:
    if not msg.is_fd:
        return min(msg.dlc, 15)
    length = len(msg.data)
    return next(code for code, size in enumerate(FD_LENGTHS) if size >= length)


def _header(msg: can.Message) -> list[int]:
    """SOF through DLC, as transmitted before stuffing."""
    bits = [0]  # SOF, dominant
    remote = 1 if msg.is_remote_frame and not msg.is_fd else 0
    if msg.is_extended_id:
        bits += _bits(msg.arbitration_id >> 18, 11)
        bits += [1, 1]  # SRR, IDE recessive
        bits += _bits(msg.arbitration_id & 0x3FFFF, 18)
        bits += [remote] if not msg.is_fd else [0]  # RTR (classic) or RRS (FD)
        bits += [0] if not msg.is_fd else []  # r1 (classic)
    else:
        bits += _bits(msg.arbitration_id & 0x7FF, 11)
        bits += [remote] if not msg.is_fd else [0]  # RTR or RRS
        bits += [0]  # IDE dominant
    if msg.is_fd:
        # FDF, r0, BRS, ESI
        bits += [1, 0, 1 if msg.bitrate_switch else 0, 1 if msg.error_state_indicator else 0]
    else:
        bits += [0]  # r0
    bits += _bits(_dlc_code(msg), 4)
    return bits


def _payload(msg: can.Message) -> list[int]:
    if msg.is_remote_frame and not msg.is_fd:
        return []
    data = bytes(msg.data)
    if msg.is_fd:
        data = data.ljust(FD_LENGTHS[_dlc_code(msg)], b"\0")
    return [bit for byte in data for bit in _bits(byte, 8)]


def frame_bits(msg: can.Message) -> int:
    """Bits on the wire of a classic frame (stuff bits, trailer and intermission included)."""
    if msg.is_fd:
        raise ValueError("a CAN FD frame has two bit rates: use frame_duration")
    body, width = _classic_body(msg)
    crc_width = width + 15
    return crc_width + _stuff_count((body << 15) | _crc15(body, width), crc_width) + TRAILER_BITS


def _classic_body(msg: can.Message) -> tuple[int, int]:
    """SOF through the data of a classic frame as one number and its width in bits (the same bits
    as `_header` + `_payload`, built in one go: the simulated wire times every frame)."""
    remote = 1 if msg.is_remote_frame else 0
    dlc = min(msg.dlc, 15)
    if msg.is_extended_id:
        ident = msg.arbitration_id & 0x1FFFFFFF
        # SOF, 11 identifier bits, SRR and IDE recessive, 18 identifier bits, RTR, r1, r0, DLC
        head = (ident >> 18) << 27 | 0b11 << 25 | (ident & 0x3FFFF) << 7 | remote << 6 | dlc
        width = 39
    else:
        head = (msg.arbitration_id & 0x7FF) << 7 | remote << 6 | dlc  # SOF, id, RTR, IDE, r0, DLC
        width = 19
    if remote or not msg.data:
        return head, width
    data = bytes(msg.data)
    return (head << (8 * len(data))) | int.from_bytes(data, "big"), width + 8 * len(data)


def _crc15(bits: int, width: int) -> int:
    """`crc(bits, CRC15_POLY, 15)` of the `width` bits of a number: the leading `width % 8` bits
    at once (`_CRC15_LEAD`, from the zero register), then a byte at a time by table."""
    lead = width % 8
    rest = width - lead
    register = _CRC15_LEAD[lead][bits >> rest]
    table = _CRC15_TABLE
    for byte in (bits & ((1 << rest) - 1)).to_bytes(rest // 8, "big"):
        register = ((register << 8) & 0x7FFF) ^ table[((register >> 7) ^ byte) & 0xFF]
    return register


def _stuff_count(bits: int, width: int) -> int:
    """`stuff_bits` over the `width` bits of a number, from the first bit (`_stuff_on`)."""
    return _stuff_on(0, bits, width)[1]


def _stuff_step(state: int, bit: int) -> tuple[int, int]:
    """One bit through the stuffing transmitter. State: 0 before the first bit, else
    1 + 5·last bit + (run length - 1). Returns the next state and whether a stuff bit followed."""
    if state:
        last, run = divmod(state - 1, 5)
        if bit == last:
            if run + 1 == 4:  # the fifth equal bit: its complement is stuffed, a run of one
                return 1 + 5 * (1 - bit), 1
            return state + 1, 0
    return 1 + 5 * bit, 0


def _stuff_through(state: int, value: int, width: int) -> int:
    """The state after the `width` bits of `value` << 2 | the stuff bits among them."""
    count = 0
    for shift in range(width - 1, -1, -1):
        state, stuffed = _stuff_step(state, (value >> shift) & 1)
        count += stuffed
    return state << 2 | count


# Per state and byte (`state << 8 | byte`); the CRC register from zero, per count of leading bits.
_STUFF_TABLE = tuple(_stuff_through(state, byte, 8) for state in range(11) for byte in range(256))
_CRC15_LEAD = tuple(
    tuple(crc(_bits(value, lead), CRC15_POLY, 15) for value in range(1 << lead)) for lead in range(8)
)


def frame_duration(msg: can.Message, bitrate: int, data_bitrate: int | None = None) -> float:
    """Seconds the frame occupies a wire at `bitrate` (FD data phase at `data_bitrate` when the
    frame switches bit rate); 0 for an ideal wire (bitrate 0)."""
    if bitrate <= 0:
        return 0.0
    if msg.is_error_frame:
        return ERROR_FRAME_BITS / bitrate
    if not msg.is_fd:
        return frame_bits(msg) / bitrate
    nominal_bits, data_bits = fd_phase_bits(msg)
    fast = data_bitrate if msg.bitrate_switch and data_bitrate else bitrate
    return nominal_bits / bitrate + data_bits / fast


def fd_phase_bits(msg: can.Message) -> tuple[int, int]:
    """A CAN FD frame's bits before its bit-rate switch (SOF to BRS, the trailer) and after it (ESI,
    DLC, data, CRC field), stuff bits included: what a trace needs to time it at any pair of rates.
    A frame without BRS sends both at the nominal rate."""
    if not msg.is_fd:
        raise ValueError("a classic frame has one bit rate: use frame_bits")
    return fd_bits(msg.arbitration_id, msg.is_extended_id, msg.bitrate_switch, msg.error_state_indicator,
                   bytes(msg.data))


def fd_bits(frame_id: int, extended: bool, brs: bool, esi: bool, data: bytes) -> tuple[int, int]:
    """`fd_phase_bits` of a frame given by its fields (a recorded frame needs no `can.Message`):
    the same bits as `_header` + `_payload`, built as numbers, their stuff bits counted a byte at a
    time, the data phase's from where the arbitration's left the transmitter."""
    size = len(data)
    if size > 64:
        raise ValueError(f"a CAN FD frame carries at most 64 data bytes, not {size}")
    code = _FD_CODE[size]
    size = FD_LENGTHS[code]
    switch = 1 if brs else 0
    if extended:
        ident = frame_id & 0x1FFFFFFF
        # SOF, 11 identifier bits, SRR and IDE recessive, 18 identifier bits, RRS, FDF, r0, BRS
        arbitration = (ident >> 18) << 24 | 0b11 << 22 | (ident & 0x3FFFF) << 4 | 0b100 | switch
        width = 36
    else:
        arbitration = (frame_id & 0x7FF) << 5 | 0b100 | switch  # SOF, id, RRS, IDE, FDF, r0, BRS
        width = 17
    state, nominal_stuff = _stuff_on(0, arbitration, width)
    state, data_stuff = _stuff_on(state, (1 if esi else 0) << 4 | code, 5)  # ESI, DLC
    if size:
        padded = data.ljust(size, b"\0")
        table = _STUFF_TABLE
        for byte in padded:
            entry = table[state << 8 | byte]
            state = entry >> 2
            data_stuff += entry & 3
    crc_width = 17 if size <= 16 else 21
    crc_field = 4 + crc_width + (crc_width + 4) // 4 + 1  # stuff count, CRC, fixed stuff bits
    return width + nominal_stuff + TRAILER_BITS, 5 + 8 * size + data_stuff + crc_field


def _stuff_on(state: int, value: int, width: int) -> tuple[int, int]:
    """The transmitter's state after the `width` bits of `value`, from `state`, and the stuff bits
    among them: the leading `width % 8` bits at once (`_STUFF_PART`), then a byte at a time."""
    lead = width % 8
    rest = width - lead
    entry = _STUFF_PART[lead][state << lead | value >> rest]
    state, count = entry >> 2, entry & 3
    table = _STUFF_TABLE
    for byte in (value & ((1 << rest) - 1)).to_bytes(rest // 8, "big"):
        entry = table[state << 8 | byte]
        state = entry >> 2
        count += entry & 3
    return state, count


_FD_CODE = tuple(next(code for code, size in enumerate(FD_LENGTHS) if size >= length) for length in range(65))
# Per count of leading bits, per state and those bits (`state << lead | bits`).
_STUFF_PART = tuple(
    tuple(_stuff_through(state, value, lead) for state in range(11) for value in range(1 << lead))
    for lead in range(8)
)
