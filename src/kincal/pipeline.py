"""The main job: execute the chapter notebooks with papermill, then build the book.

A *run* is one folder holding everything one execution produced::

    RUN/
      notebooks/<name>.ipynb     executed notebooks (what the book renders)
      results/<name>/            tables, figures and metrics each notebook wrote
      book/                      the book sources assembled for this run
      book/_build/html/          the rendered book
      run.json                   what ran, with which parameters, how long

Which notebooks run: every ``notebooks/*.ipynb`` once with its defaults, plus
the extra runs listed in ``notebooks/runs.toml`` (the same notebook again with
other parameters, e.g. a heavy-tailed noise model)::

    [[run]]
    notebook = "04_rs10n_experiments.ipynb"
    name = "04_rs10n_experiments_student_t"
    parameters = { noise = "student-t:0.01:3" }

Every notebook that declares an ``output_dir`` parameter gets
``RUN/results/<name>``.  A notebook may name a validator in its metadata
(``"kincal": {"validator": "module:function"}``); it is called with the final
parameters before anything executes, so a bad value fails at once.

A run never overwrites another: it is built in ``RUN.partial`` and renamed to
``RUN`` only when everything succeeded; an existing ``RUN`` is refused unless
``force``.  A failed run is left as ``RUN.failed`` for inspection.
"""

from __future__ import annotations

import datetime as _dt
import importlib
import json
import os
import shutil
import subprocess
import sys
import time
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

#: The repository root (``src/kincal/pipeline.py`` -> root).
REPO_ROOT = Path(__file__).resolve().parents[2]


class PipelineError(RuntimeError):
    """A notebook run or the book build cannot proceed; the message says why."""


@dataclass(frozen=True)
class NotebookRun:
    """One execution of one notebook.

    Attributes
    ----------
    notebook : pathlib.Path
        Source notebook (committed without outputs).
    name : str
        Name of the executed notebook and of its results folder.
    parameters : dict
        Values papermill injects (``-p``); ``output_dir`` is added by the pipeline.
    """

    notebook: Path
    name: str
    parameters: dict = field(default_factory=dict)


def notebook_parameters(path: Path) -> dict:
    """Declared parameters of a notebook, ``{name: default}`` (from its ``parameters`` cell)."""
    import papermill

    info = papermill.inspect_notebook(str(path))
    return {name: spec.get("default") for name, spec in info.items()}


def _notebook_validator(path: Path):
    meta = json.loads(path.read_text(encoding="utf-8")).get("metadata", {}).get("kincal", {})
    target = meta.get("validator")
    if not target:
        return None
    module, _, function = target.partition(":")
    return getattr(importlib.import_module(module), function)


def _literal(text: str):
    """Evaluate a default from a parameters cell (a Python literal) or return it unchanged."""
    import ast

    try:
        return ast.literal_eval(text)
    except (ValueError, SyntaxError, TypeError):
        return text


def check_run(run: NotebookRun) -> dict:
    """Validate a run's parameters before anything executes; return the merged values.

    Raises
    ------
    PipelineError
        If the notebook does not exist, a parameter is not declared in its
        ``parameters`` cell, a value's type differs from the default's, or the
        notebook's validator rejects the values.
    """
    if not run.notebook.exists():
        raise PipelineError(f"notebook {str(run.notebook)!r} does not exist")
    declared = notebook_parameters(run.notebook)
    unknown = sorted(set(run.parameters) - set(declared))
    if unknown:
        raise PipelineError(
            f"{run.notebook.name}: unknown parameter(s) {', '.join(unknown)}; "
            f"declared: {', '.join(sorted(declared)) or 'none'}"
        )
    merged = {name: _literal(value) if isinstance(value, str) else value for name, value in declared.items()}
    for name, value in run.parameters.items():
        default = merged.get(name)
        if default is not None and not _compatible(default, value):
            raise PipelineError(
                f"{run.notebook.name}: parameter {name!r} expects {type(default).__name__} "
                f"(default {default!r}), got {value!r}"
            )
        merged[name] = value
    validator = _notebook_validator(run.notebook)
    if validator is not None:
        try:
            validator(**{k: v for k, v in merged.items() if k != "output_dir"})
        except (ValueError, TypeError, KeyError) as exc:
            raise PipelineError(f"{run.notebook.name}: invalid parameters: {exc}") from None
    return merged


def _compatible(default, value) -> bool:
    if isinstance(default, bool) or isinstance(value, bool):
        return isinstance(default, bool) and isinstance(value, bool)
    if isinstance(default, (int, float)):
        return isinstance(value, (int, float))
    if isinstance(default, (list, tuple)):
        return isinstance(value, (list, tuple))
    return isinstance(value, type(default))


