"""The layers of the package (README, "Layout"): who may import whom, read from the source.

Every ``import`` of the package's modules, ``sumo_net`` and ``scenarios`` counts, wherever it
stands (module level, inside a function, under ``if TYPE_CHECKING:``): an import inside a
function is still an arrow between two layers, and a type-only one still makes the reader go
there. The import-cycle check is over the imports that run when a module is imported (module
level, not under ``TYPE_CHECKING``).
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("kdqn_sumo", "sumo_net", "scenarios")
SUBPACKAGES = ("world", "safety", "learning", "cli")
BASE = ("errors", "io", "config")  # top-level helpers that every layer may use
ENV = ("env", "env_factory", "policies")  # the environment (the world and the safety layer put
# together) and the policies that need no training, which drive it

# layer -> the layers it may import (itself included)
ALLOWED: dict[str, set[str]] = {
    "base": {"base"},
    "world": {"base", "world"},
    "safety": {"base", "world", "safety"},
    "learning": {"base", "world", "learning"},
    "net": {"base", "world"},  # sumo_net: the network generator
    "env": {"base", "world", "safety", "net", "env"},
    "scenarios": {"base", "world", "env"},
    "cli": {"base", "world", "safety", "learning", "net", "env", "scenarios", "cli"},
}
# a layer that may use only some modules of a lower one
ONLY: dict[tuple[str, str], set[str]] = {
    ("learning", "world"): {"kdqn_sumo.world.metrics"},  # the per-episode rows
}


def layer_of(module: str) -> str | None:
    """The layer of a module of the repository, None for anything else (the standard library,
    third-party packages).

    Raises:
        ValueError: a top-level module of kdqn_sumo that no layer names (a new module must be
            given its place here).
    """
    parts = module.split(".")
    if parts[0] == "sumo_net":
        return "net"
    if parts[0] == "scenarios":
        return "scenarios"
    if parts[0] != "kdqn_sumo":
        return None
    if len(parts) == 1 or parts[1] in BASE:
        return "base"
    if parts[1] in SUBPACKAGES:
        return parts[1]
    if parts[1] in ENV:
        return "env"
    raise ValueError(f"{module}: a top-level module in no layer (tests/test_layers.py)")


def module_name(path: Path, root: Path) -> str:
    parts = list(path.relative_to(root).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def repository_sources(root: Path = ROOT) -> dict[str, str]:
    """Module name -> source of every module of the three packages."""
    out = {}
    for pkg in PACKAGES:
        for path in sorted((root / pkg).rglob("*.py")):
            out[module_name(path, root)] = path.read_text()
    return out


def _is_type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING"
    )


def _import_nodes(tree: ast.Module, runtime_only: bool) -> list[ast.Import | ast.ImportFrom]:
    """Every import statement, or (``runtime_only``) those that run at import time."""
    if not runtime_only:
        return [n for n in ast.walk(tree) if isinstance(n, ast.Import | ast.ImportFrom)]
    out: list[ast.Import | ast.ImportFrom] = []
    todo: list[ast.stmt] = list(tree.body)
    while todo:
        node = todo.pop()
        if isinstance(node, ast.Import | ast.ImportFrom):
            out.append(node)
        elif isinstance(node, ast.If):
            if not _is_type_checking(node.test):
                todo += node.body
            todo += node.orelse
        elif isinstance(node, ast.Try):
            todo += node.body + node.orelse + node.finalbody
            for handler in node.handlers:
                todo += handler.body
        elif isinstance(node, ast.With):
            todo += node.body
    return out


def imports(module: str, source: str, known: set[str], runtime_only: bool = False) -> set[str]:
    """The modules of ``known`` that ``module`` imports (``from P import m`` is ``P.m`` when
    that is a module, else ``P``)."""
    is_package = any(k.startswith(module + ".") for k in known)
    out = set()
    for node in _import_nodes(ast.parse(source), runtime_only):
        if isinstance(node, ast.Import):
            targets = [alias.name for alias in node.names]
        else:
            base = node.module or ""
            if node.level:  # relative: from the module's package
                pkg = module.split(".") if is_package else module.split(".")[:-1]
                pkg = pkg[: len(pkg) - node.level + 1]
                base = ".".join([*pkg, base] if base else pkg)
            targets = [
                f"{base}.{alias.name}" if f"{base}.{alias.name}" in known else base
                for alias in node.names
            ]
        out |= {t for t in targets if t in known and t != module}
    return out


def violations(sources: dict[str, str]) -> list[str]:
    """One line per import that goes against :data:`ALLOWED` (or :data:`ONLY`)."""
    known = set(sources)
    out = []
    for module, source in sorted(sources.items()):
        here = layer_of(module)
        for target in sorted(imports(module, source, known)):
            there = layer_of(target)
            if there is None:
                continue
            if there not in ALLOWED[here]:
                out.append(f"{module} ({here}) imports {target} ({there})")
            elif (here, there) in ONLY and target not in ONLY[here, there]:
                out.append(f"{module} ({here}) imports {target}: {here} uses only "
                           f"{', '.join(sorted(ONLY[here, there]))} of {there}")  # fmt: skip
    return out


def cycles(sources: dict[str, str]) -> list[list[str]]:
    """The import cycles among the imports that run at import time (one list per cycle)."""
    known = set(sources)
    graph = {m: imports(m, s, known, runtime_only=True) for m, s in sources.items()}
    found, state = [], dict.fromkeys(graph, 0)  # 0 new, 1 on the stack, 2 done
    stack: list[str] = []

    def visit(m: str) -> None:
        state[m] = 1
        stack.append(m)
        for n in sorted(graph[m]):
            if state[n] == 1:
                found.append(stack[stack.index(n) :] + [n])
            elif state[n] == 0:
                visit(n)
        stack.pop()
        state[m] = 2

    for m in sorted(graph):
        if state[m] == 0:
            visit(m)
    return found


# ------------------------------------------------------------------------------------------------


def test_every_import_follows_the_layers() -> None:
    assert violations(repository_sources()) == []


def test_no_import_cycles() -> None:
    assert cycles(repository_sources()) == []


def test_the_layers_themselves_form_no_cycle() -> None:
    # layers in an order where each imports only those before it
    order = ["base", "world", "net", "safety", "learning", "env", "scenarios", "cli"]
    assert set(order) == set(ALLOWED)
    for i, layer in enumerate(order):
        assert ALLOWED[layer] <= set(order[: i + 1]), layer


def test_every_module_has_a_layer_and_the_subpackages_say_what_they_may_import() -> None:
    sources = repository_sources()
    for module in sources:
        layer_of(module)  # raises for a module in no layer
    for sub in SUBPACKAGES:
        doc = ast.get_docstring(ast.parse(sources[f"kdqn_sumo.{sub}"]))
        assert doc and "Imports:" in doc, sub
    for sub in ("world", "safety", "learning"):  # importing one module loads no other
        assert not _import_nodes(ast.parse(sources[f"kdqn_sumo.{sub}"]), runtime_only=False), sub


def test_the_checks_find_upward_imports_and_cycles() -> None:
    sources = {
        "kdqn_sumo": "",
        "kdqn_sumo.errors": "",
        "kdqn_sumo.env": "",
        "kdqn_sumo.world": "",
        "kdqn_sumo.world.geometry": "from kdqn_sumo.errors import UserError\n",
        "kdqn_sumo.world.metrics": "",
        "kdqn_sumo.world.records": (
            "from typing import TYPE_CHECKING\n"
            "if TYPE_CHECKING:\n    from kdqn_sumo.safety.mpc import MpcConfig\n"
        ),
        "kdqn_sumo.safety": "",
        "kdqn_sumo.safety.mpc": "import kdqn_sumo.safety.planner\nimport numpy\n",
        "kdqn_sumo.safety.planner": "from kdqn_sumo.safety import mpc\n",
        "kdqn_sumo.learning": "",
        "kdqn_sumo.learning.learner": (
            "from kdqn_sumo.world import metrics\n"
            "def f():\n    from kdqn_sumo import env\n    from . import kan\n"
            "    from kdqn_sumo.world.geometry import x\n"
        ),
        "kdqn_sumo.learning.kan": "",
    }
    assert violations(sources) == [
        "kdqn_sumo.learning.learner (learning) imports kdqn_sumo.env (env)",
        "kdqn_sumo.learning.learner (learning) imports kdqn_sumo.world.geometry: learning uses "
        "only kdqn_sumo.world.metrics of world",
        "kdqn_sumo.world.records (world) imports kdqn_sumo.safety.mpc (safety)",
    ]
    assert cycles(sources) == [
        ["kdqn_sumo.safety.mpc", "kdqn_sumo.safety.planner", "kdqn_sumo.safety.mpc"]
    ]
    with pytest.raises(ValueError, match="in no layer"):
        layer_of("kdqn_sumo.new_module")
