"""The retained state on disk: atomic, in order, refused with one line when it does not belong.

Why: a state file is what a restarted controller trusts instead of its memory. A torn file, one
of another design or of another controller must never be applied to the nets (one line, exit 2,
nothing sent), and the background writer must keep write-ahead: a scan's frames leave only after
a state that covers them is on disk, in scan order.
"""

from __future__ import annotations

import json
import re
import threading
from pathlib import Path

import pytest
from runtime_cells import ROBOT_CELL, cell_copy

from plcnet.cell import load_cell
from plcnet.cli import main
from plcnet.control.retain import design_digest
from plcnet.errors import InputError
from plcnet.runtime.plan import plan_for_cell
from plcnet.runtime.statefile import StateFile, clear_states, state_path

PLAN = plan_for_cell(load_cell(ROBOT_CELL))


def a_state(n: int) -> dict:
    return {"n": n, "marking": [f"p{n}"]}


@pytest.mark.parametrize("background", [False, True])
def test_the_last_state_written_is_the_one_read_back_and_nothing_else_is_left(
    tmp_path: Path, background: bool
) -> None:
    file = StateFile(tmp_path / "s.state.json", PLAN, "R", background=background)
    sent: list[int] = []
    for n in range(200):
        file.write(a_state(n), lambda n=n: sent.append(n))
    file.flush()
    assert file.load() == a_state(199)
    assert sent == list(range(200))  # every output image, in scan order
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s.state.json"]
    document = json.loads((tmp_path / "s.state.json").read_text())
    assert document["design"] == design_digest(PLAN) and document["controller"] == "R"


def test_no_output_image_leaves_before_its_state_is_on_disk(tmp_path: Path) -> None:
    file = StateFile(tmp_path / "s.state.json", PLAN, "R", background=True)
    seen_on_disk: list[int] = []
    for n in range(50):
        file.write(a_state(n), lambda: seen_on_disk.append(json.loads(file.path.read_text())["state"]["n"]))
    file.flush()
    # When the frames of scan k leave, the file holds scan k's state or a later one.
    assert all(on_disk >= k for k, on_disk in enumerate(seen_on_disk)), seen_on_disk


def _writer_threads() -> list[threading.Thread]:
    return [t for t in threading.enumerate() if t.name == "plcnet-retain-R" and t.is_alive()]


def test_an_idle_background_writer_ends_its_thread_and_the_next_write_starts_one(tmp_path: Path) -> None:
    before = set(_writer_threads())
    file = StateFile(tmp_path / "s.state.json", PLAN, "R", background=True, idle_s=0.05)
    for round_ in range(3):  # each round: a thread of its own, gone once the file is idle
        file.write(a_state(round_))
        file.flush()
        assert file.load() == a_state(round_)
        ended = threading.Event()
        for _ in range(400):
            if not set(_writer_threads()) - before:
                ended.set()
                break
            threading.Event().wait(0.01)
        assert ended.is_set(), "the idle writer's thread is still alive"


def test_a_state_that_cannot_be_written_is_reported_for_the_next_scan(tmp_path: Path) -> None:
    file = StateFile(tmp_path / "gone" / "s.state.json", PLAN, "R", background=True)
    done = threading.Event()
    file.write(a_state(1), done.set)
    file.flush()
    assert done.is_set()  # the frames still go: the fault that follows holds the cell
    assert file.problem is not None and "No such file" in file.problem


@pytest.mark.parametrize(("content", "message"), [
    ("{not json", "not a retained state (JSON"),
    ('{"format": 1}', "no 'state' object"),
    ('{"format": 9, "state": {}}', "format 9"),
])
def test_a_torn_or_foreign_file_is_bad_input_naming_it(tmp_path: Path, content: str, message: str) -> None:
    path = tmp_path / "s.state.json"
    path.write_text(content)
    with pytest.raises(InputError, match=re.escape(message)) as caught:
        StateFile(path, PLAN, "R").load()
    assert caught.value.file == str(path)


def test_a_state_of_another_design_or_controller_is_refused(tmp_path: Path) -> None:
    other = plan_for_cell(load_cell(cell_copy(ROBOT_CELL, tmp_path, scan_ms=5)))
    assert design_digest(other) != design_digest(PLAN)
    path = tmp_path / "s.state.json"
    StateFile(path, other, "R").write(a_state(1))
    with pytest.raises(InputError, match="another design"):
        StateFile(path, PLAN, "R").load()
    StateFile(path, PLAN, "R").write(a_state(1))
    with pytest.raises(InputError, match="controller 'R', not 'MC'"):
        StateFile(path, PLAN, "MC").load()


def run_node(tmp_path: Path, *extra: str) -> int:
    return main(["run", str(ROBOT_CELL), "--node", "R", "--bus", f"virtual:state-{tmp_path.name}",
                 "--duration", "0.5", "--no-record", "--quiet", "--state-dir", str(tmp_path), *extra])


def test_the_command_line_refuses_a_bad_state_file_with_one_line(tmp_path: Path, capsys) -> None:
    path = state_path(tmp_path, PLAN, "R")
    path.write_text("{torn")
    assert run_node(tmp_path) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and str(path) in err and "Traceback" not in err
    assert path.read_text() == "{torn"  # nothing written over it


def test_a_state_that_does_not_fit_the_nets_is_refused_naming_the_file(tmp_path: Path, capsys) -> None:
    assert run_node(tmp_path) == 0  # a first start writes R's state (it waits for its robot)
    path = state_path(tmp_path, PLAN, "R")
    document = json.loads(path.read_text())
    document["state"]["marking"] = ["nowhere"]
    path.write_text(json.dumps(document))
    assert run_node(tmp_path) == 2
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert str(path) in err and "does not fit controller R" in err and "nowhere" in err


def test_clear_states_removes_the_cells_controllers_only(tmp_path: Path) -> None:
    for name in ("R", "MC"):
        StateFile(state_path(tmp_path, PLAN, name), PLAN, name).write(a_state(1))
    (tmp_path / "other_cell-R.state.json").write_text("{}")
    removed = clear_states(tmp_path, PLAN.cell.name, ("system", "R", "MC", "CV1"))
    assert sorted(p.name for p in removed) == ["robot_cell-MC.state.json", "robot_cell-R.state.json"]
    assert [p.name for p in tmp_path.iterdir()] == ["other_cell-R.state.json"]
