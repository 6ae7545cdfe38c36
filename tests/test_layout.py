"""The package's layout: no import cycle, no upward import, a short top floor, no shims.

Imports inside functions count too (a lazy import hides a cycle, it does not
remove it); the package's ``__init__`` (the public facade, which imports
everything) is left out of the graph.
"""

from __future__ import annotations

import ast
import importlib
from pathlib import Path

import pytest

import capswim

SRC = Path(capswim.__file__).parent
TOP_FLOOR = ["cli.py", "errors.py", "io.py", "checkpoints.py", "run.py", "session.py", "notes.py",
             "runlog.py", "resume.py", "xdmf.py", "studies/*.py", "plots/*.py"]
#: The physics floor and the stepper's: what the top floor builds on, never the other way.
LOWER_FLOORS = ["mesh.py", "membrane.py", "bending.py", "bending_fit.py", "subdivision.py",
                "quadrature.py", "squirmer.py", "contact.py", "fields.py", "diagnostics.py",
                "validation.py", "timing.py", "kernels/*.py", "stepper.py", "steppable.py",
                "flat.py", "adaptive.py", "rkc.py", "integrators.py", "outputs.py"]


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


def test_no_physics_or_stepper_module_imports_the_top_floor():
    graph, top = import_graph(), _modules(TOP_FLOOR)
    lower = _modules(LOWER_FLOORS)
    assert len(lower) >= 20 and "capswim.integrators" in lower and "capswim.session" in top
    upward = {m: sorted(graph[m] & top) for m in lower if graph[m] & top}
    assert not upward, upward
    assert not any(graph[m] & {"capswim.config"} for m in lower - {"capswim.stepper"}), \
        "only make_problem reads a configuration"


def test_top_floor_modules_are_short():
    sizes = {str(p.relative_to(SRC)): len(p.read_text().splitlines())
             for pattern in TOP_FLOOR for p in SRC.glob(pattern)}
    assert len(sizes) >= 14
    assert max(sizes.values()) <= 600, sizes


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
