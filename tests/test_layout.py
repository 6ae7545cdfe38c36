"""The package's layout: every module on one floor, no import cycle, no upward import, no shims.

Imports inside functions count too (a lazy import hides a cycle, it does not
remove it); the package's ``__init__`` (the public facade, which imports
everything) is left out of the graph. The floors are those of docs/design.md:
the physics (pure functions of arrays, and the small utilities they share),
the stepper and its integrators, and the top floor (the configuration, runs,
studies, plots and the command line). Modules are split by topic, not by
size: a module over about 500 lines says why in its docstring (docs/design.md).
"""

from __future__ import annotations

import ast
import importlib
import sys
from pathlib import Path

import pytest

import capswim

SRC = Path(capswim.__file__).parent
#: Floor 1, the physics: what everything builds on; it imports only itself.
PHYSICS = ["mesh.py", "membrane.py", "bending.py", "bending_fit.py", "subdivision.py",
           "quadrature/*.py", "squirmer.py", "closest.py", "contact.py", "fields.py",
           "diagnostics.py", "arguments.py", "timing.py", "tomlfile.py",
           "kernels/*.py"]
#: Floor 2, the stepper and the integrators: they build on the physics.
STEPPER = ["stepper.py", "steppable.py", "flat.py", "adaptive.py", "rkc.py", "integrators.py",
           "outputs.py"]
#: Floor 3, the configuration, runs, studies, plots and the command line.
TOP_FLOOR = ["config/*.py", "work.py", "cli.py", "errors.py", "io.py",
             "checkpoints.py", "locks.py", "run.py", "session.py", "notes.py", "runlog.py",
             "resume.py", "xdmf.py", "studies/*.py", "plots/*.py"]
FLOORS = [PHYSICS, STEPPER, TOP_FLOOR]
#: The floors below the top: what the top floor builds on, never the other way.
LOWER_FLOORS = PHYSICS + STEPPER
#: Past this many lines a module's docstring says why it is one module (docs/design.md).
LONG_MODULE = 520


def _module_name(path: Path) -> str:
    parts = ["capswim", *path.relative_to(SRC).with_suffix("").parts]
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _imports(path: Path, modules: set[str]) -> set[str]:
    """The capswim modules that ``path`` imports (anywhere in the file)."""
    name = _module_name(path)
    package = name if path.name == "__init__.py" else name.rsplit(".", 1)[0]
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join(anchor + ([base] if base else []))
            found.add(base)
            found.update(f"{base}.{a.name}" for a in node.names)   # from pkg import module
    return {m for m in found if m in modules and m != "capswim"}


def import_graph() -> dict[str, set[str]]:
    files = sorted(SRC.rglob("*.py"))
    modules = {_module_name(p) for p in files}
    return {_module_name(p): _imports(p, modules) for p in files if _module_name(p) != "capswim"}


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One import cycle of ``graph`` as a list of modules, or None."""
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(m):
        state[m] = 1
        stack.append(m)
        for n in sorted(graph.get(m, ())):
            if state.get(n) == 1:
                return stack[stack.index(n):] + [n]
            if n not in state and (cycle := visit(n)):
                return cycle
        stack.pop()
        state[m] = 2
        return None

    for m in sorted(graph):
        if m not in state and (cycle := visit(m)):
            return cycle
    return None


def test_cycle_finder_finds_a_planted_cycle():
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": set()}) is None


def test_no_import_cycle_among_the_modules():
    graph = import_graph()
    assert "capswim.studies.critical" in graph and graph["capswim.cli"] >= {"capswim.errors"}
    assert find_cycle(graph) is None, " -> ".join(find_cycle(graph))


def _modules(patterns) -> set[str]:
    return {_module_name(p) for pattern in patterns for p in SRC.glob(pattern)}


def _floor_of(module: str) -> int:
    floors = [i for i, patterns in enumerate(FLOORS) if module in _modules(patterns)]
    assert len(floors) == 1, f"{module} is on floors {floors}: give it one in tests/test_layout.py"
    return floors[0]


def test_every_module_is_on_one_floor():
    graph = import_graph()
    assert {_floor_of(m) for m in graph} == {0, 1, 2}


def test_no_module_imports_from_a_floor_above_its_own():
    graph = import_graph()
    upward = {m: sorted(n for n in graph[m] if _floor_of(n) > _floor_of(m)) for m in graph}
    upward = {m: ns for m, ns in upward.items() if ns}
    assert not upward, upward


def test_no_physics_or_stepper_module_imports_the_top_floor():
    graph, top = import_graph(), _modules(TOP_FLOOR)
    lower = _modules(LOWER_FLOORS)
    assert len(lower) >= 20 and "capswim.integrators" in lower and "capswim.session" in top
    upward = {m: sorted(graph[m] & top) for m in lower if graph[m] & top}
    assert not upward, upward
    assert "capswim.config" in top, "make_problem reads a configuration without importing it"


def test_no_physics_module_imports_the_stepper_floor():
    graph, stepper = import_graph(), _modules(STEPPER)
    upward = {m: sorted(graph[m] & stepper) for m in _modules(PHYSICS) if graph[m] & stepper}
    assert not upward, upward


def test_the_floor_checks_catch_a_planted_upward_import(monkeypatch):
    """The checks above fail on a physics module that imports the run loop."""
    graph = import_graph()
    graph["capswim.mesh"] = graph["capswim.mesh"] | {"capswim.session"}
    monkeypatch.setattr(sys.modules[__name__], "import_graph", lambda: graph)
    with pytest.raises(AssertionError):
        test_no_module_imports_from_a_floor_above_its_own()
    with pytest.raises(AssertionError):
        test_no_physics_or_stepper_module_imports_the_top_floor()


def test_a_long_module_says_why_it_is_one():
    """Rooms by topic, not by size: past about 500 lines a module's docstring has a
    paragraph that starts "One module:" and says why its topic is not split."""
    unexplained = {}
    for path in sorted(SRC.rglob("*.py")):
        text = path.read_text()
        doc = ast.get_docstring(ast.parse(text)) or ""
        if len(text.splitlines()) > LONG_MODULE and "One module:" not in doc:
            unexplained[str(path.relative_to(SRC))] = len(text.splitlines())
    assert not unexplained, unexplained


@pytest.mark.parametrize("module", ["capswim.plots", "capswim.studies", "capswim"])
def test_public_names_importable_where_users_import_them(module):
    mod = importlib.import_module(module)
    missing = [n for n in mod.__all__ if not hasattr(mod, n)]
    assert not missing


def test_the_compatibility_modules_are_gone():
    """Nothing was released, so no shim keeps an old path (issue 24): one place per name."""
    for name in ("capswim.sweep", "capswim.study_plots"):
        with pytest.raises(ModuleNotFoundError):
            importlib.import_module(name)
    assert capswim.run_sweep.__module__.startswith("capswim.studies")
    plots = importlib.import_module("capswim.plots")
    assert {"plot_run", "save_figure", "trajectory_figure"} <= set(plots.__all__)


def test_the_design_module_map_lists_every_module_once():
    """docs/design.md's module map has one line a module (its path under src/capswim)."""
    import re

    text = (Path(__file__).resolve().parents[1] / "docs" / "design.md").read_text()
    listed = re.findall(r"^    ([\w/]+\.py)\s", text, re.M)
    modules = {str(p.relative_to(SRC)) for p in SRC.rglob("*.py") if p.name != "__init__.py"}
    assert len(listed) == len(set(listed)), "a module listed twice"
    assert set(listed) == modules, (sorted(modules - set(listed)), sorted(set(listed) - modules))
