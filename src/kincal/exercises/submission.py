"""A student's submission: read safely, and reduced to its definitions, which is all the grader executes.

:func:`snapshot` copies a notebook without following a link or opening a FIFO.
:func:`extract_definitions` parses the code cells (nothing executed) and keeps the top-level
imports, ``def`` and ``class`` statements and constants (values computed from literals with
:data:`CONSTANT_MODULES` and a few builtins); :attr:`Definitions.dropped_names` says where each
dropped name was assigned. Imports of ``kincal.exercises`` are never executed. Decorators, class
bodies and default values still run with their ``def``: hence the student process of :mod:`~kincal.exercises.sandbox`.
"""

from __future__ import annotations

import ast
import json
import os
import stat
from dataclasses import dataclass, field
from pathlib import Path

from kincal.errors import InputError
from kincal.exercises.analysis import is_check_import, is_reference_import

__all__ = ["CONSTANT_MODULES", "MAX_NOTEBOOK_BYTES", "Definitions", "SubmissionError",
           "extract_definitions", "format_bytes", "read_code_cells", "snapshot"]

_KEPT = (ast.Import, ast.ImportFrom, ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)

#: Modules whose functions may compute a top-level constant the grader executes.
CONSTANT_MODULES = ("numpy", "math", "cmath", "scipy", "fractions", "statistics")
#: Builtins a top-level constant may call.
_CONSTANT_BUILTINS = {"abs", "bool", "complex", "dict", "divmod", "float", "frozenset", "int", "len", "list", "max",
                      "min", "pow", "range", "round", "set", "sorted", "str", "sum", "tuple", "True", "False", "None"}


#: Largest notebook the grader reads [bytes].
MAX_NOTEBOOK_BYTES = 32 << 20


class SubmissionError(InputError):
    """The file is not a readable notebook or Python file; ``reason`` says which, in a few words."""

    def __init__(self, message: str, reason: str):
        super().__init__(message)
        self.reason = reason


@dataclass
class Definitions:
    """The definitions of one submission, ready to execute.

    Attributes
    ----------
    path : Path
    cells : list of (label, source, module, indexes)
        ``label`` is ``"cell N"`` (notebook) or ``"file"``; ``source`` the
        cell's text (for ``inspect.getsource``); ``module`` the
        :class:`ast.Module` of the kept statements, with the cell's line
        numbers; ``indexes`` their positions among the cell's top-level statements.
    dropped : int
        Top-level statements not executed.
    warnings : list of str
        Cells skipped for a syntax error, and similar.
    dropped_names : dict
        ``{name: "cell N, line L"}`` for names a dropped top-level assignment binds.
    reference_imports : list of str
        ``"cell N, line L: from kincal.exercises.solutions import …"``.
    reference_names : set of str
        Names those imports bind.
    """

    path: Path
    cells: list = field(default_factory=list)
    dropped: int = 0
    warnings: list = field(default_factory=list)
    dropped_names: dict = field(default_factory=dict)
    reference_imports: list = field(default_factory=list)
    reference_names: set = field(default_factory=set)

    @property
    def nodes(self) -> list:
        """Every kept top-level statement, in order."""
        return [node for _, _, module, _ in self.cells for node in module.body]

    @property
    def kept(self) -> list[tuple[str, str, list[int]]]:
        """``(label, source, kept statement indexes)`` of each cell: what the student process executes."""
        return [(label, source, indexes) for label, source, _, indexes in self.cells]

    @property
    def defined_names(self) -> set[str]:
        """Names bound by the kept ``def``/``class`` statements."""
        return {node.name for node in self.nodes
                if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef))}


def format_bytes(n: int) -> str:
    """``1073741824`` → ``"1 GiB"``."""
    for unit, size in (("GiB", 1024**3), ("MiB", 1024**2), ("KiB", 1024)):
        if n >= size:
            return f"{n / size:.3g} {unit}"
    return f"{n} B"


def snapshot(path, destination) -> Path:
    """Copy the notebook ``path`` to ``destination`` without following a link or blocking on a FIFO.

    Raises
    ------
    SubmissionError
        The file cannot be read, is not a regular file, or is larger than :data:`MAX_NOTEBOOK_BYTES`.
    """
    path = Path(path)
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NOFOLLOW | os.O_NONBLOCK | os.O_CLOEXEC)
    except OSError as exc:
        raise SubmissionError(f"{path.name}: cannot be read ({exc.strerror})", "cannot be read") from None
    try:
        info = os.fstat(fd)
        if not stat.S_ISREG(info.st_mode):
            raise SubmissionError(f"{path.name}: not a regular file", "not a regular file")
        if info.st_size > MAX_NOTEBOOK_BYTES:
            raise SubmissionError(f"{path.name}: {format_bytes(info.st_size)}, more than the "
                                  f"{format_bytes(MAX_NOTEBOOK_BYTES)} a notebook may have", "too large")
        with os.fdopen(fd, "rb", closefd=False) as handle:
            data = handle.read(MAX_NOTEBOOK_BYTES + 1)
    except OSError as exc:
        raise SubmissionError(f"{path.name}: cannot be read ({exc.strerror})", "cannot be read") from None
    finally:
        os.close(fd)
    Path(destination).write_bytes(data)
    return Path(destination)


