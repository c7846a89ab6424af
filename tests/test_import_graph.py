"""The core package's imports only point down (docs/decisions.md, "Architecture of the stages", 8):
no module imports, directly or through others, a module that imports it back. Every import counts,
those for type hints only and those inside functions too, as a reader follows them all."""

from __future__ import annotations

import ast
from pathlib import Path
from typing import Dict, List, Set

PACKAGE_DIR = Path(__file__).resolve().parents[1] / "framework" / "labelprop"


def module_name(path: Path) -> str:
    parts = list(path.relative_to(PACKAGE_DIR.parent).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def imported_modules(path: Path, known: Set[str], package: str = "") -> Set[str]:
    """The package's modules that ``path`` imports anywhere in its code (``from a.b import c`` names
    the module ``a.b.c`` when that is one, else ``a.b``; a relative import is resolved against
    ``package``, the dotted package ``path`` lies in); a package's ``__init__`` is left out as a
    target, as it only hands names on."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    found: Set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:  # from . import x / from ..y import z
                parent = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join(parent + ([base] if base else []))
            names = [f"{base}.{alias.name}" for alias in node.names] + [base]
        else:
            continue
        for name in names:
            if name in known:
                found.add(name)
                break
    return found


def import_graph() -> Dict[str, Set[str]]:
    files = {module_name(p): p for p in PACKAGE_DIR.rglob("*.py")}
    modules = {name for name, p in files.items() if p.name != "__init__.py"}
    return {name: imported_modules(files[name], modules, name.rpartition(".")[0]) - {name} for name in sorted(modules)}


def cycle_in(graph: Dict[str, Set[str]]) -> List[str]:
    """One import loop of ``graph`` as a list of modules (first == last), or [] when there is none."""
    state: Dict[str, int] = {}  # 1: on the current path, 2: done
    path: List[str] = []

    def visit(node: str) -> List[str]:
        state[node] = 1
        path.append(node)
        for nxt in sorted(graph.get(node, ())):
            if state.get(nxt) == 1:
                return path[path.index(nxt):] + [nxt]
            if nxt not in state:
                loop = visit(nxt)
                if loop:
                    return loop
        path.pop()
        state[node] = 2
        return []

    for start in graph:
        if start not in state:
            loop = visit(start)
            if loop:
                return loop
    return []


def test_the_core_package_has_no_import_loop():
    graph = import_graph()
    assert len(graph) > 50 and graph["labelprop.builtin.propagator.fast"]  # the walk saw the package
    loop = cycle_in(graph)
    assert not loop, "import loop: " + " -> ".join(loop)


def test_the_loop_finder_finds_a_loop_through_a_function_level_import(tmp_path):
    """The check would see a loop made by an import inside a function (the kind that hides best)."""
    a = tmp_path / "a.py"
    a.write_text("from labelprop.b import x\n")
    b = tmp_path / "b.py"
    b.write_text("def f():\n    from labelprop.a import y\n")
    known = {"labelprop.a", "labelprop.b"}
    graph = {"labelprop.a": imported_modules(a, known), "labelprop.b": imported_modules(b, known)}
    assert cycle_in(graph) == ["labelprop.a", "labelprop.b", "labelprop.a"]
    assert cycle_in({"labelprop.a": {"labelprop.b"}, "labelprop.b": set()}) == []
    c = tmp_path / "c.py"
    c.write_text("from . import a\nfrom .b import x\n")  # relative imports count too
    assert imported_modules(c, known, package="labelprop") == known
