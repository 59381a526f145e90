"""A user's own project: a folder outside the repository with a cell and a test of it, run by pytest.

The test is the example of docs/testing.md, taken from the page itself, so the page shows code
that runs. Nothing in the folder names plcnet's fixtures: `hil_cell` comes from the plugin that
installing plcnet registers (the `pytest11` entry point).
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
PAGE = ROOT / "docs" / "testing.md"
EXAMPLE = "test_my_cell.py"


def example_test() -> str:
    """The python block of docs/testing.md that starts with `# test_my_cell.py`."""
    blocks = re.findall(r"```python\n(.*?)```", PAGE.read_text(encoding="utf-8"), flags=re.S)
    found = [block for block in blocks if block.startswith(f"# {EXAMPLE}\n")]
    assert len(found) == 1, f"{PAGE}: one python block starting '# {EXAMPLE}'"
    return found[0]


def user_project(folder: Path, test: str) -> Path:
    """`folder` as a user's project: their cell (and its library of subtask nets) and their test."""
    shutil.copy(ROOT / "cells" / "robot_cell.yaml", folder / "my_cell.yaml")
    shutil.copytree(ROOT / "cells" / "library", folder / "library")
    (folder / EXAMPLE).write_text(test, encoding="utf-8")
    return folder


def pytest_in(folder: Path, *args: str) -> subprocess.CompletedProcess[str]:
    """`python -m pytest` in `folder`, as the user runs it (no options of this test run passed on)."""
    env = {k: v for k, v in os.environ.items()
           if k not in ("PYTEST_ADDOPTS", "PYTEST_PLUGINS", "PYTEST_DISABLE_PLUGIN_AUTOLOAD")}
    return subprocess.run([sys.executable, "-m", "pytest", "-p", "no:cacheprovider", *args],
                          cwd=folder, env=env, capture_output=True, text=True, stdin=subprocess.DEVNULL)


@pytest.fixture
def project(tmp_path: Path) -> Path:
    assert not tmp_path.is_relative_to(ROOT)  # outside the repository: no conftest.py, no pyproject.toml
    return user_project(tmp_path, example_test())


def test_a_users_cell_test_passes_from_its_own_folder(project: Path) -> None:
    result = pytest_in(project)
    assert result.returncode == 0, result.stdout + result.stderr
    assert "1 passed" in result.stdout
    assert f"rootdir: {project}" in result.stdout  # judged as the user's project, not plcnet's


def test_the_users_test_fails_when_its_assertion_is_false(project: Path) -> None:
    test = project / EXAMPLE
    text = test.read_text(encoding="utf-8")
    true, false = "assert cell.faults() == []", "assert cell.faults() != []"
    assert true in text
    test.write_text(text.replace(true, false), encoding="utf-8")
    result = pytest_in(project)
    assert result.returncode == 1, result.stdout + result.stderr
    assert "1 failed" in result.stdout and "assert ([] != [])" in result.stdout


def test_without_the_plugin_there_is_no_fixture(project: Path) -> None:
    result = pytest_in(project, "-p", "no:plcnet")
    assert result.returncode == 1, result.stdout + result.stderr
    assert "fixture 'hil_cell' not found" in result.stdout