def planned_runs(notebooks_dir: Path | None = None) -> list[NotebookRun]:
    """Every notebook once with its defaults, then the extra runs of ``runs.toml``."""
    notebooks_dir = Path(notebooks_dir or REPO_ROOT / "notebooks")
    runs = [NotebookRun(p, p.stem) for p in sorted(notebooks_dir.glob("*.ipynb"))]
    extra = notebooks_dir / "runs.toml"
    if extra.exists():
        try:
            table = tomllib.loads(extra.read_text(encoding="utf-8"))
        except tomllib.TOMLDecodeError as exc:
            raise PipelineError(f"{extra}: not valid TOML: {exc}") from None
        for i, entry in enumerate(table.get("run", []), start=1):
            if "notebook" not in entry or "name" not in entry:
                raise PipelineError(f"{extra}: run {i} needs 'notebook' and 'name'")
            runs.append(NotebookRun(notebooks_dir / entry["notebook"], entry["name"], dict(entry.get("parameters", {}))))
    names = [r.name for r in runs]
    duplicates = sorted({n for n in names if names.count(n) > 1})
    if duplicates:
        raise PipelineError(f"run names must be unique, repeated: {', '.join(duplicates)}")
    return runs


def default_run_dir(root: Path | None = None) -> Path:
    """A fresh folder name under ``runs/``: ``runs/run-YYYYmmdd-HHMMSS``."""
    root = Path(root or REPO_ROOT / "runs")
    stamp = _dt.datetime.now(_dt.timezone.utc).strftime("%Y%m%d-%H%M%S")
    candidate = root / f"run-{stamp}"
    k = 1
    while candidate.exists() or candidate.with_name(candidate.name + ".partial").exists():
        k += 1
        candidate = root / f"run-{stamp}-{k}"
    return candidate


def execute_notebook(run: NotebookRun, parameters: dict, run_dir: Path, *, log=print) -> Path:
    """Execute one notebook with papermill into ``run_dir/notebooks/<name>.ipynb``."""
    import papermill

    out_notebook = run_dir / "notebooks" / f"{run.name}.ipynb"
    out_notebook.parent.mkdir(parents=True, exist_ok=True)
    values = dict(parameters)
    if "output_dir" in notebook_parameters(run.notebook):
        results = run_dir / "results" / run.name
        results.mkdir(parents=True, exist_ok=True)
        values["output_dir"] = str(results)
    log(f"[kincal] executing {run.notebook.name} as {run.name} ...")
    start = time.perf_counter()
    # The kernel must import the same kincal as this process, whatever its working folder:
    # put this package's source folder (absolute) first on the kernel's PYTHONPATH.
    previous = os.environ.get("PYTHONPATH")
    entries = [str(Path(__file__).resolve().parents[1])]
    entries += [str(Path(p).resolve()) for p in (previous or "").split(os.pathsep) if p]
    os.environ["PYTHONPATH"] = os.pathsep.join(entries)
    try:
        papermill.execute_notebook(
            str(run.notebook),
            str(out_notebook),
            parameters={k: v for k, v in values.items() if k in run.parameters or k == "output_dir"},
            kernel_name="python3",
            cwd=str(run.notebook.parent),
            progress_bar=False,
            log_output=False,
        )
    except Exception as exc:  # papermill wraps the cell error
        raise PipelineError(f"notebook {run.notebook.name} (run {run.name}) failed: {exc}") from exc
    finally:
        if previous is None:
            os.environ.pop("PYTHONPATH", None)
        else:
            os.environ["PYTHONPATH"] = previous
    log(f"[kincal]   done in {time.perf_counter() - start:.1f} s")
    return out_notebook


def tag_for_book(notebook_path: Path) -> None:
    """Tidy an executed notebook for reading: the code cells before its title are collapsed.

    The first cell of every chapter is its ``parameters`` cell (papermill needs it first), and
    imports follow; in the book they would stand above the chapter title.  This hides them
    behind a toggle (``hide-cell``), and removes papermill's ``injected-parameters`` cell, whose
    values (e.g. the run folder) are an artefact of the run.  Only cell tags change.
    """
    notebook = json.loads(notebook_path.read_text(encoding="utf-8"))
    for cell in notebook.get("cells", []):
        if cell.get("cell_type") == "markdown":
            break
        tags = cell.setdefault("metadata", {}).setdefault("tags", [])
        wanted = "remove-cell" if "injected-parameters" in tags else "hide-cell"
        if wanted not in tags:
            tags.append(wanted)
    notebook_path.write_text(json.dumps(notebook, indent=1, ensure_ascii=False) + "\n", encoding="utf-8")


