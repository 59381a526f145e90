"""Random frames at every device node: nothing escapes, nothing happens, every frame is counted.

Frames are made to be invalid in every way the E2E receiver checks (unknown ids, wrong lengths,
bad CRCs, repeated and skipped counters, extended/remote/error/FD frames) while still reaching the
nodes' own Command identifiers. The nodes' cycles are run by hand between frames, so the count of
rejected frames is exact: each frame is one rejection at every node whose acceptance filter passes
it (a standard frame of an identifier the node reads), and reaches no other node's check.
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import can
import pytest
from devicerig import CELL_FILE, Rig
from hypothesis import given, settings
from hypothesis import strategies as st

from plcnet.cell.load import load_cell
from plcnet.fieldbus.crc import crc8_sae_j1850, data_id_state
from plcnet.fieldbus.e2e import NODE_COUNTER_GAP

KINDS = ("random", "own_bad_crc", "own_wrong_length", "own_repeated_counter", "own_skipped_counter",
         "extended", "remote", "error", "fd")


class FuzzRig:
    def __init__(self, rig: Rig) -> None:
        self.rig = rig
        self.bus = can.Bus(interface="virtual", channel=rig.channel)
        self.known_ids = {m.frame_id: m.length for m in rig.driver.database.messages}
        self.command_ids = [rig.driver.database.get_message_by_name(f"{m}_Command").frame_id
                            for m in rig.cell.machine_names]
        # one good no-op command each, so every node has a counter expectation (counter 0)
        for machine in rig.cell.machine_names:
            rig.driver.send(machine, "none")
        rig.driver.settle(0.1)
        self.expected = dict.fromkeys(self.command_ids, 0)
        self.drain()

    def drain(self) -> None:
        for node in self.rig.emulator.nodes.values():
            node.cycle()

    def picture(self) -> Any:
        nodes = self.rig.emulator.nodes.values()
        return (
            self.rig.plant.snapshot(),
            [(n.firmware.status(), n.firmware.accepted, n.firmware.refused, n.firmware.repeats,
              n.endpoint.accepted) for n in nodes],
        )

    def rejected(self) -> list[int]:
        return [node.rejected for node in self.rig.emulator.nodes.values()]

    def passes(self, msg: can.Message) -> list[int]:
        """1 for each node whose acceptance filter lets `msg` through, else 0."""
        return [int(not msg.is_extended_id and msg.arbitration_id in {f["can_id"] for f in node.port.filters})
                for node in self.rig.emulator.nodes.values()]


@pytest.fixture(scope="module")
def fuzz() -> Iterator[FuzzRig]:
    rig = Rig(load_cell(CELL_FILE))
    fuzz = FuzzRig(rig)
    yield fuzz
    fuzz.bus.shutdown()
    rig.close()


def _with_crc(frame_id: int, payload: bytearray) -> bytearray:
    payload[0] = crc8_sae_j1850(payload[1:], data_id_state(frame_id))
    return payload


def _build(fuzz: FuzzRig, kind: str, frame_id: int, which: int, payload: bytes, length: int,
           step: int) -> can.Message:
    data = bytearray(payload)
    own = fuzz.command_ids[which % len(fuzz.command_ids)]
    if kind == "random":
        data = data[:length]
        if fuzz.known_ids.get(frame_id) == len(data) and data:
            right = _with_crc(frame_id, bytearray(data))[0]
            data[0] = right ^ (step % 255 + 1)  # never a valid frame by chance
        return can.Message(arbitration_id=frame_id, data=data, is_extended_id=False)
    if kind == "own_bad_crc":
        data = _with_crc(own, data)
        data[0] ^= step % 255 + 1
        return can.Message(arbitration_id=own, data=data, is_extended_id=False)
    if kind == "own_wrong_length":
        data = data[: length if length != 8 else 7]
        return can.Message(arbitration_id=own, data=data, is_extended_id=False)
    if kind in ("own_repeated_counter", "own_skipped_counter"):
        counter = fuzz.expected[own]
        if kind == "own_skipped_counter":  # a step beyond what a node steps over as lost frames
            counter = (counter + NODE_COUNTER_GAP + 1 + step % (15 - NODE_COUNTER_GAP)) % 16
            fuzz.expected[own] = counter  # the receiver resynchronises to it
        data[1] = (data[1] & 0xF0) | counter
        return can.Message(arbitration_id=own, data=_with_crc(own, data), is_extended_id=False)
    if kind == "extended":
        return can.Message(arbitration_id=own, data=_with_crc(own, data), is_extended_id=True)
    if kind == "remote":
        return can.Message(arbitration_id=own, is_remote_frame=True, dlc=8, is_extended_id=False)
    if kind == "error":
        return can.Message(arbitration_id=own, is_error_frame=True, is_extended_id=False)
    return can.Message(arbitration_id=own, data=_with_crc(own, data), is_fd=True, is_extended_id=False)


@settings(max_examples=400, deadline=None)
@given(
    kind=st.sampled_from(KINDS),
    frame_id=st.integers(0, 0x7FF),
    which=st.integers(0, 3),
    payload=st.binary(min_size=8, max_size=8),
    length=st.integers(0, 8),
    step=st.integers(0, 10_000),
)
def test_random_frames_change_nothing_and_are_all_counted(
    fuzz: FuzzRig, kind: str, frame_id: int, which: int, payload: bytes, length: int, step: int
) -> None:
    before = fuzz.picture()
    rejected = fuzz.rejected()
    msg = _build(fuzz, kind, frame_id, which, payload, length, step)
    fuzz.bus.send(msg)
    fuzz.drain()  # raises if anything escapes a node
    assert fuzz.picture() == before
    assert fuzz.rejected() == [r + p for r, p in zip(rejected, fuzz.passes(msg), strict=True)]


def test_the_fuzzed_nodes_still_obey_a_good_command(fuzz: FuzzRig) -> None:
    """After the storm, a correctly protected frame (right CRC, next counter) is executed."""
    rig = fuzz.rig
    own = rig.driver.database.get_message_by_name("CV1_Command")
    counter = (fuzz.expected[own.frame_id] + 1) % 16
    values = {"CRC": 0, "Counter": counter, "Code": "carry_in", "Seq": 42}
    data = _with_crc(own.frame_id, bytearray(own.encode(values)))
    fuzz.bus.send(can.Message(arbitration_id=own.frame_id, data=data, is_extended_id=False))
    fuzz.drain()
    firmware = rig.emulator.firmware("CV1")
    assert (firmware.state.value, firmware.code, firmware.seq) == ("busy", "carry_in", 42)
