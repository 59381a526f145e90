"""The cell generator: deterministic, always a valid cell file, and covering what it promises."""

from __future__ import annotations

import itertools
import re
from collections import Counter
from pathlib import Path

import pytest

from plcnet.cell import load_cell
from plcnet.cell.load import parse_cell
from plcnet.cell.model import Cell, MachineKind, ResourcePolarity
from plcnet.testing.cells import FAULT_P_MAX, Limits, default_library_dir, generate_cell, main, write_cell

SEEDS = range(200)
IDENTIFIER = re.compile(r"[A-Za-z_][A-Za-z0-9_]*\Z")


@pytest.fixture(scope="module")
def cells() -> list[tuple[int, Cell]]:
    return [(seed, parse_cell(generate_cell(seed).text, f"seed {seed}")) for seed in SEEDS]


def test_the_same_seed_gives_the_same_file_and_other_seeds_other_files() -> None:
    assert generate_cell(7).text == generate_cell(7).text
    assert len({generate_cell(seed).text for seed in range(20)}) == 20


def test_every_generated_cell_loads(cells: list[tuple[int, Cell]]) -> None:
    assert len(cells) == len(SEEDS)


def test_the_machines_are_what_a_cell_needs(cells: list[tuple[int, Cell]]) -> None:
    for seed, cell in cells:
        kinds = Counter(m.kind for m in cell.machines)
        assert 1 <= kinds[MachineKind.ROBOT] <= 4, seed
        assert 0 <= kinds[MachineKind.MACHINING_CENTER] <= 4, seed
        assert kinds[MachineKind.CONVEYOR] == 2, seed
        ids = [cell.system.node, *(m.node for m in cell.machines)]
        assert len(set(ids)) == len(ids) and all(1 <= i <= 127 for i in ids), seed
        assert all(IDENTIFIER.match(m.name) and not m.name.endswith("_DEV") for m in cell.machines), seed
        for machine in cell.machines:
            assert any(machine.name in op.machines for op in cell.operations), (seed, machine.name)
            assert 1 <= machine.scan_ms <= 20, seed
            assert cell.system.heartbeat_ms > machine.scan_ms, seed
            for key, p in machine.fault_dict.items():
                value = dict(p)["p"] if key == "delay" else p
                assert 0 < value <= FAULT_P_MAX, (seed, machine.name, key)


def test_workplaces_positions_and_homes(cells: list[tuple[int, Cell]]) -> None:
    for seed, cell in cells:
        owners = Counter(w.machine for w in cell.workplaces)
        for machine in cell.machines:
            expected = 0 if machine.kind is MachineKind.ROBOT else 1
            assert owners[machine.name] == expected, (seed, machine.name)
            if machine.kind is MachineKind.ROBOT:
                assert machine.home in cell.position_names, (seed, machine.name)
        assert all(w.approach in cell.position_names for w in cell.workplaces), seed


def test_the_task_walks_conveyor_machining_centers_conveyor(cells: list[tuple[int, Cell]]) -> None:
    for seed, cell in cells:
        ops = cell.operations
        assert ops[0].subtask == "carry_in" and ops[-1].subtask == "carry_out", seed
        owner = {w.name: w.machine for w in cell.workplaces}
        for op in ops:
            if op.subtask == "handover":
                params = dict(op.params)
                assert cell.meets(params["giver_at"]) == params["taker_at"], seed
                robots = [m for m in op.machines if cell.machine(m).kind is MachineKind.ROBOT]
                assert len(robots) == 2, seed
            if op.subtask == "transfer":
                assert {owner[op.source], owner[op.target]} < set(op.machines), seed
        runs: list[list[int]] = []
        for op in ops:
            if op.subtask == "process":
                program = int(dict(op.params).get("program", 0))
                assert 0 <= program <= 255, seed
                if runs and ops[ops.index(op) - 1].subtask == "process":
                    runs[-1].append(program)
                else:
                    runs.append([program])
        assert all(len(set(run)) == len(run) <= 2 for run in runs), seed


def test_the_seeds_cover_every_choice(cells: list[tuple[int, Cell]]) -> None:
    seen: Counter[str] = Counter()
    for _, cell in cells:
        kinds = Counter(m.kind for m in cell.machines)
        seen[f"robots {kinds[MachineKind.ROBOT]}"] += 1
        seen[f"mcs {kinds[MachineKind.MACHINING_CENTER]}"] += 1
        seen.update(f"subtask {op.subtask}" for op in cell.operations)
        seen.update(f"rule {rule.rule.value}" for rule in cell.arbitration)
        seen.update(f"resource {m.resource.value}" for m in cell.machines)
        seen.update("faults" for m in cell.machines if m.faults)
        processes = [op for op in cell.operations if op.subtask == "process"]
        if any(a.source == b.source for a, b in itertools.pairwise(processes)):
            seen["two processes in a row"] += 1
        if any(op.roles for op in cell.operations):
            seen["roles named"] += 1
        if any(op.subtask == "handover" and not op.roles for op in cell.operations):
            seen["roles inferred"] += 1
    expected = (
        [f"robots {n}" for n in range(1, 5)] + [f"mcs {n}" for n in range(5)]
        + [f"subtask {s}" for s in ("carry_in", "carry_out", "transfer", "handover", "process")]
        + [f"rule {r}" for r in ("order", "priority", "rotation")]
        + [f"resource {p.value}" for p in ResourcePolarity]
        + ["faults", "two processes in a row", "roles named", "roles inferred"]
    )
    assert [what for what in expected if not seen[what]] == []


def test_small_limits_keep_cells_small() -> None:
    for seed in range(50):
        cell = parse_cell(generate_cell(seed, Limits.small()).text, "small")
        kinds = Counter(m.kind for m in cell.machines)
        assert kinds[MachineKind.ROBOT] <= 2 and kinds[MachineKind.MACHINING_CENTER] <= 2


def test_a_written_cell_finds_the_repository_library(tmp_path: Path) -> None:
    path = write_cell(generate_cell(3), tmp_path / "x")
    cell = load_cell(path)
    library = (path.parent / cell.library).resolve()
    assert library == default_library_dir() and (library / "transfer.yaml").is_file()


def test_the_command_line_writes_the_cell_of_a_seed(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["11", "-o", str(tmp_path), "--small"]) == 0
    assert (tmp_path / "cell.yaml").read_text() == generate_cell(11, Limits.small()).text
    assert "seed 11:" in capsys.readouterr().out
