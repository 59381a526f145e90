"""An emulator's saved state: restored into a new emulator, the devices go on exactly as before.

One run of the paper's walk-through, with frame faults that draw on the devices' random streams
and a babbling node, is saved in the middle of a command (`Emulator.saved()`, through JSON); a new
emulator restored from it, on the clock at that time, with the driver's side carried over, must
send the very frames the first one sent after that time (time, identifier, bytes) and end in the
same state.
"""

from __future__ import annotations

import json
import uuid
from pathlib import Path
from typing import Any

import pytest
from devicerig import PAPER_SEQUENCE, Driver, cell_with_faults

from plcnet.cell import Cell
from plcnet.clock import Scheduler, SimClock
from plcnet.devices import Emulator

FAULTS = "{delay: {p: 0.3, s: 0.003}, duplicate: 0.2, corrupt: 0.05, slow: {move: 1.5}}"
Frame = tuple[float, str, int, bytes]


class Bench:
    """An emulator and a driver on a fresh channel; every frame the devices send, in order."""

    def __init__(self, cell: Cell, scheduler: Scheduler, state: dict[str, Any] | None = None) -> None:
        channel = f"saved-{uuid.uuid4().hex[:10]}"
        self.scheduler = scheduler
        self.emulator = Emulator(cell, scheduler, bus=f"virtual:{channel}")
        self.frames: list[Frame] = []
        self.emulator.add_tap(self._tap)
        if state is not None:
            self.emulator.restore(state)
        self.driver = Driver(cell, scheduler, channel)

    def _tap(self, machine: str, direction: str, msg: Any, time: float) -> None:
        if direction == "tx":
            self.frames.append((time, machine, msg.arbitration_id, bytes(msg.data)))

    def close(self) -> None:
        self.emulator.close()
        self.driver.close()


def _driver_state(driver: Driver) -> dict[str, Any]:
    endpoint = driver.port.endpoint
    return {"seq": dict(driver.seq), "status": dict(driver.status), "tx": endpoint.tx_counters(),
            "rx": dict(endpoint._rx_counter), "pump": (driver._task.origin, driver._task.index)}


def _continue_driver(driver: Driver, state: dict[str, Any]) -> None:
    driver.seq, driver.status = dict(state["seq"]), dict(state["status"])
    driver.port.endpoint.continue_counters(state["tx"])
    driver.port.endpoint._rx_counter.update(state["rx"])
    task = driver._task
    task.cancel()
    origin, index = state["pump"]
    driver._task = driver.scheduler.every(0.001, driver.pump, "driver", origin, index=index)


@pytest.mark.parametrize(("step", "into"), [(0, 0.5), (3, 0.05), (5, 0.3), (10, 1.0), (17, 0.05)],
                         ids=["mid-carry-in", "mid-grip", "mid-move", "mid-process", "mid-release"])
def test_a_restored_emulator_sends_what_the_saved_one_sent(tmp_path: Path, step: int, into: float) -> None:
    cell = cell_with_faults("R", FAULTS, seed=7, save_as=tmp_path / "cell.yaml")
    first = Bench(cell, Scheduler(SimClock()))
    try:
        _compare(cell, first, step, into)
    finally:
        first.close()


def _compare(cell: Cell, first: Bench, step: int, into: float) -> None:
    first.emulator.start()
    first.driver.settle(0.06)
    saved: dict[str, Any] = {}
    for index, (machine, code, params) in enumerate(PAPER_SEQUENCE):
        if index == step:
            seq = first.driver.send(machine, code, **params)
            first.driver.settle(into)
            saved = json.loads(json.dumps(first.emulator.saved()))
            driver = _driver_state(first.driver)
            assert saved["devices"][machine]["firmware"]["running"] is not None, "saved mid-command"
            first.driver.wait(machine, seq)
        else:
            first.driver.do(machine, code, **params)
    first.driver.settle(0.2)
    assert first.emulator.plant.out_count() == 1

    time = saved["emulator"]["time"]
    second = Bench(cell, Scheduler(SimClock(time)), saved)
    try:
        _continue(second, driver, step)
    finally:
        second.close()
    after = [frame for frame in first.frames if frame[0] > time]
    assert len(after) > 20
    assert second.frames == after
    assert second.emulator.plant.out_count() == 1
    assert second.emulator.saved() == first.emulator.saved()


def _continue(second: Bench, driver: dict[str, Any], step: int) -> None:
    _continue_driver(second.driver, driver)
    second.emulator.start()
    machine = PAPER_SEQUENCE[step][0]
    second.driver.wait(machine, driver["seq"][machine])
    for machine, code, params in PAPER_SEQUENCE[step + 1:]:
        second.driver.do(machine, code, **params)
    second.driver.settle(0.2)
