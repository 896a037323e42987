"""The package's shape: small modules and no import cycles between them.

Import cycles are found on the module-level imports of every module under ``src/hiwe`` (imports inside functions
are the deliberate lazy ones: optional dependencies and backends loaded by name). ``import a.b`` counts as an
edge to ``a.b`` only; a package's own ``__init__`` importing its submodules is not a cycle with them.
"""

from __future__ import annotations

import ast
from pathlib import Path

SRC = Path(__file__).resolve().parents[1] / "src"
MAX_LINES = 400


def _modules() -> dict[str, Path]:
    mods = {}
    for path in (SRC / "hiwe").rglob("*.py"):
        parts = list(path.relative_to(SRC).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts.pop()
        mods[".".join(parts)] = path
    return mods


def _module_level_imports(path: Path, name: str, mods: dict[str, Path]) -> set[str]:
    tree = ast.parse(path.read_text())
    is_pkg = path.name == "__init__.py"
    out: set[str] = set()
    for node in tree.body:  # module level only (not inside functions or `if TYPE_CHECKING:`)
        targets: list[str] = []
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                pkg = name.split(".") if is_pkg else name.split(".")[:-1]
                pkg = pkg[: len(pkg) - node.level + 1]
                base = ".".join(pkg + ([base] if base else []))
            targets = [f"{base}.{a.name}" if f"{base}.{a.name}" in mods else base for a in node.names]
        out |= {t for t in targets if t in mods and t != name}
    return out


def import_graph() -> dict[str, set[str]]:
    """Module -> the hiwe modules it imports at module level."""
    mods = _modules()
    return {name: _module_level_imports(path, name, mods) for name, path in mods.items()}


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components with more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in graph:
        if v not in index:
            visit(v)
    return out


def test_no_import_cycles():
    graph = import_graph()
    assert "hiwe.pipeline" in graph and graph["hiwe.pipeline"]  # the graph is real
    assert cycles(graph) == []


def test_the_cycle_finder_finds_a_cycle():
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]


def test_no_module_above_the_size_limit():
    big = {str(p.relative_to(SRC)): n for p in (SRC / "hiwe").rglob("*.py")
           if (n := len(p.read_text().splitlines())) > MAX_LINES}
    assert big == {}


def test_stage_packages_do_not_import_the_orchestrator():
    graph = import_graph()
    stages = ("hiwe.perception", "hiwe.geometry", "hiwe.planning", "hiwe.grasping", "hiwe.motion")
    offenders = {m for m, deps in graph.items() if m.startswith(stages) and "hiwe.pipeline" in deps}
    assert offenders == set()
