"""Running the checks of a student notebook (or script) outside Jupyter.

``kincal exercises check exercises/01_dh_exercises.ipynb`` executes the
notebook's code cells — except those tagged ``check`` (the checker calls) and
``open`` (the open-ended parts, which may run long experiments) — in one
namespace, then runs the checker of every exercise whose function it finds.

Cell tags used by the student notebooks:

``parameters``
    First cell: ``seed`` (papermill-style; ``--seed`` overrides it).
``exercise``
    A stub the student fills in: one function raising ``NotImplementedError``.
``check``
    The cell that calls the checker, e.g. ``check_craig_link_transform(craig_link_transform, seed=seed)``.
``open``
    Open-ended work, not executed by the command line.
"""

from __future__ import annotations

import json
import linecache
from dataclasses import dataclass
from pathlib import Path

from kincal.exercises.checking import CheckResult
from kincal.exercises import load_exercises
from kincal.exercises.registry import EXERCISES, NOTEBOOKS, Exercise

load_exercises()  # every chapter's exercises registered in EXERCISES

__all__ = ["CellError", "NotebookReport", "check_file", "code_cells", "execute_cells", "load_notebook"]

#: Cells with these tags are not executed by :func:`check_file`.
SKIPPED_TAGS = ("check", "open")


class NotebookError(ValueError):
    """The file is not a readable notebook or script."""


@dataclass
class CellError:
    """A cell that raised while the notebook was executed."""

    cell: int
    error: str

    def __str__(self) -> str:
        return f"cell {self.cell} raised {self.error}"


@dataclass
class NotebookReport:
    """Results of :func:`check_file`: one :class:`CheckResult` per exercise found, plus cell errors."""

    path: Path
    results: list[tuple[Exercise, CheckResult]]
    errors: list[CellError]

    @property
    def passed(self) -> bool:
        return bool(self.results) and all(r.passed for _, r in self.results)

    def __str__(self) -> str:
        lines = [f"{self.path}:"]
        lines += [f"  warning: {e}" for e in self.errors]
        for exercise, result in self.results:
            lines.append(f"  [{exercise.label}] " + str(result).replace("\n", "\n      "))
        n_ok = sum(r.passed for _, r in self.results)
        lines.append(f"{n_ok} of {len(self.results)} exercises pass.")
        return "\n".join(lines)


def load_notebook(path) -> dict:
    """Read a notebook's JSON, with a clear error naming the file."""
    path = Path(path)
    try:
        notebook = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise NotebookError(f"{path}: not a readable notebook ({exc})") from None
    if not isinstance(notebook, dict) or not isinstance(notebook.get("cells"), list):
        raise NotebookError(f"{path}: not a Jupyter notebook (no 'cells' list)")
    return notebook


def code_cells(notebook: dict) -> list[tuple[int, str, list[str]]]:
    """``(cell number from 1, source, tags)`` of every code cell."""
    out = []
    for k, cell in enumerate(notebook["cells"], start=1):
        if cell.get("cell_type") != "code":
            continue
        source = cell.get("source", "")
        source = "".join(source) if isinstance(source, list) else str(source)
        out.append((k, source, list(cell.get("metadata", {}).get("tags", []))))
    return out


def _register_source(filename: str, source: str) -> None:
    """Make ``inspect.getsource`` work on functions defined by ``exec`` (the inverse check reads it)."""
    linecache.cache[filename] = (len(source), None, source.splitlines(keepends=True), filename)


def execute_cells(cells, namespace: dict | None = None, *, label: str = "notebook") -> tuple[dict, list[CellError]]:
    """Execute ``(number, source)`` pairs in one namespace; a failing cell is recorded, not fatal.

    IPython magics and shell escapes (lines starting with ``%`` or ``!``) are skipped.
    """
    namespace = {"__name__": "__exercises__"} if namespace is None else namespace
    errors = []
    for number, source in cells:
        code = "\n".join("" if line.lstrip().startswith(("%", "!")) else line for line in source.splitlines())
        filename = f"<{label} cell {number}>"
        _register_source(filename, code)
        try:
            exec(compile(code, filename, "exec"), namespace)  # noqa: S102 - running the student's own cells
        except Exception as exc:
            errors.append(CellError(number, f"{type(exc).__name__}: {exc}"))
    return namespace, errors


def _exercises_for_file(path: Path, namespace: dict) -> list[Exercise]:
    chapter = next((c for c, name in NOTEBOOKS.items() if name == path.name), None)
    if chapter is not None:
        return [e for e in EXERCISES.values() if e.chapter == chapter]
    return [e for e in EXERCISES.values() if callable(namespace.get(e.function))]


def check_file(path, *, seed: int | None = None) -> NotebookReport:
    """Execute a student notebook (``.ipynb``) or script (``.py``) and run its checkers.

    Parameters
    ----------
    path : str or Path
        A student notebook from ``exercises/`` (any copy of it; the exercises
        are recognised by the file name, else by the function names defined)
        or a Python file defining the functions.
    seed : int, optional
        Overrides the notebook's ``seed`` parameter (default: the notebook's,
        else 0).

    Returns
    -------
    NotebookReport
    """
    path = Path(path)
    if path.suffix == ".py":
        try:
            source = path.read_text(encoding="utf-8")
        except UnicodeDecodeError as exc:
            raise NotebookError(f"{path}: not a text file ({exc})") from None
        namespace, errors = execute_cells([(1, source)], label=path.name)
    else:
        cells = [(k, src) for k, src, tags in code_cells(load_notebook(path))
                 if not any(t in SKIPPED_TAGS for t in tags)]
        namespace, errors = execute_cells(cells, label=path.name)
    if seed is None:
        seed = namespace.get("seed", 0)
    results = []
    for exercise in _exercises_for_file(path, namespace):
        function = namespace.get(exercise.function)
        if not callable(function):
            result = CheckResult(exercise.function, False, 0, 0, kind="missing",
                                 message=f"No function named `{exercise.function}` in {path.name}: the function "
                                         "name is the contract — keep the name of the stub.")
        else:
            result = exercise.checker(function, seed=int(seed))
        results.append((exercise, result))
    return NotebookReport(path, results, errors)
