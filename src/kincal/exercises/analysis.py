"""Reading a student's code for meaning, not spelling: explicit inverses, imports of the reference.

The rules are checked on the syntax tree of the function *and of the notebook functions it calls*,
every name resolved through the imports that bind it (``from numpy.linalg import inv as invert``
then ``invert(S)`` is an inverse). An explicit inverse is a call of ``inv``, ``pinv``, ``pinvh`` or
``tensorinv`` from any module; ``matrix_power(S, k)`` with ``k < 0``; ``S ** -1``; ``.I`` of a
``numpy.matrix``; a solve against the identity (``solve(S, np.eye(n))``); ``getattr(…, "inv")`` or
the string ``"inv"`` passed around. A use of the reference is any import of ``kincal.exercises``
but its ``check_*`` functions, or ``kincal.exercises`` reached through ``import kincal``.
"""

from __future__ import annotations

import ast
import inspect
import textwrap
import types

__all__ = ["INVERSE_NAMES", "explicit_inverses", "import_bindings", "is_check_import", "is_reference_import",
           "reference_uses"]

#: Function names that form an inverse, whatever module they come from.
INVERSE_NAMES = ("inv", "pinv", "pinvh", "tensorinv")
_SOLVES = ("solve", "cho_solve", "lstsq", "lu_solve", "solve_triangular")
_IDENTITIES = ("eye", "identity")


def is_reference_import(node) -> bool:
    """An ``import`` statement of ``kincal.exercises`` or of one of its submodules (check imports included)."""
    modules = [node.module] if isinstance(node, ast.ImportFrom) else [a.name for a in getattr(node, "names", ())]
    return isinstance(node, (ast.Import, ast.ImportFrom)) and any(
        module and (module == "kincal.exercises" or module.startswith("kincal.exercises.")) for module in modules)


def is_check_import(node) -> bool:
    """``from kincal.exercises[.chapter] import check_x, …``: the import the check cells need."""
    return (isinstance(node, ast.ImportFrom) and is_reference_import(node)
            and all(alias.name == "check" or alias.name.startswith("check_") for alias in node.names))


def import_bindings(nodes) -> dict[str, str]:
    """``{bound name: dotted name}`` of the ``import`` statements among ``nodes`` (and inside them)."""
    out = {}
    for node in nodes:
        for sub in ast.walk(node):
            if isinstance(sub, ast.Import):
                for alias in sub.names:
                    if alias.asname:
                        out[alias.asname] = alias.name
                    else:
                        root = alias.name.split(".")[0]
                        out[root] = root
            elif isinstance(sub, ast.ImportFrom) and sub.module and not sub.level:
                for alias in sub.names:
                    out[alias.asname or alias.name] = f"{sub.module}.{alias.name}"
    return out


def _dotted(node, bindings: dict[str, str]) -> str | None:
    if isinstance(node, ast.Name):
        return bindings.get(node.id, node.id)
    if isinstance(node, ast.Attribute):
        base = _dotted(node.value, bindings)
        return None if base is None else f"{base}.{node.attr}"
    return None  # a call, np.linalg.inv(...).T, has no dotted name


def _negative_literal(node) -> bool:
    if isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.USub) and isinstance(node.operand, ast.Constant):
        return isinstance(node.operand.value, (int, float)) and node.operand.value > 0
    return isinstance(node, ast.Constant) and isinstance(node.value, (int, float)) and node.value < 0


def _inverses_in(tree, bindings: dict[str, str], local_functions: set[str]) -> list[str]:
    found = []
    for node in ast.walk(tree):
        line = getattr(node, "lineno", "?")
        if isinstance(node, ast.Call):
            name = _dotted(node.func, bindings)
            last = name.rsplit(".", 1)[-1] if name else None
            if last in INVERSE_NAMES and name not in local_functions:
                found.append(f"line {line}: {name}(…)")
            elif last == "matrix_power":
                power = node.args[1] if len(node.args) > 1 else next(
                    (k.value for k in node.keywords if k.arg == "n"), None)
                if power is not None and _negative_literal(power):
                    found.append(f"line {line}: {name}(…, {ast.unparse(power)})")
            elif last in _SOLVES and len(node.args) > 1:
                rhs = node.args[1]
                rhs_name = _dotted(rhs.func, bindings) if isinstance(rhs, ast.Call) else None
                if rhs_name and rhs_name.rsplit(".", 1)[-1] in _IDENTITIES:
                    found.append(f"line {line}: {name}(…, {ast.unparse(rhs)}) — a solve against the identity")
            elif last == "getattr" and len(node.args) > 1 and isinstance(node.args[1], ast.Constant) \
                    and node.args[1].value in INVERSE_NAMES:
                found.append(f"line {line}: getattr(…, {node.args[1].value!r})")
        elif isinstance(node, ast.BinOp) and isinstance(node.op, ast.Pow) and _negative_literal(node.right):
            found.append(f"line {line}: … ** {ast.unparse(node.right)}")
        elif isinstance(node, ast.Attribute) and node.attr == "I" and isinstance(node.ctx, ast.Load):
            found.append(f"line {line}: ….I (the inverse of a numpy.matrix)")
        elif isinstance(node, ast.Constant) and node.value in INVERSE_NAMES and isinstance(node.value, str):
            found.append(f"line {line}: the name {node.value!r} as a string")
    return found


