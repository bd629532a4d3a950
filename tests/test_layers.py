"""The package's shape (docs/architecture.md): imports go down the layers, never up;
no import circles; modules and functions of a size one can hold in mind."""

from __future__ import annotations

import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "navjax"

# Lowest first. A module's layer is that of the longest prefix listed.
LAYERS = {
    "navjax.xla": 0,
    "navjax.ahead": 0,
    "navjax.stored": 0,
    "navjax.storage": 0,
    "navjax.cluster": 0,
    "navjax.coordinator": 0,
    "navjax.shutdown": 0,
    "navjax.env": 1,
    "navjax.mjx": 1,
    "navjax.agents": 2,
    "navjax.config": 3,
    "navjax.policy": 4,
    "navjax.spec": 4,
    "navjax.classical": 4,
    "navjax": 4,  # the package's own names: make_env, Policy, load_policy
    "navjax.evaluation": 5,
    "navjax.training": 6,
    "navjax.interop": 7,
    **{f"navjax.{c}": 8 for c in ("train", "evaluate", "suite", "export", "distributed", "gym")},
}

# Kept whole on purpose (docs/architecture.md, "Sizes"): traced into compiled programs,
# where the order of their operations decides a run's floats.
LONG_FUNCTIONS = {"navjax/agents/sac.py:update", "navjax/env/nav_env.py:step"}


def _name(path: Path) -> str:
    rel = path.relative_to(PACKAGE.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _layer(module: str) -> int:
    best = max((p for p in LAYERS if module == p or module.startswith(p + ".")), key=len)
    return LAYERS[best]


def _imports(path: Path, top_only: bool) -> set[str]:
    """The navjax modules ``path`` imports (at module level only, with ``top_only``)."""
    tree = ast.parse(path.read_text())
    nodes = tree.body if top_only else list(ast.walk(tree))
    out = set()
    for node in nodes:
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names if a.name.split(".")[0] == "navjax"}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            if node.module.split(".")[0] != "navjax":
                continue
            for alias in node.names:  # `from navjax.x import y`: y may be a module
                sub = f"{node.module}.{alias.name}"
                known = (PACKAGE.parent / sub.replace(".", "/")).with_suffix(".py").is_file()
                package = (PACKAGE.parent / sub.replace(".", "/") / "__init__.py").is_file()
                out.add(sub if known or package else node.module)
    return out


MODULES = {_name(p): p for p in sorted(PACKAGE.rglob("*.py"))}


def test_imports_go_down_the_layers():
    upward = []
    for name, path in MODULES.items():
        for target in _imports(path, top_only=False):
            if target != name and _layer(target) > _layer(name):
                upward.append(f"{name} (layer {_layer(name)}) imports {target} ({_layer(target)})")
    assert not upward, "\n".join(upward)


def test_no_import_circles():
    graph = {name: _imports(path, top_only=True) & set(MODULES) for name, path in MODULES.items()}
    for name in graph:  # a package's modules are not its importers
        graph[name] = {t for t in graph[name] if not name.startswith(t + ".")}
    done, stack = set(), []

    def visit(node):
        if node in stack:
            raise AssertionError(
                "import circle: " + " -> ".join([*stack[stack.index(node) :], node])
            )
        if node in done:
            return
        stack.append(node)
        for target in graph[node]:
            visit(target)
        stack.pop()
        done.add(node)

    for name in graph:
        visit(name)


def test_modules_and_functions_are_short():
    long_modules, long_functions = [], []
    for path in MODULES.values():
        text = path.read_text()
        rel = path.relative_to(PACKAGE.parent).as_posix()
        if len(text.splitlines()) > 400:
            long_modules.append(f"{rel}: {len(text.splitlines())} lines")
        for node in ast.walk(ast.parse(text)):
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                size = node.end_lineno - node.lineno + 1
                if size > 60 and f"{rel}:{node.name}" not in LONG_FUNCTIONS:
                    long_functions.append(f"{rel}:{node.name} ({size} lines)")
    assert not long_modules, long_modules
    assert not long_functions, long_functions


def test_the_layer_map_covers_every_module():
    assert all(_layer(name) >= 0 for name in MODULES)
    assert {_layer(n) for n in MODULES} == set(LAYERS.values())


def test_the_package_imports_its_names_when_first_used():
    import subprocess
    import sys

    code = (
        "import sys, navjax; assert 'jax' not in sys.modules, 'import navjax imported jax'; "
        "assert navjax.make_env.__module__ == 'navjax.env.scenarios'; "
        "assert navjax.load_policy.__module__ == 'navjax.policy'; "
        "assert navjax.env.make_params is navjax.env.scenarios.make_params; "
        "assert 'make_env' in dir(navjax) and set(navjax.__all__) <= set(dir(navjax)); "
        "import pytest; pytest.raises(AttributeError, getattr, navjax, 'no_such_name')"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
