"""Lower layers never import upper ones (DESIGN.md, "Layers"), checked on the source itself."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "plcnet"

# What each layer may import of plcnet besides itself.
BASE = {"errors", "yamldoc", "clock"}
ALLOWED: dict[str, set[str]] = {
    "net": {"errors", "yamldoc"},
    "cell": BASE | {"net"},
    "design": BASE | {"net", "cell"},
    "fieldbus": BASE | {"cell"},
    "devices": BASE | {"cell", "fieldbus"},
    "control": BASE | {"net", "cell", "fieldbus"},
    "trace": BASE,
    "rulebook": BASE | {"net", "cell", "design", "fieldbus", "devices"},
    "runtime": BASE | {"net", "cell", "design", "control", "fieldbus", "devices", "trace", "rulebook"},
    # Beside runtime: it reads plans and writes sources, it never runs them.
    "codegen": BASE | {"net", "cell", "design", "control", "fieldbus", "devices"},
    "testing": BASE | {"net", "cell", "design", "control", "fieldbus", "devices", "trace", "runtime",
                       "rulebook"},
    # Beside testing and cli, at the top: it runs cells under faults with the testing tools.
    "fuzz": BASE | {"net", "cell", "design", "control", "fieldbus", "devices", "trace", "runtime",
                    "rulebook", "testing"},
    "cli": None,  # the top: anything
}


def plcnet_imports(path: Path) -> set[str]:
    """The first component after `plcnet.` of every import in a module."""
    found: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        names: list[str] = []
        if isinstance(node, ast.Import):
            names = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names = [node.module]
        for name in names:
            parts = name.split(".")
            if parts[0] == "plcnet" and len(parts) > 1:
                found.add(parts[1])
    return found


@pytest.mark.parametrize("layer", sorted(ALLOWED))
def test_a_layer_imports_only_the_layers_below_it(layer: str) -> None:
    allowed = ALLOWED[layer]
    files = sorted((PACKAGE / layer).rglob("*.py"))
    assert files
    if allowed is None:
        return
    wrong = {
        f"{path.relative_to(PACKAGE)} imports plcnet.{name}"
        for path in files
        for name in plcnet_imports(path) - allowed - {layer}
    }
    assert sorted(wrong) == []


def test_every_package_is_in_a_layer() -> None:
    packages = {p.name for p in PACKAGE.iterdir() if p.is_dir() and (p / "__init__.py").exists()}
    assert packages == set(ALLOWED)


def test_the_checker_sees_a_forbidden_import(tmp_path: Path) -> None:
    module = tmp_path / "m.py"
    module.write_text("from plcnet.control.node import ControllerNode\nimport plcnet.devices.plant\n")
    assert plcnet_imports(module) == {"control", "devices"}
