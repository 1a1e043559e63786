"""Which runs the main job makes: every ``notebooks/*.ipynb`` once, then the extra runs of ``runs.toml``.

An extra run is the same notebook again with other parameters, on a page of its own::

    [[run]]
    notebook = "04_rs10n_experiments.ipynb"
    name = "04_rs10n_experiments_student_t"
    title = "The experiments under Student-t noise"
    parameters = { noise = "student-t:0.01:3" }
"""

from __future__ import annotations

import json
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from kincal.errors import InputError
from kincal.io.json import read_toml

#: The repository root (``src/kincal/pipeline/plan.py`` -> root).
REPO_ROOT = Path(__file__).resolve().parents[3]

#: The keys of a ``[[run]]`` table.
RUN_KEYS = ("notebook", "name", "title", "parameters")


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


def notebook_metadata(path: Path) -> dict:
    """The ``"kincal"`` table of a notebook's metadata (``validator``, ``expected_seconds``)."""
    return json.loads(Path(path).read_text(encoding="utf-8")).get("metadata", {}).get("kincal", {})


def planned_runs(notebooks_dir: Path | None = None) -> list[NotebookRun]:
    """Every notebook once with its defaults, then the extra runs of ``runs.toml``.

    Raises
    ------
    PipelineInputError
        ``runs.toml`` is not valid TOML, an entry lacks ``notebook`` or ``name``, names a missing
        notebook, has an unknown key or a non-table ``parameters``, or run names repeat.
    """
    notebooks_dir = Path(notebooks_dir or REPO_ROOT / "notebooks").absolute()
    runs = [NotebookRun(p, p.stem) for p in sorted(notebooks_dir.glob("*.ipynb"))]
    extra = notebooks_dir / "runs.toml"
    if extra.exists():
        try:
            entries = read_toml(extra, "runs file").get("run", [])
        except (tomllib.TOMLDecodeError, InputError) as exc:
            raise PipelineInputError(f"{extra}: not valid TOML: {exc}") from None
        if not isinstance(entries, list):
            raise PipelineInputError(f"{extra}: 'run' must be an array of tables ([[run]])")
        runs += [_extra_run(entry, f"{extra}: run {i}", notebooks_dir) for i, entry in enumerate(entries, start=1)]
    names = [r.name for r in runs]
    repeated = sorted({n for n in names if names.count(n) > 1})
    if repeated:
        raise PipelineInputError(f"run names must be unique, repeated: {', '.join(repeated)}")
    return runs


def _extra_run(entry, where: str, notebooks_dir: Path) -> NotebookRun:
    if not isinstance(entry, dict) or "notebook" not in entry or "name" not in entry:
        raise PipelineInputError(f"{where} needs 'notebook' and 'name'")
    unknown = sorted(set(entry) - set(RUN_KEYS))
    if unknown:
        raise PipelineInputError(f"{where}: unknown key(s) {', '.join(unknown)} (allowed: {', '.join(RUN_KEYS)})")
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
    return NotebookRun(notebook, name, dict(parameters), title=entry.get("title"), extra=True)
