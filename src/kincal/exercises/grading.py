"""Grading a folder of student notebooks: ``kincal exercises grade FOLDER --out grades.csv``.

One notebook per student (the student is the file stem; every other entry of the folder gets a row
saying why it is not graded, :func:`survey_folder`), copied first, then graded by
:func:`~kincal.exercises.grader.grade_submission`, up to ``jobs`` at once: one row per student and
exercise of every chapter a submission attempts (or of the chapters given).
"""

from __future__ import annotations

import os
import stat
import tempfile
from collections import Counter
from concurrent.futures import ThreadPoolExecutor, as_completed
from dataclasses import asdict, dataclass
from pathlib import Path

from kincal.exercises import load_exercises
from kincal.exercises.grader import DEFAULT_SEEDS, grade_submission, unreadable_outcome
from kincal.exercises.submission import SubmissionError, snapshot
from kincal.io import csv as io_csv

__all__ = ["GRADE_COLUMNS", "SUMMARY_COLUMNS", "GradeRow", "grade_folder", "summarise", "survey_folder", "write_csv"]

#: Columns of the grade sheet.
GRADE_COLUMNS = ("student", "exercise", "passed", "diagnosis", "seconds", "kind", "file", "details")
#: Columns of the per-exercise summary.
SUMMARY_COLUMNS = ("exercise", "chapter", "students", "passed", "failed", "pass_rate", "most_common_diagnosis",
                   "most_common_count")


@dataclass
class GradeRow:
    """One row of the grade sheet: one student and one exercise."""

    student: str
    exercise: str
    passed: bool
    diagnosis: str
    seconds: float
    kind: str
    file: str
    details: str = ""


def survey_folder(folder) -> list[tuple[Path, str | None]]:
    """Every entry of ``folder`` (``.ipynb_checkpoints`` excepted), sorted by name, with why it is refused.

    Returns
    -------
    list of (Path, str or None)
        ``None`` for a notebook to grade (a regular file whose name ends in
        ``.ipynb``, in any case: ``Eve.IPYNB``); otherwise the reason it is not
        graded: a symbolic link (never followed), a folder, a special file
        (FIFO, socket, device), or a file that is not a notebook.
    """
    folder = Path(folder)
    out = []
    for name in sorted(os.listdir(folder)):
        if name == ".ipynb_checkpoints":  # Jupyter's own, never a submission
            continue
        path = folder / name
        try:
            mode = os.lstat(path).st_mode
        except OSError as exc:
            out.append((path, f"unreadable ({exc.strerror})"))
            continue
        if stat.S_ISLNK(mode):
            out.append((path, "a symbolic link: not followed (hand in the notebook itself)"))
        elif stat.S_ISDIR(mode):
            out.append((path, "a folder, not a notebook"))
        elif not stat.S_ISREG(mode):
            what = ("a FIFO (named pipe)" if stat.S_ISFIFO(mode) else "a socket" if stat.S_ISSOCK(mode)
                    else "a device" if stat.S_ISCHR(mode) or stat.S_ISBLK(mode) else "not a regular file")
            out.append((path, f"a special file: {what}"))
        elif not name.lower().endswith(".ipynb"):
            out.append((path, "not a notebook (only *.ipynb files are graded)"))
        else:
            out.append((path, None))
    return out


