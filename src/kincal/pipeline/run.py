"""``reproduce``: the main job as named stages, from the plan to a complete run folder.

The run folder follows the output policy of every command (:mod:`kincal.io.output`); a failed run
is kept as ``RUN.failed``.  A run of some notebooks copies the others from the last complete run
(:mod:`kincal.pipeline.record`).  ``latest`` is moved only to a complete run (every planned notebook
and a built book), and outside ``runs/`` only where a ``latest`` link already exists.
"""

from __future__ import annotations

import datetime as _dt
import logging
import shutil
import time
from dataclasses import replace
from pathlib import Path

from kincal.io.files import atomic_symlink
from kincal.io.output import OutputError, check_failed_folder, check_output_folder, staged_folder
from kincal.pipeline.book import BOOK_PDF, assemble_book, build_book, build_pdf
from kincal.pipeline.execution import check_jobs, default_jobs, execute_all
from kincal.pipeline.parameters import check_run, check_written_parameters, path_values
from kincal.pipeline.plan import REPO_ROOT, NotebookRun, PipelineError, PipelineInputError, planned_runs
from kincal.pipeline.record import (expected_seconds, failure_message, last_complete_run, longest_first, new_record,
                                    now, recorded_seconds, reusable_entry, run_entry, write_record)

logger = logging.getLogger(__name__)

#: Where runs go by default; its ``latest`` link points at the newest complete run.
RUNS_ROOT = REPO_ROOT / "runs"


def reproduce(out: Path | None = None, *, only: list[str] | None = None, extra_parameters: dict | None = None,
              book: bool = True, force: bool = False, notebooks_dir: Path | None = None,
              book_src: Path | None = None, progress: bool = False, quiet: bool = False,
              command: list[str] | None = None, jobs: int | None = None) -> Path:
    """Execute the notebooks and build the book into a new run folder.

    Progress messages go to this package's loggers (INFO), shown by the ``kincal`` command.

    Parameters
    ----------
    out : path, optional
        Run folder, relative to the current folder; default a fresh ``runs/run-<timestamp>``.
    only : list of str, optional
        Run names to execute (default: every planned run).  With ``book``, the others are copied
        from the last complete run where it ran the same notebook with the same values.
    extra_parameters : dict, optional
        ``{run name: {parameter: value}}`` overriding planned parameters.
    book : bool
        Build the book (and its PDF) after the notebooks.
    force : bool
        Replace an existing ``out`` (only after the new run succeeded).
    notebooks_dir, book_src : path, optional
        Where the notebooks and the book sources are (default: the repository's).
    progress : bool
        Papermill's per-cell progress bar on stderr (only when it is a terminal).
    quiet : bool
        Silence the kernels' messages on stderr as well.
    command : list of str, optional
        The command line to record (default: ``sys.argv``).
    jobs : int, optional
        Notebooks executed at once, each in its own process (default ``min(2, cores)``), the
        longest first; the outputs do not depend on it.  A failing notebook does not stop the
        others: every failure is reported, by chapter.

    Returns
    -------
    pathlib.Path
        The finished run folder (absolute).

    Raises
    ------
    PipelineInputError
        Bad parameters, ``runs.toml``, ``jobs`` or output folder (nothing is written).
    PipelineError
        A notebook or the book build failed (the partial run is kept as ``RUN.failed``, with the
        other notebooks' outputs and a ``run.json`` naming the failures).
    """
    try:
        jobs = default_jobs() if jobs is None else check_jobs(jobs)
    except ValueError as exc:
        raise PipelineInputError(str(exc)) from None
    out = Path(out).absolute() if out else default_run_dir()
    notebooks_dir = Path(notebooks_dir or REPO_ROOT / "notebooks").absolute()
    book_src = Path(book_src or REPO_ROOT / "book").absolute()
    planned, selected = _plan(notebooks_dir, only, extra_parameters or {})
    checked = [(run, check_run(run)) for run in (planned if book else selected)]  # every check before any execution
    inputs = _check_outputs(out, checked, [notebooks_dir, book_src], force)
    failed = out.with_name(out.name + ".failed")
    previous = last_complete_run(out.parent, RUNS_ROOT) if book and only else None
    record = new_record(command, jobs)
    try:
        with staged_folder(out, force=force, inputs=inputs, keep_failed=failed) as partial:
            to_execute = _copy_reusable(checked, selected, previous, partial, record)
            _execute(to_execute, partial, record, last_complete_run(out.parent, RUNS_ROOT), out.name,
                     jobs=jobs, progress=progress, quiet=quiet)
            if book:
                assemble_book(partial, book_src=book_src, runs=planned)
                build_book(partial / "book")
                record["pdf"] = BOOK_PDF if build_pdf(partial / "book", partial) else None
            record.update(book=book, complete=book and len(record["runs"]) == len(planned), finished=now())
            write_record(partial, record, name=out.name)
    except OutputError as exc:  # the output folder appeared while running
        raise PipelineInputError(str(exc)) from None
    except PipelineError as exc:
        logger.info("run failed; partial outputs kept in %s", failed)
        raise type(exc)(f"{exc} (partial outputs kept in {failed})") from exc
    if record["complete"]:
        _point_latest(out)
    logger.info("run complete: %s; open %s%s", out, out / "index.html",
                f"; book: {out / 'book' / '_build' / 'html' / 'index.html'}" if book else "")
    return out