def read_code_cells(path) -> list[tuple[str, str, list[str]]]:
    """``(label, source, tags)`` of every code cell (``"cell N"``, N from 1) or of a ``.py`` file (``"file"``).

    Raises
    ------
    SubmissionError
        Not UTF-8 text, not JSON, or JSON that is not a notebook; the message
        names the file and says which.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError as exc:
        raise SubmissionError(f"{path.name}: not a text file ({exc.reason} at byte {exc.start})",
                              "not UTF-8 text") from None
    if path.suffix == ".py":
        return [("file", text, [])]
    try:
        notebook = json.loads(text)
    except json.JSONDecodeError as exc:
        raise SubmissionError(f"{path.name}: not JSON, so not a notebook ({exc.msg}, line {exc.lineno} "
                              f"column {exc.colno})", "not JSON") from None
    if not isinstance(notebook, dict) or not isinstance(notebook.get("cells"), list):
        raise SubmissionError(f"{path.name}: JSON but not a Jupyter notebook (no 'cells' list)",
                              "JSON but not a notebook")
    cells = []
    for number, cell in enumerate(notebook["cells"], start=1):
        if not isinstance(cell, dict) or cell.get("cell_type") != "code":
            continue
        source = cell.get("source", "")
        if isinstance(source, list):
            source = "".join(str(line) for line in source)
        elif not isinstance(source, str):
            raise SubmissionError(f"{path.name}: cell {number} has a source of type {type(source).__name__}",
                                  "malformed cell")
        tags = cell.get("metadata", {}).get("tags", []) if isinstance(cell.get("metadata"), dict) else []
        cells.append((f"cell {number}", source, [str(tag) for tag in tags] if isinstance(tags, list) else []))
    return cells


def _targets(node) -> list[str] | None:
    """Names an assignment binds, or None if it binds anything else (attributes, subscripts)."""
    targets = node.targets if isinstance(node, ast.Assign) else [node.target]
    names = []
    for target in targets:
        for sub in (target.elts if isinstance(target, ast.Tuple) else [target]):
            if not isinstance(sub, ast.Name):
                return None
            names.append(sub.id)
    return names


def _is_constant(node, known: set[str], modules: set[str]) -> bool:
    """A literal, or an expression of known constants, constant modules and a few builtins."""
    try:
        ast.literal_eval(node)
        return True
    except (ValueError, TypeError, SyntaxError, MemoryError, RecursionError):
        pass  # not a literal: an expression of constants?
    for sub in ast.walk(node):
        if isinstance(sub, (ast.Lambda, ast.ListComp, ast.SetComp, ast.DictComp, ast.GeneratorExp, ast.NamedExpr,
                            ast.Await, ast.Yield, ast.YieldFrom, ast.Starred)):
            return False
        if isinstance(sub, ast.Name) and not (sub.id in known or sub.id in modules or sub.id in _CONSTANT_BUILTINS):
            return False
        if isinstance(sub, ast.Attribute) and sub.attr.startswith("_"):
            return False
    return True


def _constant_module_names(node) -> set[str]:
    """Names an import binds to something of :data:`CONSTANT_MODULES`."""
    out = set()
    if isinstance(node, ast.Import):
        for alias in node.names:
            if alias.name.split(".")[0] in CONSTANT_MODULES:
                out.add(alias.asname or alias.name.split(".")[0])
    elif isinstance(node, ast.ImportFrom) and node.module and not node.level \
            and node.module.split(".")[0] in CONSTANT_MODULES:
        out.update(alias.asname or alias.name for alias in node.names if alias.name != "*")
    return out


def extract_definitions(path) -> Definitions:
    """Parse a notebook (``.ipynb``) or Python file and keep only its definitions (see module notes).

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    Definitions

    Raises
    ------
    SubmissionError
        The file cannot be read as a notebook or Python file.
    """
    path = Path(path)
    out = Definitions(path)
    constants: set[str] = set()
    modules: set[str] = set()
    for label, source, _ in read_code_cells(path):
        code = "\n".join("" if line.lstrip().startswith(("%", "!")) else line for line in source.splitlines())
        try:
            tree = ast.parse(code, filename=f"<{path.name} {label}>")
        except (SyntaxError, ValueError) as exc:  # ValueError: null bytes
            line = f", line {exc.lineno}" if getattr(exc, "lineno", None) else ""
            out.warnings.append(f"{label} has a syntax error ({getattr(exc, 'msg', exc)}{line}): not used")
            continue
        kept = []
        for index, node in enumerate(tree.body):
            where = f"{label}, line {node.lineno}"
            if is_reference_import(node):
                out.dropped += 1
                if not is_check_import(node):
                    out.reference_imports.append(f"{where}: {ast.unparse(node)}")
                    out.reference_names.update(a.asname or a.name.split(".")[0] for a in node.names)
                continue
            if isinstance(node, _KEPT):
                kept.append((index, node))
                modules.update(_constant_module_names(node))
                continue
            if isinstance(node, (ast.Assign, ast.AnnAssign)) and node.value is not None:
                names = _targets(node)
                if names is not None and _is_constant(node.value, constants, modules):
                    kept.append((index, node))
                    constants.update(names)
                    continue
                for name in names or ():
                    out.dropped_names[name] = where
            out.dropped += 1
        if kept:
            out.cells.append((label, code, ast.Module(body=[n for _, n in kept], type_ignores=[]),
                              [i for i, _ in kept]))
    return out
