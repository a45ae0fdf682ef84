"""The import contract: the physics core never imports the edge, and no two modules import each other.

Imports are read from the source (``ast``), at module level and inside
functions alike; only imports under ``if TYPE_CHECKING:`` are left out,
since they never run.
"""

import ast
from pathlib import Path

import microvib

PACKAGE = Path(microvib.__file__).parent

#: Physics and numerics: SI arrays in and out, no files, no command line, no plots, no engine.
CORE = {"actuators", "calibration", "order_tracking", "errors", "identification", "iteration", "measurement", "model", "kinematics", "dynamics", "compiled", "modes", "planning", "plate", "rig", "lti", "loop", "records", "drive_path",
        "simulation", "small_motion", "spectrum", "targets", "wheel"}
#: Files, configuration, command line, plots, reports, benchmarks and the external engine.
EDGE = {"campaign", "cli", "config", "files", "textfile", "plots", "players", "report", "bench", "engine"}


def _imports(path: Path, depth: int) -> set[str]:
    """Top-level modules of the package that ``path`` imports; ``depth`` is 1 for a module, 2 in a sub-package."""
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
    """Top-level module or sub-package -> the top-level modules it imports (sub-packages as one node)."""
    graph = {p.stem: _imports(p, 1) for p in PACKAGE.glob("*.py") if p.stem != "__init__"}
    for package in (p.parent for p in PACKAGE.glob("*/__init__.py")):
        graph[package.name] = set().union(*(_imports(p, 2) for p in package.glob("*.py"))) - {package.name}
    return graph


def test_every_module_is_either_core_or_edge():
    assert set(_graph()) == CORE | EDGE


def test_the_core_never_imports_the_edge():
    offending = {module: sorted(imports & EDGE) for module, imports in _graph().items()
                 if module in CORE and imports & EDGE}
    assert offending == {}


def test_no_import_cycles():
    graph = _graph()
    state = {}

    def visit(module, path):
        if state.get(module) == "done":
            return
        assert state.get(module) != "open", " -> ".join(path + [module])
        state[module] = "open"
        for other in sorted(graph.get(module, ())):
            visit(other, path + [module])
        state[module] = "done"
    for module in sorted(graph):
        visit(module, [])
