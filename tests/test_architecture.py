"""The house rules of DESIGN.md / docs/architecture.md, checked on the source tree.

- no module imports another module's private name (``from loc2d.x import _y``), nor reaches one by
  ``getattr(module, "_name")``;
- imports go only downward through the layers, with no cycles;
- no module over ~500 lines;
- docstrings and comments cite papers, equations and datasets, not issue numbers;
- ``loc2d --help`` imports neither numba nor matplotlib.
"""

from __future__ import annotations

import ast
import re
import subprocess
import sys
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src" / "loc2d"
MAX_LINES = 520  # "~500": a little slack for a docstring, never a second module's worth

#: Layer of each top-level package/module (higher may import lower, never the reverse).
LAYERS = {
    "cli": 9,
    "bench": 9,
    "experiments": 8,
    "io": 7,
    "plot": 7,
    "sim": 6,
    "estimation": 5,
    "features": 4,
    "sensors": 3,
    "maps": 2,
    "geometry": 1,
    "sets": 1,
    "testing": 1,
}


def _modules() -> list[tuple[str, Path, ast.Module]]:
    out = []
    for f in sorted(SRC.rglob("*.py")):
        parts = f.relative_to(SRC.parent).with_suffix("").parts
        name = ".".join(parts).removesuffix(".__init__")
        out.append((name, f, ast.parse(f.read_text(encoding="utf-8"))))
    return out


MODULES = _modules()


def _imports(tree: ast.Module) -> list[ast.ImportFrom]:
    return [
        n for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and (n.module or "").startswith("loc2d")
    ]


def test_no_private_name_is_imported_across_modules():
    bad = []
    for name, f, tree in MODULES:
        for node in _imports(tree):
            if node.module == name:
                continue
            for alias in node.names:
                if alias.name.startswith("_") and not alias.name.startswith("__"):
                    bad.append(f"{f.relative_to(SRC)}: {node.module}.{alias.name}")
    assert not bad, "private names imported across modules:\n" + "\n".join(bad)


def test_no_getattr_reaches_a_private_name():
    bad = []
    for _, f, tree in MODULES:
        for node in ast.walk(tree):
            if (
                isinstance(node, ast.Call)
                and isinstance(node.func, ast.Name)
                and node.func.id == "getattr"
                and len(node.args) >= 2
                and isinstance(node.args[1], ast.Constant)
                and isinstance(node.args[1].value, str)
                and node.args[1].value.startswith("_")
                and not node.args[1].value.startswith("__")
            ):
                bad.append(f"{f.relative_to(SRC)}:{node.lineno}: getattr(..., {node.args[1].value!r})")
    assert not bad, "\n".join(bad)


def _layer(module: str) -> int | None:
    parts = module.split(".")
    if len(parts) < 2:
        return None
    return LAYERS.get(parts[1])


def test_imports_go_only_downward():
    bad = []
    for name, f, tree in MODULES:
        mine = _layer(name)
        if mine is None:
            continue
        for node in _imports(tree):
            theirs = _layer(node.module or "")
            if theirs is not None and theirs > mine:
                bad.append(f"{f.relative_to(SRC)} (layer {mine}) imports {node.module} (layer {theirs})")
    assert not bad, "\n".join(bad)


def test_no_import_cycles_between_packages():
    edges: dict[str, set[str]] = {}
    for name, _, tree in MODULES:
        src = name.split(".")[1] if "." in name else name
        for node in _imports(tree):
            parts = (node.module or "").split(".")
            if len(parts) > 1 and parts[1] != src:
                edges.setdefault(src, set()).add(parts[1])

    def reach(a: str, seen: set[str]) -> set[str]:
        for b in edges.get(a, ()):
            if b not in seen:
                seen.add(b)
                reach(b, seen)
        return seen

    cycles = sorted(a for a in edges if a in reach(a, set()) and not a.startswith("_"))
    assert not cycles, f"packages on an import cycle: {cycles}"


def test_no_module_is_over_about_500_lines():
    big = [
        f"{f.relative_to(SRC)}: {n}"
        for _, f, _ in MODULES
        if (n := len(f.read_text(encoding="utf-8").splitlines())) > MAX_LINES
    ]
    assert not big, "modules over ~500 lines:\n" + "\n".join(big)


def test_docstrings_cite_papers_not_issue_numbers():
    pattern = re.compile(r"\b[Ii]ssues? #?\d+\b")
    bad = [
        f"{f.relative_to(SRC)}:{i}: {line.strip()}"
        for _, f, _ in MODULES
        for i, line in enumerate(f.read_text(encoding="utf-8").splitlines(), start=1)
        if pattern.search(line)
    ]
    assert not bad, "\n".join(bad)


@pytest.mark.parametrize("argv", [["--help"], ["localize", "--help"], ["mrclam", "--help"]])
def test_help_imports_neither_numba_nor_matplotlib(argv):
    code = (
        "import sys\n"
        "from loc2d.cli import main\n"
        "try:\n"
        f"    main({argv!r})\n"
        "except SystemExit:\n"
        "    pass\n"
        "print(sorted(m for m in ('numba', 'matplotlib') if m in sys.modules))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    loaded = out.stdout.strip().splitlines()[-1]
    assert loaded == "[]", f"loc2d {' '.join(argv)} imported {loaded}"
