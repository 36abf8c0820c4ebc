"""The import graph of runtime/ and nodes/ has no circle, and runtime/ never imports nodes/.

A circle (a imports b, b imports a, however deep or late) means two rooms that cannot be read,
tested or replaced one without the other; a newcomer meets it as an ImportError that depends
on which module was imported first. The graph is read from the source with ``ast``: every
``import`` counts, at module level, inside functions or under ``TYPE_CHECKING`` alike, since
each one is a dependency a reader has to follow.
"""

from __future__ import annotations

import ast
from collections.abc import Iterable, Mapping
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("runtime", "nodes")


def module_name(root: Path, path: Path) -> str:
    """The dotted name of the module in ``path`` (a package's ``__init__.py`` is the package)."""
    parts = list(path.relative_to(root).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def modules(root: Path, packages: Iterable[str]) -> dict[str, Path]:
    """Every module of ``packages`` under ``root``, by dotted name."""
    found = {}
    for package in packages:
        for path in sorted((root / package).rglob("*.py")):
            found[module_name(root, path)] = path
    return found


def imported(name: str, path: Path, known: Mapping[str, Path]) -> set[str]:
    """The modules of ``known`` that module ``name`` (file ``path``) imports, anywhere in it.

    ``from a.b import c`` imports ``a.b.c`` when that is a module, else ``a.b``; importing a
    module also imports the packages above it, so those count too.
    """
    is_package = path.name == "__init__.py"
    targets: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            targets.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:  # relative: from the package this module is in
                base = name.split(".")
                base = base[: len(base) - node.level + (1 if is_package else 0)]
                source = ".".join([*base, *([node.module] if node.module else [])])
            else:
                source = node.module or ""
            targets.add(source)
            targets.update(f"{source}.{alias.name}" for alias in node.names)
    out: set[str] = set()
    for target in targets:
        parts = target.split(".")
        out.update(".".join(parts[:i]) for i in range(1, len(parts) + 1))
    return {t for t in out if t in known and t != name}


def import_graph(root: Path, packages: Iterable[str] = PACKAGES) -> dict[str, set[str]]:
    """Each module of ``packages`` and the modules of those packages it imports."""
    known = modules(root, packages)
    return {name: imported(name, path, known) for name, path in known.items()}


def cycles(graph: Mapping[str, set[str]]) -> list[list[str]]:
    """The import circles of ``graph``: each strongly connected group of two or more modules
    (Tarjan's algorithm), as one circle through it, ``a -> b -> ... -> a``."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    groups: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            group = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                group.append(w)
                if w == v:
                    break
            if len(group) > 1:
                groups.append(sorted(group))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return [circle(graph, set(group)) for group in groups]


def circle(graph: Mapping[str, set[str]], group: set[str]) -> list[str]:
    """One path from the group's first module back to itself, inside the group (breadth first)."""
    start = min(group)
    paths = {start: [start]}
    frontier = [start]
    while frontier:
        nxt = []
        for v in frontier:
            for w in sorted(graph[v] & group):
                if w == start:
                    return [*paths[v], start]
                if w not in paths:
                    paths[w] = [*paths[v], w]
                    nxt.append(w)
        frontier = nxt
    raise AssertionError(f"{sorted(group)} is not strongly connected")


def test_runtime_and_nodes_import_no_circle() -> None:
    found = cycles(import_graph(ROOT))
    assert not found, "import circles:\n" + "\n".join(" -> ".join(c) for c in found)


def test_runtime_never_imports_nodes() -> None:
    graph = import_graph(ROOT)
    wrong = {m: sorted(t for t in ts if t.split(".")[0] == "nodes") for m, ts in graph.items()}
    wrong = {m: ts for m, ts in wrong.items() if m.split(".")[0] == "runtime" and ts}
    assert not wrong, f"runtime/ imports nodes/: {wrong}"


def test_the_graph_sees_a_circle_through_a_function_level_import(tmp_path: Path) -> None:
    """The check can fail: a circle closed only by an import inside a function, through a
    relative import and a package, is found and named."""
    pkg = tmp_path / "runtime"
    (pkg / "sub").mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "sub" / "__init__.py").write_text("")
    (pkg / "a.py").write_text("from runtime.sub import b\n")
    (pkg / "sub" / "b.py").write_text("from . import c\n")
    (pkg / "sub" / "c.py").write_text("def late():\n    from runtime import a\n    return a\n")
    (pkg / "d.py").write_text("import runtime.a\n")
    graph = import_graph(tmp_path, ("runtime",))
    assert graph["runtime.sub.b"] == {"runtime", "runtime.sub", "runtime.sub.c"}
    assert cycles(graph) == [["runtime.a", "runtime.sub.b", "runtime.sub.c", "runtime.a"]]


def test_today_s_tree_is_read_whole() -> None:
    """The graph holds every module and the imports a reader sees (not an empty pass)."""
    graph = import_graph(ROOT)
    assert {"runtime.cli", "runtime.process", "nodes.thrusters"} <= set(graph)
    assert "runtime.config" in graph["nodes.thrusters"]