def default_run_dir() -> Path:
    """A fresh folder name under ``runs/``: ``runs/run-YYYYmmdd-HHMMSS``."""
    stamp = _dt.datetime.now(_dt.timezone.utc).strftime("%Y%m%d-%H%M%S")
    candidate, k = RUNS_ROOT / f"run-{stamp}", 1
    while candidate.exists() or candidate.with_name(candidate.name + ".partial").exists():
        k += 1
        candidate = RUNS_ROOT / f"run-{stamp}-{k}"
    return candidate


def _plan(notebooks_dir: Path, only, extra_parameters: dict) -> tuple[list[NotebookRun], list[NotebookRun]]:
    """Every planned run with its extra parameters, and those selected by ``only``."""
    planned = planned_runs(notebooks_dir)
    unknown = sorted(set(only or ()) - {r.name for r in planned})
    if unknown:
        raise PipelineInputError(f"unknown run(s) {', '.join(unknown)}; planned: {', '.join(r.name for r in planned)}")
    planned = [replace(r, parameters={**r.parameters, **extra_parameters.get(r.name, {})}) for r in planned]
    return planned, [r for r in planned if not only or r.name in only]


def _check_outputs(out: Path, checked, sources: list[Path], force: bool) -> list:
    """The output policy for the run folder, ``RUN.failed`` and the written path parameters; return the inputs."""
    inputs = sources + path_values(checked)
    try:
        check_output_folder(out, force=force, inputs=inputs)
        check_failed_folder(out.with_name(out.name + ".failed"))
        check_written_parameters(checked, inputs)
    except OutputError as exc:
        raise PipelineInputError(str(exc).replace(" (use --force to replace it)",
                                                  "; choose another --out or pass --force")) from None
    return inputs


def _copy_reusable(checked, selected, previous: Path | None, partial: Path, record: dict) -> list:
    """Record every run; copy from ``previous`` those not selected that it ran alike; return the others."""
    to_execute = []
    for run, values in checked:
        entry = run_entry(run, values)
        reused = reusable_entry(previous, run, values) if run not in selected else None
        if reused is None:
            to_execute.append((run, values))
        else:
            logger.info("%s: copied from %s (same notebook and parameters)", run.name, previous)
            (partial / "notebooks").mkdir(exist_ok=True)
            shutil.copy2(previous / "notebooks" / f"{run.name}.ipynb", partial / "notebooks")
            if (previous / "results" / run.name).is_dir():
                shutil.copytree(previous / "results" / run.name, partial / "results" / run.name)
            entry.update(executed=False, copied_from=str(previous), seconds=reused.get("seconds"))
        record["runs"].append(entry)
    return to_execute


def _execute(to_execute: list, partial: Path, record: dict, last: Path | None, name: str, **options) -> None:
    """Execute the notebooks, the longest first, and record each outcome; every failure at the end, by chapter."""
    recorded = recorded_seconds(last)
    expected = {run.name: seconds for run, _ in to_execute if (seconds := expected_seconds(run, recorded)) is not None}
    start = time.perf_counter()
    outcomes = execute_all(longest_first(to_execute, expected), partial, **options)
    record["notebooks_wall_s"] = round(time.perf_counter() - start, 1)  # with jobs > 1, less than the sum
    for entry in record["runs"]:
        if entry["name"] in outcomes:
            outcome = outcomes[entry["name"]]
            entry.update(executed=True, seconds=outcome.seconds)
            if outcome.error is not None:
                entry["error"] = outcome.error
    errors = [(entry["name"], entry["error"]) for entry in record["runs"] if "error" in entry]  # planned order
    if errors:
        record.update(book=False, complete=False, finished=now())
        write_record(partial, record, name=name)
        raise PipelineError(failure_message(errors, len(outcomes)))


def _point_latest(run_dir: Path) -> None:
    """Point ``latest`` beside ``run_dir`` at it: in :data:`RUNS_ROOT`, or where a ``latest`` link already is.

    A real file or folder named ``latest`` is never replaced.
    """
    latest = run_dir.parent / "latest"
    if not latest.is_symlink() and (latest.exists() or run_dir.parent.resolve() != Path(RUNS_ROOT).resolve()):
        return
    atomic_symlink(run_dir.name, latest)  # one rename: latest always points at a complete run
