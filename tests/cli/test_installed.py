"""plcnet installed from its wheel (`pip install .`, not editable) runs cells without the checkout.

Why: every run needs the shipped DBC files (`dbc/`) and generated cells the subtask library
(`cells/library/`), which live beside the package in the repository; a wheel carries copies as
data files (`share/plcnet/`, plcnet/cell/shipped.py). The wheel is installed into an environment of
its own that borrows this one's dependencies (a path line, not a site folder: this environment's
editable plcnet stays out of it), and run from a folder outside the checkout.
"""

from __future__ import annotations

import subprocess
import sys
import sysconfig
import venv
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def installed(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The python of an environment with only the wheel of this checkout installed."""
    folder = tmp_path_factory.mktemp("installed")
    wheels = folder / "wheels"
    subprocess.run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "-w", str(wheels), str(ROOT)],
                   check=True, capture_output=True, text=True)
    (wheel,) = wheels.glob("plcnet-*.whl")
    env = folder / "env"
    venv.create(env, with_pip=False)
    python = env / "bin" / "python"
    site = Path(subprocess.run([str(python), "-c", "import sysconfig; print(sysconfig.get_path('purelib'))"],
                               check=True, capture_output=True, text=True).stdout.strip())
    (site / "dependencies.pth").write_text(sysconfig.get_path("purelib") + "\n", encoding="utf-8")
    subprocess.run([sys.executable, "-m", "pip", "--python", str(python), "install", "-q", "--no-deps",
                    str(wheel)], check=True, capture_output=True, text=True)
    return python


def plcnet(python: Path, *argv: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run([str(python), "-m", "plcnet", *argv], capture_output=True, text=True, cwd=cwd,
                          timeout=300)


def test_the_installed_package_is_the_wheels_not_the_checkout(installed: Path, tmp_path: Path) -> None:
    where = subprocess.run([str(installed), "-c", "import plcnet; print(plcnet.__file__)"],
                           capture_output=True, text=True, cwd=tmp_path, check=True).stdout
    assert str(ROOT) not in where and "site-packages" in where, where


def test_an_installed_plcnet_runs_the_shipped_cells_and_a_cell_of_the_checkout(
    installed: Path, tmp_path: Path
) -> None:
    shipped = installed.parents[1] / "share" / "plcnet" / "cells" / "robot_cell.yaml"
    assert shipped.is_file()
    for cell in (shipped, ROOT / "cells" / "two_step_line.yaml"):
        done = plcnet(installed, "run", str(cell), "--clock", "sim", "--workpieces", "2",
                      "--record", str(tmp_path / f"{cell.stem}.mcap"), cwd=tmp_path)
        assert done.returncode == 0, done.stderr[-2000:]
        assert "2 workpieces out" in done.stdout, done.stdout
        verified = plcnet(installed, "replay", "--verify", str(tmp_path / f"{cell.stem}.mcap"), cwd=tmp_path)
        assert verified.returncode == 0, verified.stdout[-2000:] + verified.stderr[-2000:]


def test_an_installed_plcnet_generates_a_cell_on_the_shipped_library(installed: Path, tmp_path: Path) -> None:
    made = subprocess.run([str(installed), "-m", "plcnet.testing.cells", "--small", "-o", str(tmp_path), "7"],
                          capture_output=True, text=True, cwd=tmp_path)
    assert made.returncode == 0, made.stderr[-2000:]
    cell = tmp_path / "cell.yaml"
    assert str(ROOT) not in cell.read_text(encoding="utf-8")  # its library is the installed one
    checked = plcnet(installed, "check", str(cell), cwd=tmp_path)
    assert checked.returncode == 0, checked.stdout[-2000:] + checked.stderr[-2000:]


def test_an_installed_plcnet_checks_a_cell_written_elsewhere_on_its_shipped_library(
    installed: Path, tmp_path: Path
) -> None:
    shipped = installed.parents[1] / "share" / "plcnet" / "cells" / "robot_cell.yaml"
    own = tmp_path / "own.yaml"
    own.write_text(shipped.read_text(encoding="utf-8"), encoding="utf-8")  # no library beside it
    done = plcnet(installed, "check", str(own), cwd=tmp_path)
    assert done.returncode == 0 and "result: PASS" in done.stdout, done.stdout[-2000:] + done.stderr[-2000:]
