"""The package's import graph has no cycle (module-level and function-level imports alike).

Every ``import`` and ``from ... import`` statement of every module of ``clearance/`` counts,
wherever it stands (inside functions too: an import hidden in a function is still a
dependency).  ``from package import name`` is an edge to the submodule ``package.name`` when
that is a module, else to the package.  Cycles between a package's ``__init__`` and its own
submodules count like any other.
"""

from __future__ import annotations

import ast
from pathlib import Path

PKG = Path(__file__).resolve().parents[1] / "clearance"

#: Cycles left on purpose, each with the reason; the test fails on any other cycle and on an
#: allowed cycle that no longer exists (so the list stays true).
ALLOWED: dict[frozenset[str], str] = {}


def _modules() -> dict[str, Path]:
    out = {}
    for f in PKG.rglob("*.py"):
        rel = f.relative_to(PKG.parent).with_suffix("")
        parts = list(rel.parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = f
    return out


def import_graph() -> dict[str, set[str]]:
    """``module -> modules of the package it imports`` (every import statement)."""
    mods = _modules()
    graph: dict[str, set[str]] = {m: set() for m in mods}
    for m, f in mods.items():
        is_pkg = f.name == "__init__.py"
        for node in ast.walk(ast.parse(f.read_text(encoding="utf-8"))):
            targets: list[str] = []
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    here = m.split(".") if is_pkg else m.split(".")[:-1]
                    here = here[:len(here) - node.level + 1]
                    base = ".".join(here + ([base] if base else []))
                for a in node.names:
                    sub = f"{base}.{a.name}"
                    targets.append(sub if sub in mods else base)
            for t in targets:
                while t and t not in mods:
                    t = t.rpartition(".")[0]
                if t and t != m and t.startswith("clearance"):
                    graph[m].add(t)
    return graph


def find_cycles(graph: dict[str, set[str]]) -> list[frozenset[str]]:
    """The strongly connected components of more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[frozenset[str]] = []
    counter = [0]

    def visit(v: str) -> None:
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = set()
            while True:
                w = stack.pop()
                on.discard(w)
                comp.add(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(frozenset(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_the_graph_sees_function_level_imports():
    g = import_graph()
    # clearance.cli imports the campaign layer inside its command functions only
    assert "clearance.campaign" in g["clearance.cli"]
    assert find_cycles({"a": {"b"}, "b": {"a"}, "c": set()}) == [frozenset({"a", "b"})]


def test_no_import_cycle():
    cycles = find_cycles(import_graph())
    unexpected = [sorted(c) for c in cycles if c not in ALLOWED]
    assert not unexpected, f"import cycles: {unexpected}"
    gone = [sorted(c) for c in ALLOWED if c not in cycles]
    assert not gone, f"allowed cycles that no longer exist (drop them from ALLOWED): {gone}"


#: The layers of the package (README "Architecture"), top first: a module imports only from
#: its own layer's package or from layers below it.  Modules not named here (io, config,
#: errors, rng, vmath, interrupts, examples, simd, _jit, _vrng, _version) stand beside the
#: layers and may be imported from anywhere.
LAYERS: tuple[tuple[str, ...], ...] = (
    ("cli", "__main__"),
    ("report", "verify", "export", "bench"),
    ("results",),
    ("tuning",),
    ("campaign", "lpv"),
    ("search",),
    ("simulation", "plot"),
    ("models", "fdd"),
)


def _layer(module: str) -> int | None:
    top = module.split(".")[1] if "." in module else ""
    return next((i for i, names in enumerate(LAYERS) if top in names), None)


def test_imports_point_down_the_layers():
    up = []
    for m, targets in import_graph().items():
        for t in targets:
            a, b = _layer(m), _layer(t)
            if a is not None and b is not None and b < a:
                up.append(f"{m} -> {t}")
    assert not up, f"imports that point up the layers: {up}"