def _reachable(name: str, functions: dict[str, ast.AST]) -> list[str]:
    """``name`` and every notebook function (or class) it uses, transitively, among ``functions``."""
    seen, order, todo = set(), [], [name]
    while todo:
        current = todo.pop()
        if current in seen or current not in functions:
            continue
        seen.add(current)
        order.append(current)
        todo.extend(n.id for n in ast.walk(functions[current]) if isinstance(n, ast.Name) and n.id in functions)
    return order


def _definitions_used(name: str, module_nodes):
    """The notebook's definitions (``{name: node}``), and ``(node, its name bindings)`` of ``name`` and of
    every notebook function it uses, transitively."""
    module_nodes = list(module_nodes)
    functions = {n.name: n for n in module_nodes if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef))}
    bindings = import_bindings(n for n in module_nodes if isinstance(n, (ast.Import, ast.ImportFrom)))
    return functions, [(functions[used], {**bindings, **import_bindings(functions[used].body)})
                       for used in _reachable(name, functions)]


def explicit_inverses(name: str, module_nodes) -> list[str]:
    """Where the function ``name`` (or a notebook function it calls) forms an explicit inverse.

    Parameters
    ----------
    name : str
        The exercise function.
    module_nodes : iterable of ast.AST
        The notebook's top-level statements (imports, ``def``, ``class`` …).

    Returns
    -------
    list of str
        ``"line 3: numpy.linalg.inv(…)"``, …; empty when there is none.
    """
    functions, used = _definitions_used(name, module_nodes)
    return [f"`{node.name}` {text}" for node, local in used for text in _inverses_in(node, local, set(functions))]


def reference_uses(name: str, module_nodes, reference_names: set[str]) -> list[str]:
    """Where the function ``name`` (or a notebook function it calls) uses ``kincal.exercises``.

    ``reference_names``: top-level names bound by an import of ``kincal.exercises``.
    """
    found = []
    for node, local in _definitions_used(name, module_nodes)[1]:
        for sub in ast.walk(node):
            where = f"`{node.name}` line {getattr(sub, 'lineno', '?')}"
            if ((is_reference_import(sub) and not is_check_import(sub))
                    or (isinstance(sub, ast.Attribute) and _dotted(sub, local) == "kincal.exercises")):
                found.append(f"{where}: {ast.unparse(sub)}")
            elif isinstance(sub, ast.Name) and sub.id in reference_names:
                found.append(f"{where}: uses `{sub.id}`, imported from kincal.exercises")
            elif isinstance(sub, ast.Constant) and isinstance(sub.value, str) and "kincal.exercises" in sub.value:
                found.append(f"{where}: the module name {sub.value!r}")
    return list(dict.fromkeys(found))


def _live_bindings(function) -> dict[str, str]:
    """Dotted names of the globals of a live function (modules and imported functions)."""
    out = {}
    for key, value in getattr(function, "__globals__", {}).items():
        if isinstance(value, types.ModuleType):
            out[key] = value.__name__
        elif callable(value) and getattr(value, "__module__", None) and getattr(value, "__name__", None) \
                and getattr(value, "__globals__", None) is not function.__globals__:
            out[key] = f"{value.__module__}.{value.__name__}"
    return out


def _parsed(function):
    try:
        tree = ast.parse(textwrap.dedent(inspect.getsource(function)))
    except (OSError, TypeError, SyntaxError, IndentationError):
        return None
    node = tree.body[0] if tree.body else None
    return node if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)) else tree  # a lambda: its line


def explicit_inverses_of(function) -> list[str] | None:
    """:func:`explicit_inverses` of a live function (``kincal exercises check``, a notebook); None without source.

    Names are resolved through the function's globals; the functions of the same namespace it uses are read too.
    """
    namespace = getattr(function, "__globals__", None) or {}
    name = getattr(function, "__name__", "function")
    functions = {key: _parsed(value) for key, value in namespace.items()
                 if isinstance(value, types.FunctionType) and value.__globals__ is namespace and key != name}
    functions = {key: node for key, node in {**functions, name: _parsed(function)}.items() if node is not None}
    if name not in functions:
        return None
    bindings = _live_bindings(function)
    return [f"`{getattr(functions[used], 'name', used)}` {text}" for used in _reachable(name, functions)
            for text in _inverses_in(functions[used], {**bindings, **import_bindings([functions[used]])}, set())]
