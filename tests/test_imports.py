"""Import hygiene of the kincal package (read from the sources, nothing imported).

- (a) no import cycle among kincal modules through their module-level imports;
- (b) no module imports a private name (``_x``) of another kincal module, and no
  module outside a package imports that package's private modules.

Copied code is looked for with ``duplicates --repo src`` (a command of the development
machine, not a verdict: it lists places to read, and always exits 0), by hand.
"""

from __future__ import annotations

import ast
from pathlib import Path

SRC = Path(__file__).resolve().parents[1] / "src"
PACKAGE = SRC / "kincal"


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(SRC).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


MODULES = {_module_name(p): p for p in sorted(PACKAGE.rglob("*.py"))}


def _is_package(name: str) -> bool:
    return MODULES[name].name == "__init__.py"


def _module_level_imports(name: str):
    """``(line, module imported, names imported or None)`` of the statements that run at import time.

    Function bodies are skipped (they run later); class bodies, ``if``, ``try`` and
    ``with`` blocks at module level are not.  Relative imports are resolved.
    """
    tree = ast.parse(MODULES[name].read_text(encoding="utf-8"))

    def walk(body):
        for node in body:
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda)):
                continue
            if isinstance(node, ast.ClassDef):
                yield from walk(node.body)
            elif isinstance(node, ast.Import):
                for alias in node.names:
                    yield node.lineno, alias.name, None
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    package = name.split(".") if _is_package(name) else name.split(".")[:-1]
                    package = package[: len(package) - node.level + 1]
                    base = ".".join(package + ([base] if base else []))
                yield node.lineno, base, [alias.name for alias in node.names]
            else:
                for field in ("body", "orelse", "finalbody"):
                    yield from walk(getattr(node, field, []) or [])
                for handler in getattr(node, "handlers", []) or []:
                    yield from walk(handler.body)

    return list(walk(tree.body))


def import_graph() -> dict[str, set[str]]:
    """``{module: modules it needs initialised at import time}`` among kincal modules.

    ``from P import x`` needs ``P.x`` when that is a module, else ``P`` itself.  A
    module's own parent packages are left out: Python initialises them first, so
    they can never wait on it (that is what ``package/__init__.py`` importing its
    submodules relies on).
    """
    graph = {}
    for name in MODULES:
        needed = set()
        for _, module, names in _module_level_imports(name):
            targets = [module] if names is None else [
                f"{module}.{n}" if f"{module}.{n}" in MODULES else module for n in names]
            for target in targets:
                parts = target.split(".")
                for k in range(1, len(parts) + 1):
                    candidate = ".".join(parts[:k])
                    if candidate in MODULES and candidate != name and not name.startswith(candidate + "."):
                        needed.add(candidate)
        graph[name] = needed
    return graph


def _cycles(graph):
    """Strongly connected components of more than one module (Tarjan)."""
    index, low, stack, on_stack, found = {}, {}, [], set(), []
    counter = [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def test_the_graph_sees_the_package_structure():
    graph = import_graph()
    assert "kincal.calibration.kalman" in graph["kincal.calibration"]  # __init__ registers the methods
    assert "kincal.calibration" not in graph["kincal.calibration.kalman"]  # its parent: initialised first
    assert "kincal.model.robot" in graph["kincal.model.kinematics"]


def test_no_import_cycle_at_module_level():
    assert _cycles(import_graph()) == []


def test_the_cycle_check_finds_a_cycle():
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]


def _private_imports():
    """``module:line imports name from other`` for every private name imported across kincal modules."""
    bad = []
    for name, path in MODULES.items():
        tree = ast.parse(path.read_text(encoding="utf-8"))
        for node in ast.walk(tree):  # function-local imports too
            if not isinstance(node, ast.ImportFrom) or not (node.module or "").startswith("kincal") or node.level:
                continue
            for alias in node.names:
                private = alias.name.startswith("_") and not alias.name.startswith("__")
                target = f"{node.module}.{alias.name}"
                if not private:
                    continue
                if target in MODULES:
                    # a private module is the business of its own package
                    if name == node.module or name.startswith(node.module + "."):
                        continue
                elif node.module == name:
                    continue
                bad.append(f"{path.relative_to(SRC)}:{node.lineno} imports {alias.name} from {node.module}")
    return bad


def test_no_private_name_is_imported_across_modules():
    assert _private_imports() == []
