"""Running the checks of a student notebook (or script) outside Jupyter: ``kincal exercises check FILE``.

The notebook's code cells run in one namespace, except those tagged ``check`` (the checker calls)
and ``open`` (open-ended parts, which may run long experiments); then the checker of every
exercise whose function it defines. The other tags: ``parameters`` (the first cell: ``seed``,
which ``--seed`` overrides) and ``exercise`` (a stub the student fills in).
"""

from __future__ import annotations

import linecache
from dataclasses import dataclass
from pathlib import Path

from kincal.exercises import load_exercises
from kincal.exercises.checking import CheckResult
from kincal.exercises.registry import EXERCISES, NOTEBOOKS, Exercise
from kincal.exercises.submission import read_code_cells

load_exercises()  # every chapter's exercises registered in EXERCISES

__all__ = ["CellError", "NotebookReport", "check_file", "execute_cells"]

#: Cells with these tags are not executed by :func:`check_file`.
SKIPPED_TAGS = ("check", "open")


@dataclass
class CellError:
    """A cell that raised while the notebook was executed."""

    cell: str
    error: str

    def __str__(self) -> str:
        return f"{self.cell} raised {self.error}"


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


def execute_cells(cells, *, label: str = "notebook") -> tuple[dict, list[CellError]]:
    """Execute ``(cell label, source)`` pairs in one new namespace; a failing cell is recorded, not fatal.

    IPython magics and shell escapes (lines starting with ``%`` or ``!``) are skipped.
    """
    namespace = {"__name__": "__exercises__"}
    errors = []
    for cell, source in cells:
        code = "\n".join("" if line.lstrip().startswith(("%", "!")) else line for line in source.splitlines())
        filename = f"<{label} {cell}>"
        # inspect.getsource of the functions defined, for the explicit-inverse check
        linecache.cache[filename] = (len(code), None, code.splitlines(keepends=True), filename)
        try:
            exec(compile(code, filename, "exec"), namespace)  # noqa: S102 - running the student's own cells
        except Exception as exc:
            errors.append(CellError(cell, f"{type(exc).__name__}: {exc}"))
    return namespace, errors


def check_file(path, *, seed: int | None = None) -> NotebookReport:
    """Execute a student notebook (``.ipynb``) or script (``.py``) and run its checkers.

    Parameters
    ----------
    path : str or Path
        A student notebook from ``exercises/`` (any copy of it; the exercises are recognised by
        the file name, else by the function names defined) or a Python file defining the functions.
    seed : int, optional
        Overrides the notebook's ``seed`` parameter (default: the notebook's, else 0).

    Returns
    -------
    NotebookReport

    Raises
    ------
    kincal.exercises.submission.SubmissionError
        The file is not a readable notebook or Python file.
    """
    path = Path(path)
    cells = [(cell, source) for cell, source, tags in read_code_cells(path) if not set(tags) & set(SKIPPED_TAGS)]
    namespace, errors = execute_cells(cells, label=path.name)
    seed = namespace.get("seed", 0) if seed is None else seed
    chapter = next((c for c, name in NOTEBOOKS.items() if name == path.name), None)
    exercises = [e for e in EXERCISES.values()
                 if (e.chapter == chapter if chapter is not None else callable(namespace.get(e.function)))]
    results = []
    for exercise in exercises:
        function = namespace.get(exercise.function)
        if not callable(function):
            result = CheckResult(exercise.function, False, 0, 0, kind="missing",
                                 message=f"No function named `{exercise.function}` in {path.name}: the function "
                                         "name is the contract — keep the name of the stub.")
        else:
            result = exercise.checker(function, seed=int(seed))
        results.append((exercise, result))
    return NotebookReport(path, results, errors)
