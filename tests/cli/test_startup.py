"""`plcnet` imports only the subcommand it runs, so a small tool starts small.

What is measured in benchmarks/startup.py (wall time against importing can, cantools and yaml)
rests on what is checked here: which modules a command loads.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from plcnet.cli import SUBCOMMANDS, build_parser

TABLE1 = Path(__file__).resolve().parents[2] / "cells" / "paper" / "table1.yaml"
HEAVY = ("can", "cantools", "scipy", "mcap", "plcnet.design", "plcnet.runtime", "plcnet.control")


def _loaded_after(argv: list[str]) -> tuple[int, set[str]]:
    code = (
        "import json, sys\n"
        "from plcnet.cli import main\n"
        f"status = main({argv!r})\n"
        "print(json.dumps([status, sorted(sys.modules)]), file=sys.stderr)\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    status, modules = json.loads(done.stderr.strip().splitlines()[-1])
    return status, set(modules)


def _heavy(modules: set[str]) -> list[str]:
    return sorted(m for m in modules if any(m == h or m.startswith(h + ".") for h in HEAVY))


def test_checking_a_small_net_loads_no_bus_no_design_and_no_scipy() -> None:
    status, modules = _loaded_after(["check", str(TABLE1)])
    assert status == 0
    assert _heavy(modules) == []
    assert "plcnet.cli.check" in modules
    assert not {f"plcnet.cli.{name}" for name in SUBCOMMANDS if name != "check"} & modules


def test_help_lists_every_subcommand_without_loading_one() -> None:
    done = subprocess.run([sys.executable, "-m", "plcnet", "--help"], capture_output=True, text=True,
                          check=True)
    for name, line in SUBCOMMANDS.items():
        assert name in done.stdout
        assert line.split()[0] in done.stdout
    code = "import sys\nimport plcnet.cli\nplcnet.cli.build_parser(['--help'])\nprint(sorted(sys.modules))"
    loaded = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert not [name for name in SUBCOMMANDS if f"'plcnet.cli.{name}'" in loaded]


@pytest.mark.parametrize("name", sorted(SUBCOMMANDS))
def test_each_subcommand_parses_as_in_the_full_parser(name: str) -> None:
    """The parser built for one subcommand gives it the same options as the parser of all."""
    full = build_parser()
    lazy = build_parser([name, "--help"])

    def options(parser: object) -> list[tuple[str, ...]]:
        sub = next(a for a in parser._actions if a.dest == "command")  # type: ignore[attr-defined]
        return [tuple(a.option_strings) or (a.dest,) for a in sub.choices[name]._actions]

    assert options(lazy) == options(full)
    assert len(options(lazy)) > 1


def test_version_is_the_installed_one() -> None:
    from importlib.metadata import version

    done = subprocess.run([sys.executable, "-m", "plcnet", "--version"], capture_output=True, text=True)
    assert done.returncode == 0
    assert done.stdout.strip() == f"plcnet {version('plcnet')}"
