"""The package layout's import contract (docs/architecture.md): layers and no cycles.

Every import counts, including those inside functions: a lazy import is still a
dependency. Imports through ``cli.PLUGIN_MODULES`` are by name at run time and are the one
sanctioned way for the command line to reach the layers above the master.
"""
from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1] / "ftcosim"

#: What each layer may import of ftcosim (besides itself and ftcosim._version).
ALLOWED = {
    "ftcosim.master": set(),
    "ftcosim.fmubuild": {"ftcosim.master"},
    "ftcosim.ssp": {"ftcosim.master", "ftcosim.fmubuild"},
    "ftcosim.paper": {"ftcosim.master", "ftcosim.fmubuild"},
    "ftcosim.campaign": {"ftcosim.master", "ftcosim.cli"},
    "ftcosim.results": {"ftcosim.master"},
    "ftcosim.tuning": {"ftcosim.master", "ftcosim.campaign"},
    "ftcosim.cli": {"ftcosim.master", "ftcosim.results"},
}
#: Layers that may use the master only through its public API (ftcosim.master itself).
PUBLIC_API_ONLY = ("ftcosim.paper", "ftcosim.campaign", "ftcosim.results", "ftcosim.tuning")


def _modules() -> dict[str, Path]:
    mods = {}
    for path in ROOT.rglob("*.py"):
        parts = list(path.relative_to(ROOT.parent).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        mods[".".join(parts)] = path
    return mods


MODULES = _modules()


def _imports(module: str) -> set[str]:
    """The ftcosim modules that ``module`` imports (package __init__s included)."""
    path = MODULES[module]
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    found = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join(anchor + ([base] if base else []))
            targets = [f"{base}.{a.name}" if f"{base}.{a.name}" in MODULES else base
                       for a in node.names]
        else:
            continue
        for target in targets:
            while target and target not in MODULES:
                target = target.rpartition(".")[0]
            if target and target != module:
                found.add(target)
    return found


GRAPH = {m: _imports(m) for m in MODULES}


def _layer(module: str) -> str | None:
    for layer in ALLOWED:
        if module == layer or module.startswith(layer + "."):
            return layer
    return None


def test_the_graph_is_read() -> None:
    # A broken reader would pass every contract below vacuously.
    assert "ftcosim.master.slaves" in GRAPH["ftcosim.master.system"]
    assert "ftcosim.master" in GRAPH["ftcosim.paper.reproduce"]
    assert len(MODULES) > 30


def test_no_import_cycles() -> None:
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    cycles = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        for w in sorted(GRAPH[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                cycles.append(sorted(comp))

    for v in sorted(GRAPH):
        if v not in index:
            visit(v)
    assert cycles == []


@pytest.mark.parametrize("layer", sorted(ALLOWED))
def test_layer_imports_only_what_it_may(layer: str) -> None:
    allowed = ALLOWED[layer] | {layer, "ftcosim._version"}
    # The top-level package ("ftcosim") is the users' face: it imports every layer.
    bad = sorted(f"{m} -> {t}" for m, targets in GRAPH.items() if _layer(m) == layer
                 for t in targets if t != "ftcosim._version" and _layer(t) not in allowed)
    assert bad == []


@pytest.mark.parametrize("layer", PUBLIC_API_ONLY)
def test_layer_uses_the_masters_public_api(layer: str) -> None:
    bad = sorted(f"{m} -> {t}" for m, targets in GRAPH.items() if _layer(m) == layer
                 for t in targets if t.startswith("ftcosim.master."))
    assert bad == []
