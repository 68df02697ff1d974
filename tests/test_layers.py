"""Layer contracts: physics, drivers and storage never import Qt or the application layer."""
from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
QT = ("PySide6", "pyqtgraph", "shiboken6")
FORBIDDEN = {
    "fits": QT + ("workbench", "drivers"),
    "sessions": QT + ("workbench", "drivers", "fits"),
    "drivers": QT + ("workbench",),
    "workbench/vehicle": QT + ("workbench.gui",),
    # the window is a thin layer over the same library the CLI calls, never over the CLI
    "workbench/gui": ("workbench.commands",),
}


def imported_modules(path: Path):
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield alias.name, node.lineno
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            yield node.module, node.lineno


@pytest.mark.parametrize("package", sorted(FORBIDDEN))
def test_layer_imports(package):
    offenders = []
    for path in sorted((ROOT / package).rglob("*.py")):
        for module, line in imported_modules(path):
            if any(module == bad or module.startswith(bad + ".") for bad in FORBIDDEN[package]):
                offenders.append(f"{path.relative_to(ROOT)}:{line} imports {module}")
    assert not offenders, "\n".join(offenders)


PROJECT = ("fits", "sessions", "drivers", "workbench")


def imported_names(path: Path):
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            for alias in node.names:
                yield node.module, alias.name, node.lineno


@pytest.mark.parametrize("package", PROJECT)
def test_no_module_imports_another_ones_private_names(package):
    """A name with a leading underscore belongs to its module: what another module needs is
    public (the kernel's `coefficients_at`, the driver's `driver_problem`)."""
    offenders = []
    for path in sorted((ROOT / package).rglob("*.py")):
        for module, name, line in imported_names(path):
            if module.split(".")[0] in PROJECT and name.startswith("_") \
                    and not name.startswith("__"):
                offenders.append(f"{path.relative_to(ROOT)}:{line} imports {module}.{name}")
    assert not offenders, "\n".join(offenders)


def test_the_contract_itself_catches_a_violation(tmp_path):
    bad = tmp_path / "bad.py"
    bad.write_text("from PySide6 import QtWidgets\n")
    assert [m for m, _ in imported_modules(bad)] == ["PySide6"]
