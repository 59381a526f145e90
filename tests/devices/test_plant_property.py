"""Whatever commands arrive, in whatever order, no workpiece is made or lost inside the cell."""

from __future__ import annotations

from devicerig import CELL_FILE, PAPER_SEQUENCE
from hypothesis import given, settings
from hypothesis import strategies as st

from plcnet.cell.load import load_cell
from plcnet.clock import Scheduler, SimClock
from plcnet.devices import FIRMWARE, Plant

CELL = load_cell(CELL_FILE)
PLACES = ("none", "S11", "S12", "S31", "S32", "S41", "S42")
COMMANDS = st.one_of(
    st.tuples(st.just("CV1"), st.sampled_from(["carry_in", "carry_out", "reset"]), st.just("none")),
    st.tuples(st.just("CV2"), st.sampled_from(["carry_in", "carry_out", "reset"]), st.just("none")),
    st.tuples(st.just("MC"), st.sampled_from(["clamp", "unclamp", "process", "reset"]), st.just("none")),
    st.tuples(
        st.just("R"),
        st.sampled_from(["move", "approach", "retreat", "grip", "release", "home", "reset"]),
        st.sampled_from(PLACES),
    ),
)


def _paper(steps: int) -> list:
    return [((m, c, p.get("Target", "none")), 3.0) for m, c, p in (PAPER_SEQUENCE * 2)[:steps]]


@settings(max_examples=300, deadline=None)
@given(
    prefix=st.integers(0, 2 * len(PAPER_SEQUENCE)),
    script=st.lists(st.tuples(COMMANDS, st.sampled_from([0.0, 0.05, 0.3, 3.0])), max_size=40),
)
def test_workpieces_enter_at_s12_and_leave_from_s41_only(prefix: int, script: list) -> None:
    """A stretch of the paper's sequence (to reach every situation), then anything at all."""
    script = _paper(prefix) + script
    scheduler = Scheduler(SimClock())
    plant = Plant(CELL)
    devices = {m.name: FIRMWARE[m.kind](CELL, m, plant, scheduler) for m in CELL.machines}
    robot = plant.robots["R"]
    for seq, ((machine, code, target), wait) in enumerate(script, start=1):
        devices[machine].command({"Code": code, "Seq": seq % 256, "Target": target})
        scheduler.run(until=scheduler.now() + wait)
        assert plant.check_conservation()
        places = [p.location for p in plant.parts.values()]
        assert len(places) == len(set(places))  # one workpiece per place
        if robot.holding is not None:
            held = plant.parts[robot.holding]
            assert held.held_by == "R" and held.location in (robot.inside, "R")
        assert all(p.held_by in (None, "R") for p in plant.parts.values())
        assert all(p.location != "R" or p.held_by == "R" for p in plant.parts.values())
    for part in list(plant.parts.values()):
        assert part.history[0][1] == "S12"
    assert all(by == "CV2" for _, by, _ in plant.exited)
    if prefix >= len(PAPER_SEQUENCE):
        assert plant.out_count("CV2") >= 1  # the first workpiece made it out before the noise
