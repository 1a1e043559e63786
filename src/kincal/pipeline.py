"""The main job: execute the chapter notebooks with papermill, then build the book.

A *run* is one folder holding everything one execution produced::

    RUN/
      index.html                 what a person opens: parameters, command line, links
      notebooks/<name>.ipynb     executed notebooks (what the book renders)
      results/<name>/            tables, figures and metrics each notebook wrote
      book/                      the book sources assembled for this run
      book/_build/html/          the rendered book
      run.json                   what ran, with which parameters, how long, from where

Which notebooks run: every ``notebooks/*.ipynb`` once with its defaults, plus
the extra runs listed in ``notebooks/runs.toml`` (the same notebook again with
other parameters, e.g. a heavy-tailed noise model)::

    [[run]]
    notebook = "04_rs10n_experiments.ipynb"
    name = "04_rs10n_experiments_student_t"
    title = "The experiments under Student-t noise"
    parameters = { noise = "student-t:0.01:3" }

Every notebook that declares an ``output_dir`` parameter gets
``RUN/results/<name>`` (a user cannot set it: ``--out`` chooses the run folder).
A notebook names a validator in its metadata (``"kincal": {"validator":
"module:function"}``); it is called with the final parameters before anything
executes, so a bad value fails at once.  Parameters whose name ends in
``_dir``, ``_path`` or ``_file`` are paths: relative values are taken from the
folder the command runs in, like ``--out``.

The book's table of contents is ``book/_toc.yml`` (hand-kept: the chapters and
pages) plus, generated when the book is assembled, one page per extra run of
``runs.toml``, placed under its base notebook's chapter with the run's ``title``.

A run that executes only some notebooks (``kincal run-notebook NAME --book``,
``kincal reproduce --only NAME``) still builds a complete book: the other
chapters are copied from the last complete run (the ``latest`` beside the new
run, else ``runs/latest``) when that run executed the same notebook source with
the same parameters, and executed again otherwise; ``run.json`` and
``index.html`` say which.  ``runs/latest`` (a symbolic link) is moved only to a
run that is complete: every planned notebook and a built book.  Runs written
outside ``runs/`` move a ``latest`` link only where one already exists.

Several notebooks can execute at once (``jobs``, :mod:`kincal.notebook_jobs`), the longest
first: by their times in the last complete run, else by the ``"expected_seconds"`` hint in
their ``"kincal"`` metadata (the long chapters have one).

A run never overwrites another, and no run writes into the repository's
sources or its own inputs (:mod:`kincal.io.output`): it is built in a hidden
``.RUN.partial.*`` folder and renamed to ``RUN`` only when everything succeeded;
an existing ``RUN`` is replaced only with ``force``.  A failed run is left as
``RUN.failed`` for inspection.
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import html
import importlib
import json
import logging
import os
import re
import shlex
import shutil
import subprocess
import sys
import tempfile
import time
import tomllib
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

from kincal import __version__
from kincal.io.files import atomic_symlink, atomic_write
from kincal.io.json import read_toml, to_jsonable
from kincal.io.output import (MARKER, OutputError, check_failed_folder, check_output_folder, check_work_folder,
                              staged_folder)
from kincal.errors import InputError
from kincal.notebook_jobs import check_jobs, default_jobs, execute_all

logger = logging.getLogger(__name__)

#: The repository root (``src/kincal/pipeline.py`` -> root).
REPO_ROOT = Path(__file__).resolve().parents[2]

#: Where runs go by default; its ``latest`` link points at the newest complete run.
RUNS_ROOT = REPO_ROOT / "runs"

#: Parameter names ending so are paths, resolved against the current folder.
PATH_SUFFIXES = ("_dir", "_path", "_file")

#: Parameters the pipeline sets itself; a user may not.
RESERVED_PARAMETERS = ("output_dir",)

class PipelineError(RuntimeError):
    """A notebook run or the book build cannot proceed; the message says why."""


class PipelineInputError(PipelineError, InputError):
    """Bad input to the pipeline (a parameter, ``runs.toml``, the output folder): exit 2."""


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
    title : str, optional
        Page title of an extra run (``runs.toml``); None for a chapter's own run.
    extra : bool
        Declared in ``runs.toml`` (a page under its base notebook's chapter).
    """

    notebook: Path
    name: str
    parameters: dict = field(default_factory=dict)
    title: str | None = None
    extra: bool = False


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
    try:
        return getattr(importlib.import_module(module), function)
    except (ImportError, AttributeError) as exc:
        raise PipelineError(f"{path.name}: validator {target!r} in its metadata cannot be loaded: {exc}") from None


def _literal(text: str):
    """Evaluate a default from a parameters cell (a Python literal) or return it unchanged."""
    import ast

    try:
        return ast.literal_eval(text)
    except (ValueError, SyntaxError, TypeError):
        return text


def is_path_parameter(name: str) -> bool:
    """A parameter holding a path (its name ends in ``_dir``, ``_path`` or ``_file``)."""
    return name.endswith(PATH_SUFFIXES) and name not in RESERVED_PARAMETERS


def is_written_parameter(name: str) -> bool:
    """A path parameter the notebook writes into (``cache_dir``, ``*_cache_dir``, ``out_*``/``output_*`` paths)."""
    return is_path_parameter(name) and (name == "cache_dir" or name.endswith("_cache_dir")
                                        or name.startswith(("out_", "output_")))


def check_written_parameters(checked, inputs=()) -> None:
    """Apply the output policy (:func:`kincal.io.output.check_work_folder`) to every written path parameter.

    A ``cache_dir`` in the sources, the current folder or a folder kincal did not make is refused
    (:class:`~kincal.io.output.OutputError`) before anything runs, as ``--out`` is.
    """
    for run, values in checked:
        for name, value in values.items():
            if is_written_parameter(name) and isinstance(value, str) and value:
                others = [path for path in inputs if path != value]
                check_work_folder(value, inputs=others, label=f"{run.notebook.name}: parameter {name}")


