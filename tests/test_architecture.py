"""The import contract, layer by layer: a layer imports only the layers below it, and nothing imports in a cycle.

Imports are read from the source (``ast``), at module level and inside functions alike; only imports under
``if TYPE_CHECKING:`` are left out, since they never run. A sub-package is one node of the graph (its modules
may import each other, never in a cycle: checked separately).
"""

import ast
from pathlib import Path

import pytest

import microvib

PACKAGE = Path(microvib.__file__).parent

#: The layers from the bottom up; each may import only the layers before it (and itself).
LAYERS = [
    {"errors", "_aliases", "_threads"},
    {"mechanics"},          # the machine's physics
    {"disturbance"},        # what it reproduces, and how well
    {"machine"},            # the machine as built and measured
    {"planning"},           # from a target to a drive
    {"loop"},               # identification, calibration, iteration, the closed loop
    {"files"},              # every file kind, players
    {"report"},             # reports and figures
    {"campaign", "bench", "study"},  # the loop with its files; benchmarks; studies of many machines
    {"cli"},                # the command line
]
CORE = set().union(*LAYERS[:6])
EDGE = set().union(*LAYERS[6:])
LEVEL = {name: k for k, layer in enumerate(LAYERS) for name in layer}


def _imports(path: Path, depth: int) -> set[str]:
    """Top-level nodes of the package that ``path`` imports; ``depth`` is 1 for a top-level module, 2 in a
    sub-package (its own sub-package counted as ``.``-level imports)."""
    tree = ast.parse(path.read_text())
    skipped = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and isinstance(node.test, ast.Name) and node.test.id == "TYPE_CHECKING":
            skipped.update(id(n) for n in ast.walk(node))
    found = set()
    for node in ast.walk(tree):
        if id(node) in skipped:
            continue
        if isinstance(node, ast.ImportFrom):
            if node.level == depth:            # from ..x import y (sub-package) or from .x import y (module)
                found.update([node.module.split(".")[0]] if node.module else [a.name for a in node.names])
            elif node.level == 0 and node.module and node.module.startswith("microvib."):
                found.add(node.module.split(".")[1])
        elif isinstance(node, ast.Import):
            found.update(a.name.split(".")[1] for a in node.names if a.name.startswith("microvib."))
    return found - {"__future__"}


def _graph() -> dict[str, set[str]]:
    """Top-level module or sub-package -> the top-level nodes it imports (sub-packages as one node)."""
    graph = {p.stem: _imports(p, 1) for p in PACKAGE.glob("*.py") if p.stem != "__init__"}
    for package in (p.parent for p in PACKAGE.glob("*/__init__.py")):
        graph[package.name] = set().union(*(_imports(p, 2) for p in package.rglob("*.py"))) - {package.name}
    return graph


def test_every_module_is_in_a_layer():
    assert set(_graph()) == set(LEVEL)


def test_no_layer_imports_a_layer_above_it():
    offending = {node: sorted(other for other in imports if LEVEL[other] > LEVEL[node])
                 for node, imports in _graph().items() if any(LEVEL[o] > LEVEL[node] for o in imports)}
    assert offending == {}


def test_the_core_never_imports_the_edge():
    offending = {module: sorted(imports & EDGE) for module, imports in _graph().items()
                 if module in CORE and imports & EDGE}
    assert offending == {}


def _cycle_free(graph):
    state = {}

    def visit(node, path):
        if state.get(node) == "done":
            return
        assert state.get(node) != "open", " -> ".join(path + [node])
        state[node] = "open"
        for other in sorted(graph.get(node, ())):
            visit(other, path + [node])
        state[node] = "done"
    for node in sorted(graph):
        visit(node, [])


def test_no_import_cycles_between_layers():
    _cycle_free(_graph())


@pytest.mark.parametrize("package", sorted(p.parent.name for p in PACKAGE.glob("*/__init__.py")))
def test_no_import_cycles_inside_a_package(package):
    """Within a sub-package, module -> the sibling modules it imports (the package's __init__ left out: it only
    gathers its modules' names)."""
    folder = PACKAGE / package
    names = {p.stem for p in folder.glob("*.py") if p.stem != "__init__"}
    graph = {}
    for p in folder.glob("*.py"):
        if p.stem == "__init__":
            continue
        tree = ast.parse(p.read_text())
        skipped = {id(n) for node in ast.walk(tree) if isinstance(node, ast.If) and isinstance(node.test, ast.Name)
                   and node.test.id == "TYPE_CHECKING" for n in ast.walk(node)}
        graph[p.stem] = {node.module.split(".")[0] for node in ast.walk(tree) if isinstance(node, ast.ImportFrom)
                         and id(node) not in skipped and node.level == 1 and node.module
                         and node.module.split(".")[0] in names}
    _cycle_free(graph)


def test_no_module_is_much_over_500_lines():
    """A module of more than about 500 lines is two modules (the issue's rule; 530 is the slack allowed)."""
    long = {str(p.relative_to(PACKAGE)): n for p in PACKAGE.rglob("*.py")
            if (n := len(p.read_text().splitlines())) > 530}
    assert long == {}


def test_every_package_says_what_it_holds():
    for init in PACKAGE.glob("*/__init__.py"):
        doc = ast.get_docstring(ast.parse(init.read_text()))
        assert doc and len(doc) > 80, init
