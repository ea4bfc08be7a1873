"""The package's import graph: imports flow one way through the layers, and nothing imports in a circle.

Layers, lowest first (docs/api.md, "Layers"): objects → grippers → sim (and observe) → search → dataset → report →
pipeline, then bench and cli on top. A module may import its own package and any lower layer,
never a higher one. ``qdgset`` itself (the version), the modules directly under ``qdgset/``
(shared helpers such as ``qdgset.errors`` and ``qdgset.util``) and every ``errors`` module are at
the bottom: anyone may import them, and they import only each other.

The graph is read from the source files (``ast``), so it holds every import, including the ones
inside functions that keep start-up light: a lazy import is still a dependency. It extends the
runtime check of tests/search (importing ``qdgset.search`` loads no dataset or pipeline module) to
every layer.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src"
PKG = SRC / "qdgset"

#: Layer rank of each top-level package (higher may import lower).
LAYERS = {
    "objects": 1,
    "grippers": 2,
    "sim": 3,
    "observe": 3,
    "learn": 3,
    "search": 4,
    "dataset": 5,
    "report": 6,
    "pipeline": 7,
    "bench": 8,
    "cli": 9,
    "__main__": 9,
}
#: Module names (last component) that sit below every layer.
BOTTOM_NAMES = {"errors", "util", "utils"}

# Imports we know break the rules and have not fixed yet, as (importer, imported) module pairs.
# Only modules of qdgset.sim and qdgset.search may appear here: those two packages are being
# rewritten (the trial protocol work and the search work of issue 12), and whoever finishes that
# rewrite empties these sets. Everything else must pass with no exception.
ALLOWED_UPWARD: set[tuple[str, str]] = set()
ALLOWED_CYCLE_MODULES: set[str] = set()


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(SRC).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _modules() -> dict[str, Path]:
    return {_module_name(p): p for p in sorted(PKG.rglob("*.py"))}


def _resolve_relative(importer: str, is_pkg: bool, level: int, module: str | None) -> str:
    base = importer.split(".")
    if not is_pkg:
        base = base[:-1]
    if level > 1:
        base = base[: len(base) - (level - 1)]
    return ".".join(base + ([module] if module else []))


def import_graph() -> dict[str, set[str]]:
    """``{module: {qdgset modules it imports}}``; ``from pkg import name`` counts as importing the
    submodule ``pkg.name`` when there is one, else ``pkg``."""
    mods = _modules()
    graph: dict[str, set[str]] = {}
    for name, path in mods.items():
        deps: set[str] = set()
        tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                for alias in node.names:
                    if alias.name == "qdgset" or alias.name.startswith("qdgset."):
                        deps.add(alias.name)
            elif isinstance(node, ast.ImportFrom):
                if node.level:
                    target = _resolve_relative(name, path.name == "__init__.py", node.level, node.module)
                else:
                    target = node.module or ""
                if not (target == "qdgset" or target.startswith("qdgset.")):
                    continue
                for alias in node.names:
                    sub = f"{target}.{alias.name}"
                    deps.add(sub if sub in mods else target)
        deps.discard(name)
        graph[name] = {d for d in deps if d in mods}
    return graph


def layer(module: str) -> int:
    parts = module.split(".")
    if module == "qdgset" or parts[-1] in BOTTOM_NAMES:
        return 0
    top = parts[1]
    if len(parts) == 2 and top != "__main__" and not (PKG / top).is_dir():
        return 0  # a helper module directly under qdgset/
    if top not in LAYERS:
        raise AssertionError(f"{module}: not in any layer; add its package to LAYERS in {__file__}")
    return LAYERS[top]


def _package(module: str) -> str:
    parts = module.split(".")
    return ".".join(parts[:2])


def test_every_module_has_a_layer():
    for m in _modules():
        layer(m)


def test_no_upward_import():
    bad = []
    for importer, deps in sorted(import_graph().items()):
        for dep in sorted(deps):
            if (importer, dep) in ALLOWED_UPWARD:
                continue
            li, ld = layer(importer), layer(dep)
            if li == 0 and ld != 0:
                bad.append(f"{importer} (bottom) imports {dep}")
            elif ld > li and _package(importer) != _package(dep):
                bad.append(f"{importer} (layer {li}) imports {dep} (layer {ld})")
    assert not bad, "imports against the layer order:\n" + "\n".join(bad)


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan's algorithm)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []
    counter = [0]

    def visit(v: str) -> None:
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in sorted(graph.get(v, ())):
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

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_no_import_cycle():
    bad = [c for c in _cycles(import_graph()) if not set(c) <= ALLOWED_CYCLE_MODULES]
    assert not bad, "import cycles:\n" + "\n".join(" <-> ".join(c) for c in bad)


def test_allow_lists_name_only_sim_and_search():
    for pair in ALLOWED_UPWARD:
        assert _package(pair[0]) in ("qdgset.sim", "qdgset.search"), pair
    for m in ALLOWED_CYCLE_MODULES:
        assert _package(m) in ("qdgset.sim", "qdgset.search"), m


@pytest.mark.parametrize(
    "graph, expected",
    [
        ({"a": {"b"}, "b": {"a"}}, [["a", "b"]]),
        ({"a": {"b"}, "b": {"c"}, "c": set()}, []),
        ({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}, [["a", "b", "c"]]),
    ],
)
def test_cycle_finder(graph, expected):
    assert _cycles(graph) == expected


def test_graph_sees_lazy_and_from_imports():
    g = import_graph()
    # a function-level import counts, and `from pkg import submodule` names the submodule
    assert "qdgset.search.geometry" in g["qdgset.search.spaces"]
    assert "qdgset.sim.trial" in g["qdgset.dataset.acronym"]