def resolve_path_parameters(parameters: dict, base: Path | None = None) -> dict:
    """Make the relative string values of path parameters absolute, from ``base`` (default: cwd)."""
    base = Path(base or Path.cwd())
    out = {}
    for name, value in parameters.items():
        if is_path_parameter(name) and isinstance(value, str) and value and not Path(value).is_absolute():
            value = str((base / value).absolute())
        out[name] = value
    return out


def check_run(run: NotebookRun) -> dict:
    """Validate a run's parameters before anything executes; return the merged values.

    Raises
    ------
    PipelineInputError
        If the notebook does not exist, a parameter is not declared in its
        ``parameters`` cell or is set by the pipeline (``output_dir``), a value's
        type differs from the default's (an ``int`` parameter takes only integers),
        or the notebook's validator rejects the values.
    """
    if not run.notebook.exists():
        raise PipelineInputError(f"notebook {str(run.notebook)!r} does not exist")
    reserved = sorted(set(run.parameters) & set(RESERVED_PARAMETERS))
    if reserved:
        raise PipelineInputError(
            f"{run.notebook.name}: parameter {', '.join(reserved)} is set by kincal (RUN/results/{run.name}); "
            "choose the run folder with --out instead")
    declared = notebook_parameters(run.notebook)
    unknown = sorted(set(run.parameters) - set(declared))
    if unknown:
        raise PipelineInputError(
            f"{run.notebook.name}: unknown parameter(s) {', '.join(unknown)}; "
            f"declared: {', '.join(sorted(declared)) or 'none'}"
        )
    merged = {name: _literal(value) if isinstance(value, str) else value for name, value in declared.items()}
    for name, value in run.parameters.items():
        default = merged.get(name)
        if default is not None and not _compatible(default, value):
            raise PipelineInputError(
                f"{run.notebook.name}: parameter {name!r} expects {_type_name(default)} "
                f"(default {default!r}), got {value!r}"
            )
        merged[name] = value
    validator = _notebook_validator(run.notebook)
    if validator is not None:
        try:
            validator(**{k: v for k, v in merged.items() if k not in RESERVED_PARAMETERS})
        except (ValueError, TypeError, KeyError, OverflowError) as exc:
            message = exc.args[0] if isinstance(exc, KeyError) and exc.args else exc
            raise PipelineInputError(f"{run.notebook.name}: invalid parameters: {message}") from None
    return merged


def _type_name(default) -> str:
    if isinstance(default, bool):
        return "bool"
    if isinstance(default, int):
        return "int (a whole number)"
    if isinstance(default, float):
        return "float"
    return type(default).__name__


def _compatible(default, value) -> bool:
    if isinstance(default, bool) or isinstance(value, bool):
        return isinstance(default, bool) and isinstance(value, bool)
    if isinstance(default, int):
        return isinstance(value, int)
    if isinstance(default, float):
        return isinstance(value, (int, float))
    if isinstance(default, (list, tuple)):
        return isinstance(value, (list, tuple))
    return isinstance(value, type(default))


def planned_runs(notebooks_dir: Path | None = None) -> list[NotebookRun]:
    """Every notebook once with its defaults, then the extra runs of ``runs.toml``.

    Raises
    ------
    PipelineInputError
        ``runs.toml`` is not valid TOML, an entry lacks ``notebook`` or ``name``, names
        a missing notebook, has an unknown key or a non-table ``parameters``, or run
        names repeat.
    """
    notebooks_dir = Path(notebooks_dir or REPO_ROOT / "notebooks").absolute()
    runs = [NotebookRun(p, p.stem) for p in sorted(notebooks_dir.glob("*.ipynb"))]
    extra = notebooks_dir / "runs.toml"
    if extra.exists():
        try:
            table = read_toml(extra, "runs file")
        except (tomllib.TOMLDecodeError, InputError) as exc:
            raise PipelineInputError(f"{extra}: not valid TOML: {exc}") from None
        entries = table.get("run", [])
        if not isinstance(entries, list):
            raise PipelineInputError(f"{extra}: 'run' must be an array of tables ([[run]])")
        for i, entry in enumerate(entries, start=1):
            where = f"{extra}: run {i}"
            if not isinstance(entry, dict) or "notebook" not in entry or "name" not in entry:
                raise PipelineInputError(f"{where} needs 'notebook' and 'name'")
            unknown = sorted(set(entry) - {"notebook", "name", "title", "parameters"})
            if unknown:
                raise PipelineInputError(f"{where}: unknown key(s) {', '.join(unknown)} "
                                         "(allowed: notebook, name, title, parameters)")
            name, parameters = entry["name"], entry.get("parameters", {})
            if not isinstance(name, str) or not name or "/" in name or name.startswith("."):
                raise PipelineInputError(f"{where}: name must be a plain file name, got {name!r}")
            if not isinstance(parameters, dict):
                raise PipelineInputError(f"{where}: parameters must be a table, got {parameters!r}")
            if not isinstance(entry.get("title", ""), str):
                raise PipelineInputError(f"{where}: title must be a string")
            notebook = notebooks_dir / str(entry["notebook"])
            if not notebook.is_file():
                raise PipelineInputError(f"{where}: notebook {entry['notebook']!r} does not exist in {notebooks_dir}")
            runs.append(NotebookRun(notebook, name, dict(parameters), title=entry.get("title"), extra=True))
    names = [r.name for r in runs]
    duplicates = sorted({n for n in names if names.count(n) > 1})
    if duplicates:
        raise PipelineInputError(f"run names must be unique, repeated: {', '.join(duplicates)}")
    return runs


def default_run_dir(root: Path | None = None) -> Path:
    """A fresh folder name under ``runs/``: ``runs/run-YYYYmmdd-HHMMSS``."""
    root = Path(root or RUNS_ROOT)
    stamp = _dt.datetime.now(_dt.timezone.utc).strftime("%Y%m%d-%H%M%S")
    candidate = root / f"run-{stamp}"
    k = 1
    while candidate.exists() or candidate.with_name(candidate.name + ".partial").exists():
        k += 1
        candidate = root / f"run-{stamp}-{k}"
    return candidate


