"""Imports flow one way: learning <- domains <- experiments <- study / cli; no I/O in the core."""

import ast
import pathlib

import pytest

PACKAGE = pathlib.Path(__file__).resolve().parents[1] / "src" / "richpref"
LAYERS = {
    "learning": set(),
    "toy": {"learning"},
    "driving": {"learning"},
    "experiments": {"learning", "toy", "driving"},
    "study": {"learning", "toy", "driving", "experiments"},
    "cli": {"learning", "toy", "driving", "experiments", "study"},
}
IO_MODULES = {"os", "io", "pathlib", "json", "pickle", "logging", "sys", "shutil", "subprocess"}


def _imports(path: pathlib.Path) -> set[str]:
    names = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module:
            names.add(node.module)
    return names


def _layer(path: pathlib.Path) -> str:
    return path.relative_to(PACKAGE).parts[0].removesuffix(".py")


MODULES = sorted(p for p in PACKAGE.rglob("*.py") if _layer(p) in LAYERS)


@pytest.mark.parametrize("path", MODULES, ids=lambda p: str(p.relative_to(PACKAGE)))
def test_imports_flow_one_way(path):
    layer = _layer(path)
    for name in _imports(path):
        parts = name.split(".")
        if parts[0] != "richpref" or len(parts) < 2 or parts[1] == layer:
            continue
        if parts[1] in LAYERS:
            assert parts[1] in LAYERS[layer], f"{path.name}: {layer} must not import {name}"


def test_learning_core_does_no_io():
    for path in (PACKAGE / "learning").rglob("*.py"):
        tree = ast.parse(path.read_text())
        tops = {name.split(".")[0] for name in _imports(path)}
        assert not tops & IO_MODULES, f"{path.name} imports {tops & IO_MODULES}"
        calls = [
            n
            for n in ast.walk(tree)
            if isinstance(n, ast.Call) and getattr(n.func, "id", None) in {"print", "open"}
        ]
        assert not calls, f"{path.name} calls print/open"
