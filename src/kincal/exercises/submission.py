"""A student's submission, reduced to its definitions: what the grader executes.

``kincal exercises grade`` must not run a notebook the way Jupyter would: a
cell may train for an hour, delete files or plot a thousand figures.  It only
needs the exercise functions.  :func:`extract_definitions` parses every code
cell (Python's :mod:`ast`, nothing is executed) and keeps the top-level
statements that *define* something:

* ``import`` and ``from … import`` statements;
* ``def``, ``async def`` and ``class`` statements (helpers included: an
  exercise function may call another function of the notebook);
* assignments of literal constants (``TOL = 1e-9``, ``AXES = ("x", "y")``).

Everything else at top level — calls, loops, ``with`` blocks, assignments of
computed values such as ``rng = np.random.default_rng(seed)`` — is dropped and
counted.  A cell with a syntax error is skipped and reported; IPython magics
and shell escapes (lines starting with ``%`` or ``!``) are blanked first.
Decorators and default argument values still run when a ``def`` is executed,
which is why the grader executes the definitions in a sandboxed process
(:mod:`kincal.exercises.sandbox`).
"""

from __future__ import annotations

import ast
import json
import linecache
from dataclasses import dataclass, field
from pathlib import Path

__all__ = ["Definitions", "SubmissionError", "execute_definitions", "extract_definitions", "read_code_cells"]

_KEPT = (ast.Import, ast.ImportFrom, ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)


class SubmissionError(ValueError):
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
    cells : list of (label, source, module)
        ``label`` is ``"cell N"`` (notebook) or ``"file"``; ``source`` the
        cell's text (for ``inspect.getsource``); ``module`` the
        :class:`ast.Module` of the kept statements, with the cell's line numbers.
    dropped : int
        Top-level statements not executed.
    warnings : list of str
        Cells skipped for a syntax error, and similar.
    """

    path: Path
    cells: list = field(default_factory=list)
    dropped: int = 0
    warnings: list = field(default_factory=list)

    @property
    def defined_names(self) -> set[str]:
        """Names bound by the kept ``def``/``class`` statements."""
        return {node.name for _, _, module in self.cells for node in module.body
                if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef))}


def read_code_cells(path) -> list[tuple[str, str]]:
    """``(label, source)`` of every code cell of a notebook, or the whole text of a ``.py`` file.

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
        return [("file", text)]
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
        cells.append((f"cell {number}", source))
    return cells


def _is_literal(node) -> bool:
    try:
        ast.literal_eval(node)
    except (ValueError, TypeError, SyntaxError, MemoryError, RecursionError):
        return False
    return True


def _kept(node) -> bool:
    if isinstance(node, _KEPT):
        return True
    if isinstance(node, ast.Assign):
        return all(isinstance(t, ast.Name) for t in node.targets) and _is_literal(node.value)
    if isinstance(node, ast.AnnAssign):
        return isinstance(node.target, ast.Name) and node.value is not None and _is_literal(node.value)
    return False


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
    for label, source in read_code_cells(path):
        code = "\n".join("" if line.lstrip().startswith(("%", "!")) else line for line in source.splitlines())
        try:
            tree = ast.parse(code, filename=f"<{path.name} {label}>")
        except (SyntaxError, ValueError) as exc:  # ValueError: null bytes
            line = f", line {exc.lineno}" if getattr(exc, "lineno", None) else ""
            out.warnings.append(f"{label} has a syntax error ({getattr(exc, 'msg', exc)}{line}): not used")
            continue
        kept = [node for node in tree.body if _kept(node)]
        out.dropped += len(tree.body) - len(kept)
        if kept:
            out.cells.append((label, code, ast.Module(body=kept, type_ignores=[])))
    return out


def execute_definitions(definitions: Definitions, namespace: dict | None = None) -> tuple[dict, list[str]]:
    """Execute the kept statements, cell by cell, in one namespace.

    Statements run one at a time: one that raises (an import of a package
    that is not installed, say) is recorded, and the definitions after it
    in the same cell still run.

    Returns
    -------
    namespace : dict
    errors : list of str
        ``"cell N, line L raised ImportError: …"`` for each failing statement.
    """
    namespace = {"__name__": "__submission__"} if namespace is None else namespace
    errors = []
    for label, source, module in definitions.cells:
        filename = f"<{definitions.path.name} {label}>"
        linecache.cache[filename] = (len(source), None, source.splitlines(keepends=True), filename)
        for node in module.body:
            try:
                code = compile(ast.Module(body=[node], type_ignores=[]), filename, "exec")
                exec(code, namespace)  # noqa: S102 - definitions only, sandboxed
            except Exception as exc:
                errors.append(f"{label}, line {node.lineno} raised {type(exc).__name__}: {exc}")
    return namespace, errors
