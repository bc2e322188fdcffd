"""The package's layers (docs/architecture.md): no module imports a higher layer, no cycles.

Every ``import`` of a flexarm module is read from the source with ``ast``, the lazy ones
inside functions included (they are dependencies all the same), and checked against the
layer table below.  A new module must be given a layer here, which is the point: where it
belongs is decided when it is added.
"""

from __future__ import annotations

import ast
from pathlib import Path

import networkx as nx
import pytest

import flexarm

SRC = Path(flexarm.__file__).resolve().parent

#: layer of each top-level module or subpackage; a module may import its own layer and
#: those below it.  The package root (the public facade) is not a layer: nothing imports it.
LAYERS = {
    "flexarm.errors": 0, "flexarm._jit": 0, "flexarm._version": 0, "flexarm._design_cache": 0,
    "flexarm.arm": 1,
    "flexarm.control": 2,
    "flexarm.sim": 3,
    "flexarm.io": 4,
    "flexarm.scenario": 5,
    "flexarm.sweep": 6,
    "flexarm.reproduce": 7, "flexarm.cli": 7,
}


def _module_name(path: Path) -> str:
    rel = path.relative_to(SRC.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _layer(module: str) -> int:
    for prefix in sorted(LAYERS, key=len, reverse=True):
        if module == prefix or module.startswith(prefix + "."):
            return LAYERS[prefix]
    raise KeyError(module)


def _imports(path: Path) -> set[str]:
    """The flexarm modules that ``path`` imports (absolute names)."""
    name = _module_name(path)
    package = name if path.name == "__init__.py" else name.rsplit(".", 1)[0]
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found |= {a.name for a in node.names if a.name.split(".")[0] == "flexarm"}
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[:len(base) - node.level + 1]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            if mod.split(".")[0] != "flexarm":
                continue
            # "from . import kernel" imports the submodule flexarm.<pkg>.kernel
            for a in node.names:
                sub = f"{mod}.{a.name}"
                found.add(sub if (SRC.parent / (sub.replace(".", "/") + ".py")).exists()
                          or (SRC.parent / sub.replace(".", "/")).is_dir() else mod)
    found.discard(name)
    return found


def _graph() -> nx.DiGraph:
    g = nx.DiGraph()
    for path in sorted(SRC.rglob("*.py")):
        name = _module_name(path)
        g.add_node(name)
        for dep in _imports(path):
            g.add_edge(name, dep)
    return g


GRAPH = _graph()


def test_every_module_has_a_layer():
    missing = [m for m in GRAPH if m != "flexarm" and not _has_layer(m)]
    assert not missing, f"give these modules a layer in LAYERS: {missing}"


def _has_layer(module):
    try:
        _layer(module)
    except KeyError:
        return False
    return True


@pytest.mark.parametrize("module", sorted(m for m in GRAPH if m != "flexarm"))
def test_no_module_imports_a_higher_layer(module):
    mine = _layer(module)
    up = [d for d in GRAPH.successors(module) if d == "flexarm" or _layer(d) > mine]
    assert not up, f"{module} (layer {mine}) imports {up}"


def test_no_import_cycles():
    cycles = list(nx.simple_cycles(GRAPH))
    assert not cycles, f"import cycles: {cycles}"


def test_the_graph_is_not_empty():
    # not vacuous: the scan finds the known dependencies
    assert GRAPH.has_edge("flexarm.sim.loop", "flexarm.arm")
    assert GRAPH.has_edge("flexarm.sim.kernel", "flexarm.control.kernel")
    assert GRAPH.has_edge("flexarm.io.run", "flexarm.io.plotting")
    assert GRAPH.number_of_edges() > 60