@contextmanager
def _silenced_stderr(silence: bool):
    """Send this process's stderr (fd 2, which the kernel inherits) to /dev/null while active."""
    if not silence:
        yield
        return
    sys.stderr.flush()
    saved = os.dup(2)
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, 2)
    try:
        yield
    finally:
        os.dup2(saved, 2)
        os.close(saved)
        os.close(devnull)


def kernel_config(folder) -> "traitlets.config.Config":  # noqa: F821 - traitlets is imported inside
    """The notebook kernels' transport: local sockets (IPC) in ``folder``, not TCP on the loopback.

    A kernel on TCP is reachable by any local user, and ipykernel says so on every start
    ("Kernel is running over TCP without encryption"); IPC sockets are files of this user's
    (``folder`` is made by :func:`tempfile.mkdtemp`, mode 0700), so nothing is exposed and nothing
    is printed.  Passed to papermill's client (nbclient), which gives it to the kernel manager.
    """
    from traitlets.config import Config

    return Config({"KernelManager": {"transport": "ipc", "ip": str(Path(folder) / "kernel")}})


def execute_notebook(run: NotebookRun, parameters: dict, run_dir: Path, *, log=None,
                     progress: bool = False, quiet: bool = False) -> Path:
    """Execute one notebook with papermill into ``run_dir/notebooks/<name>.ipynb``.

    ``progress`` shows papermill's progress bar (one step per cell, tqdm) on stderr when
    stderr is a terminal; ``quiet`` silences the kernel's own messages too (a failing
    cell is still reported, by the exception).  ``log`` takes the progress messages
    (default: this module's logger, INFO).
    """
    import papermill  # heavy (nbclient, jupyter_client): only when a notebook runs

    log = log or logger.info

    run_dir = Path(run_dir).absolute()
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
    sockets = tempfile.mkdtemp(prefix="kincal-kernel-")
    try:
        with _silenced_stderr(quiet):
            papermill.execute_notebook(
                str(run.notebook),
                str(out_notebook),
                parameters={k: v for k, v in values.items() if k in run.parameters or k == "output_dir"},
                kernel_name="python3",
                cwd=str(run.notebook.parent),
                # tqdm's disable=None: no bar when stderr is not a terminal (logs, CI)
                progress_bar={"disable": None, "desc": run.name} if progress else False,
                log_output=False,
                config=kernel_config(sockets),
            )
    except Exception as exc:  # papermill wraps the cell error
        raise PipelineError(f"notebook {run.notebook.name} (run {run.name}) failed: {exc}") from exc
    finally:
        shutil.rmtree(sockets, ignore_errors=True)
        if previous is None:
            os.environ.pop("PYTHONPATH", None)
        else:
            os.environ["PYTHONPATH"] = previous
    log(f"[kincal]   done in {time.perf_counter() - start:.1f} s")
    return out_notebook


def tag_for_book(notebook_path: Path, *, title: str | None = None) -> None:
    """Tidy an executed notebook for reading: one collapsed box of set-up code, under the title.

    The first cell of every chapter is its ``parameters`` cell (papermill needs it first), and
    imports follow; in the book they would stand above the chapter title as so many boxes.  They
    become one cell, collapsed (``hide-cell``), placed after the first markdown cell (the title and
    its introduction): the parameters with the values this run used (papermill's
    ``injected-parameters`` cell overrides the defaults; path parameters keep their defaults, the run
    folder being an artefact of the run), then the imports.  With ``title`` (an extra run of
    ``runs.toml``), the first heading of the first markdown cell becomes ``# title``, and the
    memoir's items regenerated on the page are captioned as the companion's own, each saying which
    memoir item it is the counterpart of (:func:`_as_counterparts`): each memoir number appears once
    in the book, on its base page.
    """
    notebook = json.loads(notebook_path.read_text(encoding="utf-8"))
    cells = notebook.get("cells", [])
    first_markdown = next((i for i, c in enumerate(cells) if c.get("cell_type") == "markdown"), None)
    if first_markdown:
        setup, rest = cells[:first_markdown], cells[first_markdown:]
        injected = {}
        for cell in setup:
            if "injected-parameters" in cell.get("metadata", {}).get("tags", []):
                injected.update(_assignments(_source(cell)))
        parts, outputs = [], []
        for cell in setup:
            tags = cell.get("metadata", {}).get("tags", [])
            if "injected-parameters" in tags:
                continue
            text = _source(cell)
            if "parameters" in tags:
                text = _with_values(text, {k: v for k, v in injected.items()
                                           if not (is_path_parameter(k) or k in RESERVED_PARAMETERS)})
            parts.append(text.rstrip("\n"))
            outputs.extend(cell.get("outputs", []))
        merged = {"cell_type": "code", "execution_count": None, "id": setup[0].get("id", "setup"),
                  "metadata": {"tags": ["hide-cell"]}, "outputs": outputs,
                  "source": "\n\n".join(parts)}
        cells[:] = [rest[0], merged, *rest[1:]]
    if title:
        for cell in cells:
            if cell.get("cell_type") == "markdown":
                _retitle(cell, title)
                break
        for cell in cells:
            if cell.get("cell_type") == "markdown":
                cell["source"] = _as_counterparts(_source(cell))
    notebook_path.write_text(json.dumps(notebook, indent=1, ensure_ascii=False) + "\n", encoding="utf-8")


def _source(cell: dict) -> str:
    source = cell.get("source", "")
    return "".join(source) if isinstance(source, list) else source


def _assignments(code: str) -> dict:
    """``{name: source of its value}`` of the top-level assignments of ``code``."""
    import ast

    out = {}
    for node in ast.parse(code).body:
        if isinstance(node, ast.Assign) and len(node.targets) == 1 and isinstance(node.targets[0], ast.Name):
            out[node.targets[0].id] = ast.get_source_segment(code, node.value)
    return out


def _with_values(code: str, values: dict) -> str:
    """The parameters cell ``code`` with the value of each name in ``values`` replaced (comments kept)."""
    import ast

    lines = code.split("\n")
    for node in ast.parse(code).body:
        if (isinstance(node, ast.Assign) and len(node.targets) == 1 and isinstance(node.targets[0], ast.Name)
                and node.targets[0].id in values and node.lineno == node.end_lineno):
            line = lines[node.lineno - 1]
            start, end = node.value.col_offset, node.value.end_col_offset
            lines[node.lineno - 1] = line[:start] + values[node.targets[0].id] + line[end:]
    return "\n".join(lines)


