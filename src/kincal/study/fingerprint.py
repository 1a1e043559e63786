"""The code a trial's result depends on, as one hash (part of the study cache's key).

A trial runs the study machinery (:mod:`kincal.study.trial`: simulation, noise floor,
metrics) and one calibration method.  :func:`code_fingerprint` hashes the kincal
version and the source of every kincal module those two reach through their
``import`` statements (found statically, transitively).  A package's ``__init__`` is
included but the method modules it imports only to register them are not followed,
so editing one method's module changes only the fingerprint of the methods that
depend on it; a method module that looks other methods up by name
(``method_function``, e.g. ``ekf+pf``) depends on every method module.
"""

from __future__ import annotations

import ast
import hashlib
import inspect
from functools import lru_cache
from pathlib import Path

from kincal import __version__
from kincal.calibration.base import method_function

_PACKAGE_ROOT = Path(__file__).resolve().parents[1]  # src/kincal


def _module_file(name: str) -> Path | None:
    if name != "kincal" and not name.startswith("kincal."):
        return None
    parts = name.split(".")[1:]
    base = _PACKAGE_ROOT.joinpath(*parts)
    if base.with_suffix(".py").is_file():
        return base.with_suffix(".py")
    if (base / "__init__.py").is_file():
        return base / "__init__.py"
    return None


def _module_name(path: Path) -> str:
    rel = path.relative_to(_PACKAGE_ROOT.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


@lru_cache(maxsize=None)
def _source(path: Path) -> str:
    return path.read_text(encoding="utf-8")


@lru_cache(maxsize=None)
def _imports(path: Path) -> frozenset[Path]:
    """The kincal modules ``path`` imports (parsed once per process)."""
    tree = ast.parse(_source(path))
    package = _module_name(path) if path.name == "__init__.py" else _module_name(path).rpartition(".")[0]
    found = set()
    for node in ast.walk(tree):
        names = []
        if isinstance(node, ast.Import):
            names = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            module = node.module or ""
            if node.level:
                base = package.split(".")
                base = base[: len(base) - node.level + 1]
                module = ".".join(base + ([module] if module else []))
            names = [module] + [f"{module}.{alias.name}" for alias in node.names]
        for name in names:
            target = _module_file(name)
            if target is not None:
                found.add(target)
    return frozenset(found)


def _registers_method(path: Path) -> bool:
    return "@register_method" in _source(path)


def _method_modules() -> list[Path]:
    return sorted(p for p in (_PACKAGE_ROOT / "calibration").glob("*.py") if _registers_method(p))


@lru_cache(maxsize=None)
def _closure(start: Path) -> frozenset[Path]:
    seen, todo = set(), [start]
    while todo:
        path = todo.pop()
        if path in seen:
            continue
        seen.add(path)
        for target in _imports(path):
            if path.name == "__init__.py" and _registers_method(target) and target != start:
                continue  # imported only to register the method
            todo.append(target)
        if "method_function(" in _source(path) and path.parent.name == "calibration" \
                and path.name not in ("base.py", "__init__.py"):
            todo.extend(_method_modules())  # looks methods up by name at run time: depends on them all
    return frozenset(seen)


@lru_cache(maxsize=None)
def code_fingerprint(method: str) -> str:
    """16 hex digits: SHA-256 of the kincal version and the sources ``method``'s trials run.

    Parameters
    ----------
    method : str
        A registered calibration method (e.g. ``"lm"``).
    """
    method_file = Path(inspect.getsourcefile(method_function(method))).resolve()
    files = _closure(method_file) | _closure(_PACKAGE_ROOT / "study" / "trial.py")
    digest = hashlib.sha256(f"kincal {__version__}\n".encode())
    for path in sorted(files):
        digest.update(str(path.relative_to(_PACKAGE_ROOT)).encode() + b"\0")
        digest.update(path.read_bytes() + b"\0")
    return digest.hexdigest()[:16]