def grade_folder(folder, *, chapters=None, seed: int = 0, seeds: int = DEFAULT_SEEDS, time_limit: float = 60.0,
                 memory_bytes: int | None = 2 * 1024**3, jobs: int = 1, progress=None,
                 require_isolation: bool = False) -> list[GradeRow]:
    """Grade every entry of ``folder``; one :class:`GradeRow` per student and exercise (see the module notes).

    Parameters
    ----------
    folder : str or Path
    chapters : iterable of int, optional
        Exercises of these chapters; default the chapters any submission attempts.
    seed, seeds, time_limit, memory_bytes, require_isolation
        As in :func:`grade_submission`.
    jobs : int
        Submissions checked at once.
    progress : callable ``(path, outcome) -> None``, optional
        Called as each submission is checked, in completion order, with the
        dict :func:`grade_submission` returns.

    Returns
    -------
    list of GradeRow
        Sorted by file name, exercises in book order.
    """
    exercises_by_name = load_exercises()
    entries = survey_folder(folder)
    chosen = set(chapters) if chapters else None
    wanted = None if chosen is None else [name for name, e in exercises_by_name.items() if e.chapter in chosen]
    outcomes = {}
    with tempfile.TemporaryDirectory(prefix="kincal-class-") as copies:
        copied = {}
        for k, (path, refused) in enumerate(entries):
            if refused is not None:
                continue
            target = Path(copies, f"{k:04d}.ipynb")
            try:
                copied[path] = snapshot(path, target)
            except SubmissionError as exc:
                outcomes[path] = {"found": None, "warnings": [], "results": {}, **unreadable_outcome(exc)}

        def one(path):
            return path, grade_submission(path, wanted, seed=seed, seeds=seeds, time_limit=time_limit,
                                          memory_bytes=memory_bytes, copy=copied[path],
                                          require_isolation=require_isolation, hidden=[copies], parent=copies)

        with ThreadPoolExecutor(max_workers=max(1, int(jobs))) as pool:
            futures = [pool.submit(one, path) for path in copied]
            for future in as_completed(futures):
                path, outcome = future.result()
                outcomes[path] = outcome
                if progress is not None:
                    progress(path, outcome)
    if wanted is None:
        attempted = {exercises_by_name[name].chapter for o in outcomes.values() for name in (o["found"] or ())}
        wanted = [name for name, e in exercises_by_name.items() if e.chapter in attempted]
    rows = []
    for path, refused in entries:
        if refused is not None:
            rows.append(GradeRow(path.stem if refused.startswith("not a notebook") else path.name, "", False,
                                 f"not graded: {refused}", 0.0, "refused", path.name,
                                 f"{path.name} is {refused}."))
        else:
            rows.extend(_rows_for(path, outcomes[path], wanted))
    return rows


def _rows_for(path: Path, outcome: dict, wanted: list[str]) -> list[GradeRow]:
    student = path.stem
    warnings = "; ".join(outcome["warnings"])
    if outcome["unreadable"]:
        kind, diagnosis = outcome["load_failure"]
        return [GradeRow(student, name, False, diagnosis, 0.0, kind, path.name, outcome["unreadable"])
                for name in (wanted or [""])]
    if not wanted:
        return [GradeRow(student, "", False, "no exercise functions found", 0.0, "missing", path.name, warnings)]
    rows = []
    for name in wanted:
        result = outcome["results"].get(name)
        if result is None:
            hint = f" ({warnings})" if warnings else ""
            rows.append(GradeRow(student, name, False, "function missing", 0.0, "missing", path.name,
                                 f"No function named `{name}` in {path.name}{hint}."))
            continue
        details = result["details"] + (f"\nNotes on the notebook: {warnings}" if warnings else "")
        rows.append(GradeRow(student, name, result["passed"], result["diagnosis"], result["seconds"], result["kind"],
                             path.name, details))
    return rows


def summarise(rows: list[GradeRow]) -> list[dict]:
    """Per exercise: students, passed, failed, pass rate and the most common diagnosis among the failures.

    Ties between diagnoses are broken alphabetically, so the summary does not depend on the order of the rows.
    """
    exercises_by_name = load_exercises()
    by_exercise: dict[str, list[GradeRow]] = {}
    for row in rows:
        if row.exercise:  # entries refused as a whole (not a notebook, a link …) are no exercise's
            by_exercise.setdefault(row.exercise, []).append(row)
    out = []
    for name, group in by_exercise.items():
        n_passed = sum(r.passed for r in group)
        failures = Counter(r.diagnosis for r in group if not r.passed)
        # most frequent first; among equally frequent diagnoses, the alphabetically first (deterministic)
        common, count = min(failures.items(), key=lambda kv: (-kv[1], kv[0])) if failures else ("", 0)
        exercise = exercises_by_name.get(name)
        out.append({"exercise": name, "chapter": exercise.chapter if exercise else "", "students": len(group),
                    "passed": n_passed, "failed": len(group) - n_passed,
                    "pass_rate": round(n_passed / len(group), 3), "most_common_diagnosis": common,
                    "most_common_count": count})
    return out


def write_csv(path, rows, columns) -> Path:
    """Write ``rows`` (dicts or :class:`GradeRow`) as CSV with ``columns``, atomically (:mod:`kincal.io.csv`)."""
    columns = list(columns)
    table = (asdict(row) if isinstance(row, GradeRow) else row for row in rows)
    return Path(io_csv.write_csv(path, columns, ([row.get(c, "") for c in columns] for row in table)))