#: A regenerated memoir item in a page's Markdown: its ``:figclass:`` line and the caption after it.
_MEMOIR_ITEM = re.compile(r":figclass: memoir-(figure|table)-(\d+)\n(\s*\n)")


def _as_counterparts(markdown: str) -> str:
    """Captions of the memoir's regenerated items as the companion's own (an extra run's page).

    ``:figclass: memoir-figure-23`` becomes ``companion-figure`` (numbered "Figure C.n") and
    ``memoir-table-3`` ``companion-table`` ("Table C.n"); each caption then starts by naming the
    memoir item it is the counterpart of.
    """
    def counterpart(match):
        kind, number, blank = match.group(1), match.group(2), match.group(3)
        return (f":figclass: companion-{kind}\n{blank}The counterpart of the memoir's {kind.capitalize()} {number} "
                "on this page's run. ")

    return _MEMOIR_ITEM.sub(counterpart, markdown)


def _retitle(cell: dict, title: str) -> None:
    lines = _source(cell).split("\n")
    for i, line in enumerate(lines):
        if line.startswith("# "):
            lines[i] = f"# {title}"
            break
    else:
        lines.insert(0, f"# {title}\n")
    cell["source"] = "\n".join(lines)


def _toc_entries(node):
    """Yield ``(list, index, entry)`` for every entry with a ``file`` in a Jupyter Book toc."""
    if isinstance(node, dict):
        for key in ("parts", "chapters", "sections"):
            children = node.get(key)
            if isinstance(children, list):
                for i, child in enumerate(children):
                    if isinstance(child, dict) and "file" in child:
                        yield children, i, child
                    yield from _toc_entries(child)


def generated_toc(toc: dict, runs: list[NotebookRun]) -> dict:
    """The hand-kept ``_toc.yml`` with a page for every extra run, under its base notebook.

    An extra run's page goes right after its base notebook's entry when that entry is a
    section, or becomes a section of it when the base notebook is a chapter; its title is
    the run's ``title`` (else its name).  An entry already listing the extra run is replaced.

    Raises
    ------
    PipelineInputError
        An extra run whose base notebook is not in the table of contents.
    """
    import copy

    toc = copy.deepcopy(toc)
    extras = [r for r in runs if r.extra]
    names = {f"notebooks/{r.name}" for r in extras}
    for children, _, entry in reversed(list(_toc_entries(toc))):
        if entry["file"] in names:
            children.remove(entry)
    for run in extras:
        base = f"notebooks/{run.notebook.stem}"
        found = [(children, i, entry) for children, i, entry in _toc_entries(toc) if entry["file"] == base]
        if not found:
            raise PipelineInputError(f"runs.toml: run {run.name!r} is based on {run.notebook.name}, "
                                     f"which book/_toc.yml does not list (add 'file: {base}')")
        children, i, entry = found[0]
        page = {"file": f"notebooks/{run.name}", "title": run.title or run.name}
        in_chapters = any(children is node.get("chapters") for node in _toc_nodes(toc))
        if in_chapters:
            entry.setdefault("sections", []).append(page)
        else:
            position = i + 1
            while position < len(children) and children[position]["file"] in names:
                position += 1
            children.insert(position, page)
    return toc


def _toc_nodes(node):
    if isinstance(node, dict):
        yield node
        for key in ("parts", "chapters", "sections"):
            for child in node.get(key) or []:
                yield from _toc_nodes(child)


def assemble_book(run_dir: Path, *, book_src: Path | None = None, runs: list[NotebookRun] | None = None) -> Path:
    """Copy the book sources into the run and put the executed notebooks beside them.

    The copies in the book get :func:`tag_for_book`; ``RUN/notebooks`` keeps papermill's output.
    With ``runs``, the table of contents gets a page per extra run (:func:`generated_toc`) and
    every executed notebook must be listed in it.
    """
    import yaml

    book_src = Path(book_src or REPO_ROOT / "book")
    target = run_dir / "book"
    shutil.copytree(book_src, target, ignore=shutil.ignore_patterns("_build", "generated"))
    for folder in ("notebooks", "results"):
        if (run_dir / folder).exists():
            shutil.copytree(run_dir / folder, target / folder, dirs_exist_ok=True)
    _write_substitutions(target / "_config.yml")
    titles = {r.name: r.title for r in runs or [] if r.extra}
    for notebook in sorted((target / "notebooks").glob("*.ipynb")):
        tag_for_book(notebook, title=titles.get(notebook.stem))
    if runs is not None and (target / "_toc.yml").exists():
        toc = generated_toc(yaml.safe_load((target / "_toc.yml").read_text(encoding="utf-8")), runs)
        listed = {entry["file"] for _, _, entry in _toc_entries(toc)}
        missing = sorted(f"notebooks/{p.stem}" for p in (target / "notebooks").glob("*.ipynb")
                         if f"notebooks/{p.stem}" not in listed)
        if missing:
            raise PipelineInputError(f"book/_toc.yml does not list {', '.join(missing)}: add each new "
                                     "notebook as a chapter or section (extra runs of runs.toml are added "
                                     "automatically)")
        header = ("# Generated by kincal.pipeline from book/_toc.yml (hand-kept chapters and pages)\n"
                  "# and notebooks/runs.toml (one page per extra run). Edit those, not this file.\n")
        (target / "_toc.yml").write_text(header + yaml.safe_dump(toc, sort_keys=False, allow_unicode=True),
                                         encoding="utf-8")
    return target


def _write_substitutions(config: Path) -> None:
    """Put the numbers the Markdown pages state (:func:`kincal.plotting.glue.book_substitutions`) in the book's config."""
    import yaml

    from kincal.plotting.glue import book_substitutions

    if not config.exists():
        return
    data = yaml.safe_load(config.read_text(encoding="utf-8")) or {}
    data.setdefault("parse", {}).setdefault("myst_substitutions", {}).update(book_substitutions())
    config.write_text("# Generated by kincal.pipeline from book/_config.yml, with the computed substitutions.\n"
                      + yaml.safe_dump(data, sort_keys=False, allow_unicode=True), encoding="utf-8")


