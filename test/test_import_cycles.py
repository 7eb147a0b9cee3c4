# SPDX-License-Identifier: Apache-2.0
"""No import cycle in the runtime package or the lab, and the runtime never imports the lab.

The graph is read from the source (nothing is imported): every ``import`` and ``from ... import`` anywhere in a
module (module level, inside functions, under ``TYPE_CHECKING``) and every ``__import__("...")`` or
``importlib.import_module("...")`` with a literal name.
"""

from __future__ import annotations

import ast
from pathlib import Path

import cnn_fct_lab

import cnn_fct_tracker


def package_modules(package_dir: Path, package: str) -> dict[str, tuple[Path, bool]]:
    """Return ``module name -> (path, is a package)`` for every ``.py`` file under ``package_dir``."""
    modules = {}
    for path in sorted(package_dir.rglob("*.py")):
        parts = list(path.relative_to(package_dir).with_suffix("").parts)
        is_package = parts[-1] == "__init__"
        modules[".".join([package, *(parts[:-1] if is_package else parts)])] = (path, is_package)
    return modules


def _resolve(package: str, level: int, module: str | None) -> str:
    """Return the absolute name of ``from <level dots><module> import ...`` written in ``package``."""
    if not level:
        return module or ""
    anchor = package.split(".")
    anchor = anchor[:len(anchor) - (level - 1)]
    return ".".join(anchor + ([module] if module else []))


def _string_import(node: ast.Call, package: str) -> str | None:
    """Return the module named by ``__import__("x")`` / ``importlib.import_module("x"[, package])``, else None."""
    function = node.func
    name = function.id if isinstance(function, ast.Name) else function.attr if isinstance(function, ast.Attribute) \
        else None
    if name not in ("__import__", "import_module") or not node.args:
        return None
    first = node.args[0]
    if not isinstance(first, ast.Constant) or not isinstance(first.value, str):
        return None
    target = first.value
    if name == "import_module" and target.startswith("."):
        anchor = node.args[1] if len(node.args) > 1 else None
        if isinstance(anchor, ast.Constant) and isinstance(anchor.value, str):
            package = anchor.value
        level = len(target) - len(target.lstrip("."))
        return _resolve(package, level, target.lstrip(".") or None)
    return target


def imported_names(path: Path, module: str, is_package: bool) -> set[str]:
    """Return every module name the source of ``module`` imports (and the names ``from X import`` takes from X)."""
    package = module if is_package else module.rsplit(".", 1)[0]
    targets: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), str(path))):
        if isinstance(node, ast.Import):
            targets.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = _resolve(package, node.level, node.module)
            targets.add(base)
            targets.update(f"{base}.{alias.name}" for alias in node.names)  # "from . import x": module x
        elif isinstance(node, ast.Call) and (target := _string_import(node, package)):
            targets.add(target)
    return targets


def import_graph(*packages: tuple[Path, str]) -> dict[str, set[str]]:
    """Map each module of the ``(folder, package name)`` packages to the modules of those packages it imports."""
    modules: dict[str, tuple[Path, bool]] = {}
    for package_dir, package in packages:
        modules.update(package_modules(Path(package_dir), package))
    return {name: {t for t in imported_names(path, name, is_package) if t in modules and t != name}
            for name, (path, is_package) in modules.items()}


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """Return one cycle of ``graph`` as a path whose first and last module are the same, or None."""
    state: dict[str, str] = {}
    stack: list[str] = []

    def visit(module: str) -> list[str] | None:
        state[module] = "open"
        stack.append(module)
        for target in sorted(graph.get(module, ())):
            if state.get(target) == "open":
                return stack[stack.index(target):] + [target]
            if target not in state and (cycle := visit(target)):
                return cycle
        state[module] = "done"
        stack.pop()
        return None

    for module in sorted(graph):
        if module not in state and (cycle := visit(module)):
            return cycle
    return None


RUNTIME = (Path(cnn_fct_tracker.__file__).parent, "cnn_fct_tracker")
LAB = (Path(cnn_fct_lab.__file__).parent, "cnn_fct_lab")


def test_the_runtime_and_the_lab_have_no_import_cycle():
    graph = import_graph(RUNTIME, LAB)
    # The graph sees what it must: lazy imports, both packages, the verb tables.
    assert "cnn_fct_tracker.graph" in graph["cnn_fct_tracker.cli.verbs.graph"]
    assert "cnn_fct_tracker.core.runtime.pipeline" in graph["cnn_fct_tracker.cli.verbs.track"]  # inside run()
    assert "cnn_fct_lab.tuning" in graph["cnn_fct_lab.verbs.tune"]
    assert "cnn_fct_tracker.cli" in graph["cnn_fct_lab.cli"]
    cycle = find_cycle(graph)
    assert cycle is None, "import cycle: " + " -> ".join(cycle)


def test_the_runtime_never_imports_the_lab():
    graph = import_graph(RUNTIME)
    modules = package_modules(*RUNTIME)
    offenders = sorted(f"{name} imports {target}" for name, (path, is_package) in modules.items()
                       for target in imported_names(path, name, is_package)
                       if target == "cnn_fct_lab" or target.startswith("cnn_fct_lab."))
    assert offenders == []
    assert "cnn_fct_tracker.cli" in graph and all(not m.startswith("cnn_fct_lab") for m in graph)


def test_the_cycle_finder_finds_cycles():
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert find_cycle({"a": {"b", "c"}, "b": {"c"}, "c": set()}) is None
    assert find_cycle({"a": {"a"}}) == ["a", "a"]


def test_a_planted_cycle_through_a_lazy_import_and_an_import_string_is_found(tmp_path):
    package = tmp_path / "planted"
    (package / "sub").mkdir(parents=True)
    (package / "__init__.py").write_text("")
    (package / "sub" / "__init__.py").write_text("")
    (package / "a.py").write_text("from .sub import b\n")
    (package / "sub" / "b.py").write_text("def later():\n    from .. import c\n    return c\n")
    (package / "c.py").write_text("import importlib\n\nD = importlib.import_module('planted.d')\n")
    (package / "d.py").write_text("def f():\n    return __import__('planted.a')\n")
    graph = import_graph((package, "planted"))
    assert graph["planted.a"] == {"planted.sub", "planted.sub.b"}
    assert graph["planted.sub.b"] == {"planted", "planted.c"} and graph["planted.c"] == {"planted.d"}
    assert find_cycle(graph) == ["planted.a", "planted.sub.b", "planted.c", "planted.d", "planted.a"]
    (package / "d.py").write_text("def f():\n    return importlib.import_module('.sub', 'planted')\n")
    assert find_cycle(import_graph((package, "planted"))) is None
