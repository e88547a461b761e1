"""The layout rules of docs/design.md section 7, checked on the source tree.

Module and function sizes, the import graph (no cycles, function-level imports included;
the layers import only downwards), no private names imported across modules, and no
reference to a document outside the repository.
"""
from __future__ import annotations

import ast
import pathlib
import re

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "pinddp"
MAX_MODULE_LINES = 500
MAX_FUNCTION_LINES = 80

# layer -> the layers it may import (besides itself); top-level modules are named as such
LAYERS = {
    "errors": set(),
    "validation": {"errors"},
    "core": {"errors", "validation"},
    "multibody": {"errors", "validation", "core"},
    "solvers": {"errors", "validation", "core"},
    "control": {"errors", "validation", "core", "multibody", "solvers"},
    "tasks": {"errors", "validation", "core", "multibody", "solvers"},
    "viz": {"errors", "validation", "core", "multibody", "tasks", "solvers"},
    "batch": {"errors", "validation", "core", "multibody", "solvers", "tasks"},
    "cli": {"errors", "validation", "core", "multibody", "solvers", "tasks", "viz", "batch"},
    "bench": {"errors", "validation", "core", "multibody", "solvers", "control", "tasks"},
    "suite": {"errors", "validation", "core", "multibody", "solvers", "control", "tasks", "bench"},
}


def _modules():
    for path in sorted(PACKAGE.rglob("*.py")):
        rel = path.relative_to(ROOT).with_suffix("")
        parts = list(rel.parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        yield ".".join(parts), path


MODULES = dict(_modules())


def _resolve(module: str, path: pathlib.Path, node: ast.ImportFrom) -> str:
    if node.level == 0:
        return node.module or ""
    package = module.split(".") if path.name == "__init__.py" else module.split(".")[:-1]
    base = package[: len(package) - (node.level - 1)]
    return ".".join(base + ([node.module] if node.module else []))


def _imports(module: str, path: pathlib.Path):
    """(imported module, imported names, line) of every import in the file, at any depth."""
    tree = ast.parse(path.read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield alias.name, [], node.lineno
        elif isinstance(node, ast.ImportFrom):
            target = _resolve(module, path, node)
            names = [a.name for a in node.names]
            # `from package import submodule` imports the submodule
            subs = [n for n in names if f"{target}.{n}" in MODULES]
            yield target, [n for n in names if n not in subs], node.lineno
            for n in subs:
                yield f"{target}.{n}", [], node.lineno


def _layer(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else "__init__"


def test_module_sizes():
    big = {m: len(p.read_text().splitlines()) for m, p in MODULES.items()}
    assert {m: n for m, n in big.items() if n > MAX_MODULE_LINES} == {}


def test_function_sizes():
    long = {}
    for module, path in MODULES.items():
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                n = node.end_lineno - node.lineno + 1
                if n > MAX_FUNCTION_LINES:
                    long[f"{module}.{node.name} (line {node.lineno})"] = n
    assert long == {}


def _graph():
    graph = {m: set() for m in MODULES}
    for module, path in MODULES.items():
        for target, _, _ in _imports(module, path):
            if target in MODULES and target != module:
                graph[module].add(target)
    return graph


def test_no_import_cycles():
    graph = _graph()
    # a package's __init__ re-exports its modules: an edge from a module to its own
    # package's __init__ is the only way a cycle through __init__ could arise, so it counts
    state, cycles = {}, []

    def visit(m, stack):
        state[m] = "open"
        stack.append(m)
        for n in sorted(graph[m]):
            if state.get(n) == "open":
                cycles.append(stack[stack.index(n):] + [n])
            elif n not in state:
                visit(n, stack)
        stack.pop()
        state[m] = "done"

    for m in sorted(graph):
        if m not in state:
            visit(m, [])
    assert cycles == []


def test_layers_import_only_downwards():
    wrong = []
    for module, path in MODULES.items():
        layer = _layer(module)
        if layer == "__init__" or layer == "__main__":
            continue
        allowed = LAYERS[layer] | {layer}
        for target, _, line in _imports(module, path):
            if target.startswith("pinddp."):
                other = _layer(target)
                if other not in allowed:
                    wrong.append(f"{path.relative_to(ROOT)}:{line} ({layer}) imports {target} ({other})")
    assert wrong == []


def test_core_is_robot_agnostic():
    pinocchio = [f"{p.relative_to(ROOT)}:{line}" for m, p in MODULES.items() if _layer(m) == "core"
                 for target, _, line in _imports(m, p) if target.split(".")[0] == "pinocchio"]
    assert pinocchio == []


def test_no_private_names_across_modules():
    private = []
    for module, path in MODULES.items():
        for target, names, line in _imports(module, path):
            if target.startswith("pinddp") and target != module:
                private += [f"{path.relative_to(ROOT)}:{line} {target}.{n}" for n in names
                            if n.startswith("_") and not n.startswith("__")]
    assert private == []


@pytest.mark.parametrize("folder", ["pinddp", "tests", "examples", "scripts", "docs", "robots"])
def test_no_reference_outside_the_repository(folder):
    # the names are assembled so that this file does not match its own search
    outside = ["DES" + "IGN(\\.md)?( section|'s)", "PERF" + "_NOTES", "\\.\\./" + "shared"]
    pattern = re.compile("|".join(outside))
    hits = [f"{p.relative_to(ROOT)}:{i}" for p in sorted((ROOT / folder).rglob("*"))
            if p.suffix in (".py", ".md", ".toml")
            for i, line in enumerate(p.read_text().splitlines(), 1) if pattern.search(line)]
    assert hits == []


def test_cited_design_sections_exist():
    design = (ROOT / "docs" / "design.md").read_text()
    headings = set(re.findall(r"(?m)^## (\d+)\.", design))
    cited = set()
    for p in [*PACKAGE.rglob("*.py"), *(ROOT / "tests").rglob("*.py"), ROOT / "README.md"]:
        cited |= set(re.findall(r"docs/design\.md section (\d+)", p.read_text()))
    assert cited and cited <= headings