def build_book(book_dir: Path, *, log=None) -> Path:
    """Build the book with Jupyter Book 1 (warnings are errors); return the HTML folder.

    ``log`` takes the progress messages (default: this module's logger, INFO).
    """
    log = log or logger.info
    log("[kincal] building the book ...")
    # Jupyter Book 1 has no ``python -m jupyter_book``; call its CLI in this interpreter.
    command = [sys.executable, "-c", "from jupyter_book.cli.main import main; main()",
               "build", str(book_dir), "--warningiserror", "--keep-going"]
    proc = subprocess.run(command, capture_output=True, text=True)
    (book_dir / "build.log").write_text(proc.stdout + proc.stderr, encoding="utf-8")
    if proc.returncode != 0:
        tail = "\n".join((proc.stdout + proc.stderr).splitlines()[-40:])
        raise PipelineError(f"the book build failed (log: {book_dir / 'build.log'}):\n{tail}")
    html_dir = book_dir / "_build" / "html"
    log("[kincal]   book built")
    return html_dir


#: The whole book as one PDF, in the run folder (linked from its index.html and the book's front page).
BOOK_PDF = "book.pdf"
#: How Chromium prints the book: headless, offline (every host unresolvable, no proxy reachable),
#: and given virtual time for MathJax to typeset every equation before the page is printed.
PRINT_FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--no-first-run", "--disable-extensions",
               "--disable-background-networking", "--disable-component-update", "--disable-sync",
               "--host-resolver-rules=MAP * ~NOTFOUND, EXCLUDE localhost", "--proxy-server=http://127.0.0.1:9",
               "--no-pdf-header-footer", "--run-all-compositor-stages-before-draw", "--virtual-time-budget=180000"]


def find_chromium() -> str | None:
    """Debian's ``chromium`` (or another Chromium-based browser on PATH), or None."""
    for name in ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable"):
        found = shutil.which(name)
        if found:
            return found
    return None


#: A page of the book in Jupyter Book's single-page HTML: MyST's top section of each document, its
#: title an ``<h1>`` (the root page), ``<h2>`` (a chapter) or ``<h3>`` (a section of a chapter).
_PAGE = re.compile(r'<section class="tex2jax_ignore mathjax_ignore" id="([^"]+)">(\s*)<h([123])>(.*?)<a class="headerlink"', re.S)


def printable_contents(page_html: str) -> tuple[str, list[str]]:
    """The single-page book with a table of contents after its first page; and the page titles.

    Each page of the book (chapter or section) gets the class ``kincal-page`` (the print style
    sheet, ``book/_static/kincal.css``, starts each one on a new sheet), and a contents list
    links them all, in book order, sections indented under their chapter.
    """
    pages = [(m.group(1), int(m.group(3)), re.sub(r"<[^>]+>", "", m.group(4)).strip()) for m in _PAGE.finditer(page_html)]
    marked = _PAGE.sub(lambda m: f'<section class="tex2jax_ignore mathjax_ignore kincal-page" id="{m.group(1)}">'
                                 f'{m.group(2)}<h{m.group(3)}>{m.group(4)}<a class="headerlink"', page_html)
    if len(pages) < 2:
        return marked, [title for _, _, title in pages]
    items = "".join(f'<li class="kincal-pdf-level-{level}"><a href="#{html.escape(anchor)}">{html.escape(title)}</a></li>'
                    for anchor, level, title in pages[1:])
    contents = f'<nav class="kincal-pdf-contents"><h2>Contents</h2><ul>{items}</ul></nav>'
    second = marked.index(f'id="{pages[1][0]}"')
    second = marked.rindex("<section", 0, second)
    return marked[:second] + contents + marked[second:], [title for _, _, title in pages]


def _followed(page: Path) -> Path:
    """``page``, or the page its ``<meta http-equiv="Refresh">`` sends to (Jupyter Book's index.html)."""
    if not page.exists():
        return page
    moved = re.search(r'http-equiv="Refresh" content="0; url=([^"]+)"', page.read_text(encoding="utf-8"), re.I)
    return page.parent / html.unescape(moved.group(1)) if moved else page


def build_pdf(book_dir: Path, run_dir: Path, *, log=None) -> Path | None:
    """Print the whole book as one PDF, ``RUN/book.pdf``: Jupyter Book's single-page HTML in headless Chromium.

    The single-page build uses the same sources and extensions as the HTML book (the memoir's
    numbers, local MathJax); :func:`printable_contents` adds a table of contents; Chromium prints it
    offline once MathJax has typeset it, each chapter on a new page.  Without Chromium the PDF is
    skipped with a message, except in CI (``CI`` set), where it is an error.

    Returns
    -------
    pathlib.Path or None
        The PDF, or None when skipped.
    """
    log = log or logger.info
    chromium = find_chromium()
    if chromium is None:
        message = "chromium not found: the book's PDF needs it (apt-get install chromium)"
        if os.environ.get("CI"):
            raise PipelineError(message)
        log(f"[kincal]   {message}; the PDF is skipped")
        return None
    log("[kincal] printing the book as one PDF ...")
    command = [sys.executable, "-c", "from jupyter_book.cli.main import main; main()",
               "build", str(book_dir), "--builder", "singlehtml", "--keep-going"]
    proc = subprocess.run(command, capture_output=True, text=True, check=False)
    with (book_dir / "build.log").open("a", encoding="utf-8") as handle:
        handle.write("\n# single-page build for the PDF\n" + proc.stdout + proc.stderr)
    page = _followed(book_dir / "_build" / "singlehtml" / "index.html")
    if proc.returncode != 0 or not page.exists():
        tail = "\n".join((proc.stdout + proc.stderr).splitlines()[-20:])
        raise PipelineError(f"the single-page book for the PDF failed (log: {book_dir / 'build.log'}):\n{tail}")
    text, chapters = printable_contents(page.read_text(encoding="utf-8"))
    page.write_text(text, encoding="utf-8")
    target = Path(run_dir) / BOOK_PDF
    part = target.with_name(f".{target.name}.part")
    with tempfile.TemporaryDirectory(prefix="kincal-chromium-") as profile:
        proc = subprocess.run([chromium, *PRINT_FLAGS, f"--user-data-dir={profile}", f"--print-to-pdf={part}",
                               page.resolve().as_uri()], capture_output=True, text=True, timeout=900, check=False)
    if not part.exists() or part.stat().st_size == 0:
        part.unlink(missing_ok=True)
        raise PipelineError(f"chromium did not print the book ({chromium}, exit {proc.returncode}): "
                            + "\n".join(proc.stderr.splitlines()[-10:]))
    os.replace(part, target)
    log(f"[kincal]   {BOOK_PDF}: {len(chapters)} chapters and pages, {target.stat().st_size // 1024} KiB")
    return target


