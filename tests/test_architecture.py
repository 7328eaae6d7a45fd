"""The package's layers (docs/architecture.md): imports run downward only, and never in a circle.

Every import statement of every module is read from its source (lazy imports inside functions
included), so a deferred import cannot hide an upward dependency.
"""

import ast
from pathlib import Path

import pytest

import quadsmc

ROOT = Path(quadsmc.__file__).parent

#: Bottom to top. A module may import from its own layer and the layers below it.
LAYERS = {
    "foundation": 0,
    "model": 1,
    "scenario": 2,
    "controllers": 3,
    "plants": 4,
    "simulation": 5,
    "analysis": 6,
    "report": 7,
    "studies": 8,
    "envs": 8,
    "interface": 9,
}


def layer_of(module: str) -> str:
    """The layer a ``quadsmc…`` module belongs to."""
    parts = module.split(".")
    if len(parts) == 1:
        return "interface"  # quadsmc/__init__.py re-exports the public API
    head = parts[1]
    if head in LAYERS:
        return head
    if head in ("cli", "__main__"):
        return "interface"
    return "foundation"  # top-level modules: _version, integrity, limits, table_files


def _modules():
    for path in sorted(ROOT.rglob("*.py")):
        parts = list(path.relative_to(ROOT.parent).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        yield ".".join(parts), path


MODULES = dict(_modules())


def _resolve(name: str) -> str | None:
    """The quadsmc module an imported name lives in (a module, or the package defining it)."""
    while name:
        if name in MODULES:
            return name
        name = name.rpartition(".")[0]
    return None


def imports_of(module: str, path: Path) -> set[str]:
    """Every quadsmc module that ``module`` imports, anywhere in its source."""
    tree = ast.parse(path.read_text(), filename=str(path))
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    found = set()
    for node in ast.walk(tree):
        names = []
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                pkg = package.split(".")
                pkg = pkg[:len(pkg) - (node.level - 1)]
                base = ".".join(pkg + ([base] if base else []))
            names = [f"{base}.{a.name}" for a in node.names] + [base]
        for n in names:
            target = _resolve(n)
            if target and target != module and n.split(".")[0] == "quadsmc":
                found.add(target)
    return found


GRAPH = {m: imports_of(m, p) for m, p in MODULES.items()}


def _is_parent(target: str, module: str) -> bool:
    """``target`` is a package above ``module`` (not the top package, which is the interface)."""
    return target != "quadsmc" and module.startswith(target + ".")


def test_every_layer_is_populated():
    assert {layer_of(m) for m in MODULES} == set(LAYERS)


@pytest.mark.parametrize("module", sorted(MODULES))
def test_imports_run_downward(module):
    here = LAYERS[layer_of(module)]
    upward = sorted(t for t in GRAPH[module]
                    if LAYERS[layer_of(t)] > here and not _is_parent(t, module))
    assert not upward, f"{module} ({layer_of(module)}) imports from a higher layer: {upward}"


def test_reports_never_import_a_study():
    for m, targets in GRAPH.items():
        if layer_of(m) == "report":
            assert not [t for t in targets if layer_of(t) == "studies"], m


def _find_circle(graph):
    def edges(m):
        return [t for t in graph[m] if not _is_parent(t, m) and not t.startswith(m + ".")]

    state, stack = {}, []

    def visit(m):
        state[m] = 1
        stack.append(m)
        for t in edges(m):
            if state.get(t) == 1:
                return stack[stack.index(t):] + [t]
            if t not in state:
                found = visit(t)
                if found:
                    return found
        stack.pop()
        state[m] = 2
        return None

    for m in sorted(graph):
        if m not in state:
            found = visit(m)
            if found:
                return found
    return None


def test_no_import_circle():
    """A package's ``__init__`` importing its own modules is not a circle of concepts."""
    circle = _find_circle(GRAPH)
    assert circle is None, "import circle: " + " -> ".join(circle)


def test_the_checker_finds_what_it_should():
    """The checker itself: a known module's layer, an upward import and a planted circle."""
    assert layer_of("quadsmc.model.plant") == "model"
    assert layer_of("quadsmc.cli") == "interface"
    assert _resolve("quadsmc.model.plant.mix") == "quadsmc.model.plant"
    assert "quadsmc.model.plant" in GRAPH["quadsmc.simulation.loop"]
    planted = {**GRAPH, "quadsmc.model.plant": GRAPH["quadsmc.model.plant"] | {"quadsmc.simulation.loop"}}
    assert _find_circle(planted) is not None
