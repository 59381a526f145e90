"""`/can/decoded` against `/can/frames` in a file cut by a kill (`DecodedView`).

The recorder writes a frame and its decoded signals as two records; a process killed between the
two leaves the frame of the file's last instant without its decoded record. That is in flight;
the same gap anywhere else, or in a file that was not cut, is a divergence.
"""

from __future__ import annotations

from pathlib import Path

from plcnet.cell import load_cell
from plcnet.fieldbus import Endpoint, cell_database
from plcnet.runtime.replay_base import Describer
from plcnet.runtime.replay_views import DecodedView
from plcnet.trace.records import CanFrame, RawFrame

CELL = Path(__file__).resolve().parents[2] / "cells" / "robot_cell.yaml"
DATABASE = cell_database(load_cell(CELL))
MS = 1_000_000


def walk(groups: list[list], truncated: bool) -> float | None:
    view = DecodedView(DATABASE, Describer(DATABASE))
    for group in groups:
        divergence = view.step(group)
        if divergence is not None:
            return divergence.time
    divergence = view.finish(truncated)
    return None if divergence is None else divergence.time


def instants() -> list[list]:
    """Three instants of a device's Status, each frame with its decoded record as recorded."""
    endpoint = Endpoint(DATABASE, "R_DEV")
    describe = Describer(DATABASE)
    groups = []
    for k in range(3):
        raw = RawFrame.from_message(endpoint.encode("R_Status", {}), (100 + k) * MS)
        frame = CanFrame(raw, "R_DEV", "tx")
        signals = describe.signals_of(frame.frame.frame_id, frame.frame.data)
        decoded = DecodedView(DATABASE, describe)._decode(frame)
        assert decoded is not None and signals
        groups.append([frame, decoded])
    return groups


def test_the_last_instants_frame_without_its_decoded_record_is_in_flight_in_a_cut_file() -> None:
    groups = instants()
    assert walk(groups, truncated=False) is None
    cut = [*groups[:2], groups[2][:1]]
    assert walk(cut, truncated=True) is None
    assert walk(cut, truncated=False) == 0.102


def test_a_frame_without_its_decoded_record_before_the_cut_is_a_divergence() -> None:
    groups = instants()
    gap = [groups[0], groups[1][:1], groups[2]]
    assert walk(gap, truncated=True) == 0.101