def file_sha256(path: Path) -> str:
    """SHA-256 of a file's bytes (hex)."""
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def is_complete_run(run_dir: Path) -> bool:
    """A finished run that holds every planned notebook and a built book (its ``run.json`` says so)."""
    try:
        record = json.loads((Path(run_dir) / "run.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return False
    return (isinstance(record, dict) and record.get("complete") is True
            and (Path(run_dir) / "book" / "_build" / "html" / "index.html").is_file())


def last_complete_run(*folders: Path) -> Path | None:
    """The run ``latest`` points to in the first of ``folders`` where it is a complete run."""
    for folder in folders:
        latest = Path(folder) / "latest"
        if latest.is_symlink() or latest.is_dir():
            target = latest.resolve()
            if is_complete_run(target):
                return target
    return None


def _reusable(previous: Path | None, run: NotebookRun, parameters: dict) -> dict | None:
    """The record of ``run`` in the complete run ``previous`` if it can be copied as is."""
    if previous is None:
        return None
    record = json.loads((previous / "run.json").read_text(encoding="utf-8"))
    for entry in record.get("runs", []):
        if entry.get("name") != run.name:
            continue
        same_source = entry.get("notebook_sha256") == file_sha256(run.notebook)
        same_values = entry.get("values") == _jsonable(parameters)
        executed = (previous / "notebooks" / f"{run.name}.ipynb").is_file()
        return entry if same_source and same_values and executed else None
    return None


def _recorded_seconds(run_dir: Path | None) -> dict:
    """``{run name: seconds}`` of the notebooks a complete run executed (empty without one)."""
    if run_dir is None:
        return {}
    record = json.loads((Path(run_dir) / "run.json").read_text(encoding="utf-8"))
    return {entry["name"]: float(entry["seconds"]) for entry in record.get("runs", [])
            if isinstance(entry, dict) and isinstance(entry.get("seconds"), (int, float)) and "name" in entry}


def expected_seconds(run: NotebookRun, recorded: dict) -> float | None:
    """How long ``run`` should take [s]: its time in the last complete run, else its notebook's hint.

    The hint is ``"expected_seconds"`` in the notebook's ``"kincal"`` metadata (the long chapters
    declare one, so that a fresh checkout, without an earlier run, also starts them first).
    """
    if run.name in recorded:
        return recorded[run.name]
    meta = json.loads(run.notebook.read_text(encoding="utf-8")).get("metadata", {}).get("kincal", {})
    hint = meta.get("expected_seconds")
    return float(hint) if isinstance(hint, (int, float)) and not isinstance(hint, bool) else None


def longest_first(items: list, seconds: dict) -> list:
    """``(run, parameters)`` items, the longest by ``seconds`` (``{run name: s}``) first.

    Runs without an expected time follow, in their planned order.  The order changes only when
    each notebook starts, never what it computes.
    """
    known = sorted((item for item in items if item[0].name in seconds), key=lambda item: -seconds[item[0].name])
    return known + [item for item in items if item[0].name not in seconds]


def _failure_message(errors: list, executed: int) -> str:
    if len(errors) == 1:
        return errors[0][1]
    names = ", ".join(name for name, _ in errors)
    return f"{len(errors)} of {executed} notebooks failed ({names}):\n\n" + "\n\n".join(text for _, text in errors)


def _jsonable(values: dict) -> dict:
    return to_jsonable({k: v for k, v in values.items() if k not in RESERVED_PARAMETERS}, nonfinite="keep")


def reproduce(
    out: Path | None = None,
    *,
    only: list[str] | None = None,
    extra_parameters: dict | None = None,
    book: bool = True,
    force: bool = False,
    notebooks_dir: Path | None = None,
    book_src: Path | None = None,
    log=None,
    progress: bool = False,
    quiet: bool = False,
    command: list[str] | None = None,
    jobs: int | None = None,
) -> Path:
    """Execute the notebooks and build the book into a new run folder.

    Parameters
    ----------
    out : path, optional
        Run folder, relative to the current folder; a fresh ``runs/run-<timestamp>`` of the
        repository by default.
    only : list of str, optional
        Run names to execute (default: all planned runs).  With ``book``, the other runs
        are copied from the last complete run when it executed the same notebook with the
        same parameters, and executed otherwise, so the book is always complete.
    extra_parameters : dict, optional
        ``{run name: {parameter: value}}`` overriding planned parameters.
    book : bool
        Build the book after the notebooks.
    force : bool
        Replace an existing ``out`` (only after the new run succeeded).
    notebooks_dir, book_src : path, optional
        Where the notebooks and the book sources are (default: the repository's).
    log : callable, optional
        Takes the progress messages (default: this module's logger, INFO; silent
        unless the application shows ``kincal`` log messages, as the CLI does).
    progress : bool
        Papermill's per-cell progress bar on stderr (only when stderr is a terminal).
    quiet : bool
        Silence the kernels' messages on stderr as well.
    command : list of str, optional
        The command line to record (default: ``sys.argv``).
    jobs : int, optional
        Notebooks executed at once, each in its own worker process
        (:mod:`kincal.notebook_jobs`; default :func:`~kincal.notebook_jobs.default_jobs`,
        ``min(2, cores)``); the longest start first (:func:`expected_seconds`: the last
        complete run's times, else the notebooks' hints).
        The outputs do not depend on it.  A failing notebook does not stop the others:
        all are executed, then every failure is reported, by chapter.

    Returns
    -------
    pathlib.Path
        The finished run folder (absolute).

    Raises
    ------
    PipelineInputError
        Bad parameters, ``runs.toml`` or output folder (nothing is written).
    PipelineError
        A notebook or the book build failed (the partial run is kept as ``RUN.failed``,
        with the other notebooks' outputs and a ``run.json`` naming the failures).
    """
    log = log or logger.info
    try:
        jobs = default_jobs() if jobs is None else check_jobs(jobs)
    except ValueError as exc:
        raise PipelineInputError(str(exc)) from None
    out = Path(out).absolute() if out else default_run_dir()
    notebooks_dir = Path(notebooks_dir or REPO_ROOT / "notebooks").absolute()
    book_src = Path(book_src or REPO_ROOT / "book").absolute()
    planned = planned_runs(notebooks_dir)
    if only:
        unknown = sorted(set(only) - {r.name for r in planned})
        if unknown:
            raise PipelineInputError(f"unknown run(s) {', '.join(unknown)}; planned: "
                                     f"{', '.join(r.name for r in planned)}")
    extra_parameters = extra_parameters or {}
    planned = [NotebookRun(r.notebook, r.name, {**r.parameters, **extra_parameters.get(r.name, {})},
                           title=r.title, extra=r.extra) for r in planned]
    selected = [r for r in planned if not only or r.name in only]
    chosen = planned if book else selected
    checked = [(run, check_run(run)) for run in chosen]  # every check before any execution
    inputs = [notebooks_dir, book_src] + [value for run, values in checked for name, value in values.items()
                                          if is_path_parameter(name) and isinstance(value, str) and value]
    failed = out.with_name(out.name + ".failed")
    try:
        check_output_folder(out, force=force, inputs=inputs)
        check_failed_folder(failed)
        check_written_parameters(checked, inputs)
    except OutputError as exc:
        message = str(exc).replace(" (use --force to replace it)", "; choose another --out or pass --force")
        raise PipelineInputError(message) from None
    previous = last_complete_run(out.parent, RUNS_ROOT) if book and only else None
    record = {
        "kincal": __version__,
        "command": shlex.join(command if command is not None else ["kincal", *sys.argv[1:]]),
        "cwd": str(Path.cwd()),
        "started": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "runs": [],
    }
    record["jobs"] = jobs
    try:
        with staged_folder(out, force=force, inputs=inputs, keep_failed=failed) as partial:
            to_execute = []
            for run, parameters in checked:
                entry = {"name": run.name, "notebook": run.notebook.name, "title": run.title,
                         "parameters": _jsonable(run.parameters), "values": _jsonable(parameters),
                         "notebook_sha256": file_sha256(run.notebook)}
                reused = _reusable(previous, run, parameters) if run not in selected else None
                if reused is not None:
                    log(f"[kincal] {run.name}: copied from {previous} (same notebook and parameters)")
                    (partial / "notebooks").mkdir(exist_ok=True)
                    shutil.copy2(previous / "notebooks" / f"{run.name}.ipynb", partial / "notebooks")
                    if (previous / "results" / run.name).is_dir():
                        shutil.copytree(previous / "results" / run.name, partial / "results" / run.name)
                    entry.update(executed=False, copied_from=str(previous), seconds=reused.get("seconds"))
                else:
                    to_execute.append((run, parameters))
                record["runs"].append(entry)
            recorded = _recorded_seconds(last_complete_run(out.parent, RUNS_ROOT))
            expected = {run.name: seconds for run, _ in to_execute
                        if (seconds := expected_seconds(run, recorded)) is not None}
            notebooks_start = time.perf_counter()
            outcomes = execute_all(longest_first(to_execute, expected), partial, execute=execute_notebook,
                                   failure=PipelineError, jobs=jobs, log=log, progress=progress, quiet=quiet)
            # Wall time of the notebook phase (with jobs > 1 less than the sum of the notebooks' seconds).
            record["notebooks_wall_s"] = round(time.perf_counter() - notebooks_start, 1)
            for entry in record["runs"]:
                if entry["name"] in outcomes:
                    outcome = outcomes[entry["name"]]
                    entry.update(executed=True, seconds=outcome.seconds)
                    if outcome.error is not None:
                        entry["error"] = outcome.error
            errors = [(entry["name"], entry["error"]) for entry in record["runs"] if "error" in entry]  # planned order
            if errors:
                record.update(book=False, complete=False,
                              finished=_dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"))
                atomic_write(partial / "run.json", json.dumps(record, indent=2, default=str) + "\n")
                write_index(partial, record, name=out.name)
                raise PipelineError(_failure_message(errors, len(outcomes)))
            if book:
                assemble_book(partial, book_src=book_src, runs=planned)
                build_book(partial / "book", log=log)
                record["pdf"] = BOOK_PDF if build_pdf(partial / "book", partial, log=log) else None
            record["book"] = book
            record["complete"] = book and len(record["runs"]) == len(planned)
            record["finished"] = _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")
            atomic_write(partial / "run.json", json.dumps(record, indent=2, default=str) + "\n")
            write_index(partial, record, name=out.name)
    except OutputError as exc:  # the output folder appeared while running
        raise PipelineInputError(str(exc)) from None
    except PipelineError as exc:
        log(f"[kincal] run failed; partial outputs kept in {failed}")
        raise type(exc)(f"{exc} (partial outputs kept in {failed})") from exc
    if record["complete"]:
        _point_latest(out)
    log(f"[kincal] run complete: {out}; open {out / 'index.html'}"
        + (f"; book: {out / 'book' / '_build' / 'html' / 'index.html'}" if book else ""))
    return out


def _point_latest(run_dir: Path) -> None:
    """Point ``latest`` beside ``run_dir`` at it.

    Only in the default runs folder (:data:`RUNS_ROOT`) or in a folder that already has a
    ``latest`` link: a run written elsewhere leaves no link behind; a real file or folder
    named ``latest`` is never replaced.
    """
    latest = run_dir.parent / "latest"
    if not latest.is_symlink() and (latest.exists() or run_dir.parent.resolve() != Path(RUNS_ROOT).resolve()):
        return
    atomic_symlink(run_dir.name, latest)  # one rename: latest always points at a complete run


_TABLES = (".csv", ".json", ".md", ".txt", ".toml")
_FIGURES = (".png", ".svg", ".pdf")


#: A folder of a run's results holding more files than this is linked once (e.g. the study's cache).
BULKY_FOLDER_FILES = 20


def _bulky_folders(results: Path, files: list[Path]) -> dict[Path, int]:
    """``{folder: number of files}`` of the top-level folders of ``results`` with more than :data:`BULKY_FOLDER_FILES`."""
    counts: dict[Path, int] = {}
    for path in files:
        relative = path.relative_to(results)
        if len(relative.parts) > 1:
            counts[results / relative.parts[0]] = counts.get(results / relative.parts[0], 0) + 1
    return {folder: n for folder, n in counts.items() if n > BULKY_FOLDER_FILES}


def write_index(run_dir: Path, record: dict, *, name: str | None = None) -> Path:
    """Write ``RUN/index.html``: the run's command line, parameters and links to its outputs.

    Links are relative, so the page works wherever the run folder is moved.  A results folder of
    many files (the study's cache) is one link with its file count.
    """
    run_dir = Path(run_dir)
    esc = html.escape
    name = name or run_dir.name
    parts = [
        "<!DOCTYPE html>", '<html lang="en"><head><meta charset="utf-8">',
        f"<title>kincal run {esc(name)}</title>",
        "<style>body{font-family:sans-serif;max-width:60em;margin:2em auto;padding:0 1em;line-height:1.4}"
        "code,pre{background:#f4f4f4}pre{padding:.5em;overflow-x:auto}table{border-collapse:collapse}"
        "td,th{border:1px solid #ccc;padding:.2em .5em;text-align:left;vertical-align:top}"
        "img{max-width:18em;border:1px solid #ddd;margin:.3em}</style></head><body>",
        f"<h1>kincal run {esc(name)}</h1>",
        f"<p>kincal {esc(str(record.get('kincal')))}, started {esc(str(record.get('started')))}, "
        f"finished {esc(str(record.get('finished')))}.</p>",
        "<h2>Command line</h2>",
        f"<pre>cd {esc(shlex.quote(str(record.get('cwd', ''))))}\n{esc(str(record.get('command', '')))}</pre>",
    ]
    book_index = run_dir / "book" / "_build" / "html" / "index.html"
    if record.get("book"):
        parts.append('<p><a href="book/_build/html/index.html">Open the book of this run</a>'
                     + ("" if record.get("complete") else " (incomplete)") + "</p>")
    elif not book_index.exists():
        parts.append("<p>No book was built for this run (re-run with <code>--book</code>).</p>")
    if record.get("pdf"):
        parts.append(f'<p>The whole book as one PDF: <a href="{esc(record["pdf"])}">{esc(record["pdf"])}</a>.</p>')
    parts.append('<p>Everything recorded: <a href="run.json">run.json</a>.</p>')
    parts.append("<h2>Notebooks</h2><table><tr><th>run</th><th>notebook</th><th>set here</th>"
                 "<th>how</th><th>seconds</th></tr>")
    for entry in record.get("runs", []):
        how = "executed" if entry.get("executed") else f"copied from {esc(str(entry.get('copied_from')))}"
        parts.append(
            f"<tr><td><a href=\"#{esc(entry['name'])}\">{esc(entry['name'])}</a></td>"
            f"<td><a href=\"notebooks/{esc(entry['name'])}.ipynb\">{esc(entry['notebook'])}</a></td>"
            f"<td><code>{esc(json.dumps(entry.get('parameters', {})))}</code></td><td>{how}</td>"
            f"<td>{esc(str(entry.get('seconds')))}</td></tr>")
    parts.append("</table>")
    for entry in record.get("runs", []):
        run_name = entry["name"]
        parts.append(f"<h2 id=\"{esc(run_name)}\">{esc(entry.get('title') or run_name)}</h2>")
        parts.append("<table><tr><th>parameter</th><th>value</th></tr>" + "".join(
            f"<tr><td>{esc(k)}</td><td><code>{esc(json.dumps(v))}</code></td></tr>"
            for k, v in entry.get("values", {}).items()) + "</table>")
        results = run_dir / "results" / run_name
        files = sorted(p for p in results.rglob("*") if p.is_file() and p.name != MARKER) if results.is_dir() else []
        bulky = _bulky_folders(results, files)
        files = [p for p in files if not any(folder in p.parents for folder in bulky)]
        tables = [p for p in files if p.suffix.lower() in _TABLES]
        figures = [p for p in files if p.suffix.lower() in _FIGURES]
        others = [p for p in files if p not in tables and p not in figures]
        for label, group in (("Tables and data", tables), ("Other files", others)):
            if group:
                parts.append(f"<p>{label}: " + ", ".join(
                    f"<a href=\"{esc(p.relative_to(run_dir).as_posix())}\">{esc(p.relative_to(results).as_posix())}</a>"
                    for p in group) + "</p>")
        if figures:
            parts.append("<p>Figures:</p><p>" + "".join(
                f"<a href=\"{esc(p.relative_to(run_dir).as_posix())}\">"
                + (f"<img src=\"{esc(p.relative_to(run_dir).as_posix())}\" alt=\"{esc(p.name)}\">"
                   if p.suffix.lower() in (".png", ".svg") else esc(p.name)) + "</a>"
                for p in figures) + "</p>")
        if bulky:
            parts.append("<p>Folders: " + ", ".join(
                f"<a href=\"{esc(folder.relative_to(run_dir).as_posix())}/\">{esc(folder.relative_to(results).as_posix())}/</a>"
                f" ({count} files)" for folder, count in bulky.items()) + "</p>")
        if not files and not bulky:
            parts.append("<p>No result files.</p>")
    parts.append("</body></html>")
    path = run_dir / "index.html"
    path.write_text("\n".join(parts) + "\n", encoding="utf-8")
    return path