def assemble_book(run_dir: Path, *, book_src: Path | None = None) -> Path:
    """Copy the book sources into the run and put the executed notebooks beside them.

    The copies in the book get :func:`tag_for_book`; ``RUN/notebooks`` keeps papermill's output.
    """
    book_src = Path(book_src or REPO_ROOT / "book")
    target = run_dir / "book"
    shutil.copytree(book_src, target, ignore=shutil.ignore_patterns("_build", "generated"))
    for folder in ("notebooks", "results"):
        if (run_dir / folder).exists():
            shutil.copytree(run_dir / folder, target / folder, dirs_exist_ok=True)
    for notebook in sorted((target / "notebooks").glob("*.ipynb")):
        tag_for_book(notebook)
    return target


def build_book(book_dir: Path, *, log=print) -> Path:
    """Build the book with Jupyter Book 1 (warnings are errors); return the HTML folder."""
    log("[kincal] building the book ...")
    # Jupyter Book 1 has no ``python -m jupyter_book``; call its CLI in this interpreter.
    command = [sys.executable, "-c", "from jupyter_book.cli.main import main; main()",
               "build", str(book_dir), "--warningiserror", "--keep-going"]
    proc = subprocess.run(command, capture_output=True, text=True)
    (book_dir / "build.log").write_text(proc.stdout + proc.stderr, encoding="utf-8")
    if proc.returncode != 0:
        tail = "\n".join((proc.stdout + proc.stderr).splitlines()[-40:])
        raise PipelineError(f"the book build failed (log: {book_dir / 'build.log'}):\n{tail}")
    html = book_dir / "_build" / "html"
    log("[kincal]   book built")
    return html


def reproduce(
    out: Path | None = None,
    *,
    only: list[str] | None = None,
    extra_parameters: dict | None = None,
    book: bool = True,
    force: bool = False,
    notebooks_dir: Path | None = None,
    book_src: Path | None = None,
    log=print,
) -> Path:
    """Execute the notebooks and build the book into a new run folder.

    Parameters
    ----------
    out : path, optional
        Run folder; a fresh ``runs/run-<timestamp>`` by default.
    only : list of str, optional
        Run names to execute (default: all planned runs).
    extra_parameters : dict, optional
        ``{run name: {parameter: value}}`` overriding planned parameters.
    book : bool
        Build the book after the notebooks.
    force : bool
        Replace an existing ``out`` (only after the new run succeeded).
    notebooks_dir, book_src : path, optional
        Where the notebooks and the book sources are (default: the repository's).

    Returns
    -------
    pathlib.Path
        The finished run folder.
    """
    out = Path(out) if out else default_run_dir()
    if out.exists() and not force:
        raise PipelineError(f"output folder {str(out)!r} exists; choose another --out or pass --force")
    runs = planned_runs(notebooks_dir)
    if only:
        unknown = sorted(set(only) - {r.name for r in runs})
        if unknown:
            raise PipelineError(f"unknown run(s) {', '.join(unknown)}; planned: {', '.join(r.name for r in runs)}")
        runs = [r for r in runs if r.name in only]
    extra_parameters = extra_parameters or {}
    runs = [
        NotebookRun(r.notebook, r.name, {**r.parameters, **extra_parameters.get(r.name, {})}) for r in runs
    ]
    checked = [(run, check_run(run)) for run in runs]  # every check before any execution
    partial = out.with_name(out.name + ".partial")
    if partial.exists():
        shutil.rmtree(partial)
    partial.mkdir(parents=True)
    record = {"started": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"), "runs": []}
    try:
        for run, parameters in checked:
            start = time.perf_counter()
            execute_notebook(run, parameters, partial, log=log)
            record["runs"].append(
                {"name": run.name, "notebook": run.notebook.name, "parameters": run.parameters,
                 "seconds": round(time.perf_counter() - start, 1)}
            )
        if book:
            assemble_book(partial, book_src=book_src)
            build_book(partial / "book", log=log)
        (partial / "run.json").write_text(json.dumps(record, indent=2, default=str) + "\n", encoding="utf-8")
    except BaseException as exc:
        failed = out.with_name(out.name + ".failed")
        if failed.exists():
            shutil.rmtree(failed)
        partial.rename(failed)
        log(f"[kincal] run failed; partial outputs kept in {failed}")
        if isinstance(exc, PipelineError):
            raise PipelineError(str(exc).replace(str(partial), str(failed))) from exc
        raise
    if out.exists():
        shutil.rmtree(out)
    partial.rename(out)
    latest = out.parent / "latest"
    if latest.is_symlink() or not latest.exists():
        if latest.is_symlink():
            latest.unlink()
        os.symlink(out.name, latest)
    log(f"[kincal] run complete: {out}" + (f"; book: {out / 'book' / '_build' / 'html' / 'index.html'}" if book else ""))
    return out
