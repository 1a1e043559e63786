"""The record of a run: ``run.json`` (what ran, with which values, how long), ``index.html``, earlier runs.

A run that executes only some notebooks copies the others from the last complete run when that
run executed the same notebook source with the same values (:func:`reusable_entry`), and starts
the longest notebooks first, by their times in the last complete run or by the
``"expected_seconds"`` hint in their ``"kincal"`` metadata (:func:`expected_seconds`).
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import html
import json
import shlex
import sys
from collections import Counter
from pathlib import Path

from kincal import __version__
from kincal.io.files import atomic_write
from kincal.io.json import to_jsonable
from kincal.io.output import MARKER
from kincal.pipeline.parameters import RESERVED_PARAMETERS
from kincal.pipeline.plan import NotebookRun, notebook_metadata

#: A folder of a run's results holding more files than this is linked once (e.g. the study's cache).
BULKY_FOLDER_FILES = 20

_TABLES = (".csv", ".json", ".md", ".txt", ".toml")
_FIGURES = (".png", ".svg", ".pdf")

_STYLE = ("<style>body{font-family:sans-serif;max-width:60em;margin:2em auto;padding:0 1em;line-height:1.4}"
          "code,pre{background:#f4f4f4}pre{padding:.5em;overflow-x:auto}table{border-collapse:collapse}"
          "td,th{border:1px solid #ccc;padding:.2em .5em;text-align:left;vertical-align:top}"
          "img{max-width:18em;border:1px solid #ddd;margin:.3em}</style>")


def now() -> str:
    """The UTC time, to the second, ISO 8601."""
    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")


def file_sha256(path: Path) -> str:
    """SHA-256 of a file's bytes (hex)."""
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def jsonable_values(values: dict) -> dict:
    """Parameter values as recorded: JSON types, without the pipeline's own (``output_dir``)."""
    return to_jsonable({k: v for k, v in values.items() if k not in RESERVED_PARAMETERS}, nonfinite="keep")


def new_record(command: list[str] | None, jobs: int) -> dict:
    """The start of ``run.json``: version, command line (default ``sys.argv``), folder, time, jobs."""
    return {"kincal": __version__, "command": shlex.join(command if command is not None else ["kincal", *sys.argv[1:]]),
            "cwd": str(Path.cwd()), "started": now(), "runs": [], "jobs": jobs}


def run_entry(run: NotebookRun, values: dict) -> dict:
    """A run's entry in ``run.json``: names, the parameters set, every value and the notebook's hash."""
    return {"name": run.name, "notebook": run.notebook.name, "title": run.title,
            "parameters": jsonable_values(run.parameters), "values": jsonable_values(values),
            "notebook_sha256": file_sha256(run.notebook)}


def write_record(run_dir: Path, record: dict, *, name: str) -> None:
    """``run.json`` (atomically) and ``index.html`` of the run folder ``run_dir`` (its final name ``name``)."""
    atomic_write(run_dir / "run.json", json.dumps(record, indent=2, default=str) + "\n")
    write_index(run_dir, record, name=name)


def _read_record(run_dir: Path) -> dict:
    return json.loads((Path(run_dir) / "run.json").read_text(encoding="utf-8"))


def is_complete_run(run_dir: Path) -> bool:
    """A finished run that holds every planned notebook and a built book (its ``run.json`` says so)."""
    try:
        record = _read_record(run_dir)
    except (OSError, ValueError):
        return False
    return (isinstance(record, dict) and record.get("complete") is True
            and (Path(run_dir) / "book" / "_build" / "html" / "index.html").is_file())


def last_complete_run(*folders: Path) -> Path | None:
    """The run ``latest`` points to in the first of ``folders`` where it is a complete run."""
    for folder in folders:
        latest = Path(folder) / "latest"
        if (latest.is_symlink() or latest.is_dir()) and is_complete_run(latest.resolve()):
            return latest.resolve()
    return None


def reusable_entry(previous: Path | None, run: NotebookRun, values: dict) -> dict | None:
    """The entry of ``run`` in the complete run ``previous`` if it can be copied as is: same source, same values."""
    if previous is None:
        return None
    entry = next((e for e in _read_record(previous).get("runs", []) if e.get("name") == run.name), None)
    if (entry is not None and entry.get("notebook_sha256") == file_sha256(run.notebook)
            and entry.get("values") == jsonable_values(values)
            and (previous / "notebooks" / f"{run.name}.ipynb").is_file()):
        return entry
    return None


def recorded_seconds(run_dir: Path | None) -> dict:
    """``{run name: seconds}`` of the notebooks a complete run executed (empty without one)."""
    if run_dir is None:
        return {}
    return {entry["name"]: float(entry["seconds"]) for entry in _read_record(run_dir).get("runs", [])
            if isinstance(entry, dict) and isinstance(entry.get("seconds"), (int, float)) and "name" in entry}


def expected_seconds(run: NotebookRun, recorded: dict) -> float | None:
    """How long ``run`` should take [s]: its time in ``recorded``, else its notebook's ``expected_seconds`` hint."""
    if run.name in recorded:
        return recorded[run.name]
    hint = notebook_metadata(run.notebook).get("expected_seconds")
    return float(hint) if isinstance(hint, (int, float)) and not isinstance(hint, bool) else None


def longest_first(items: list, seconds: dict) -> list:
    """``(run, parameters)`` items, the longest by ``seconds`` (``{run name: s}``) first, then the others in order."""
    known = sorted((item for item in items if item[0].name in seconds), key=lambda item: -seconds[item[0].name])
    return known + [item for item in items if item[0].name not in seconds]


def failure_message(errors: list, executed: int) -> str:
    """One message for the ``(name, message)`` failures of a run that executed ``executed`` notebooks."""
    if len(errors) == 1:
        return errors[0][1]
    names = ", ".join(name for name, _ in errors)
    return f"{len(errors)} of {executed} notebooks failed ({names}):\n\n" + "\n\n".join(text for _, text in errors)


def _results_html(run_dir: Path, results: Path) -> list[str]:
    """The links to one run's result files: tables, other files, figures (thumbnails), bulky folders once."""
    esc = html.escape
    files = sorted(p for p in results.rglob("*") if p.is_file() and p.name != MARKER) if results.is_dir() else []
    counts = Counter(results / path.relative_to(results).parts[0] for path in files
                     if len(path.relative_to(results).parts) > 1)
    bulky = {folder: n for folder, n in counts.items() if n > BULKY_FOLDER_FILES}
    files = [p for p in files if not any(folder in p.parents for folder in bulky)]
    if not files and not bulky:
        return ["<p>No result files.</p>"]

    def href(path: Path) -> str:
        return esc(path.relative_to(run_dir).as_posix())

    tables = [p for p in files if p.suffix.lower() in _TABLES]
    figures = [p for p in files if p.suffix.lower() in _FIGURES]
    others = [p for p in files if p not in tables and p not in figures]
    parts = [f"<p>{label}: " + ", ".join(f'<a href="{href(p)}">{esc(p.relative_to(results).as_posix())}</a>'
                                         for p in group) + "</p>"
             for label, group in (("Tables and data", tables), ("Other files", others)) if group]
    if figures:
        parts.append("<p>Figures:</p><p>" + "".join(
            f'<a href="{href(p)}">' + (f'<img src="{href(p)}" alt="{esc(p.name)}">' if p.suffix.lower() in (".png", ".svg")
                                       else esc(p.name)) + "</a>" for p in figures) + "</p>")
    if bulky:
        parts.append("<p>Folders: " + ", ".join(f'<a href="{href(folder)}/">{esc(folder.relative_to(results).as_posix())}/'
                                                f"</a> ({n} files)" for folder, n in bulky.items()) + "</p>")
    return parts


def write_index(run_dir: Path, record: dict, *, name: str | None = None) -> Path:
    """Write ``RUN/index.html``: the run's command line, parameters and links to its outputs.

    Links are relative, so the page works wherever the run folder is moved; a results folder of
    more than :data:`BULKY_FOLDER_FILES` files (the study's cache) is one link with its file count.
    """
    run_dir, esc = Path(run_dir), html.escape
    name = name or run_dir.name
    parts = [
        '<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8">', f"<title>kincal run {esc(name)}</title>",
        _STYLE + "</head><body>", f"<h1>kincal run {esc(name)}</h1>",
        f"<p>kincal {esc(str(record.get('kincal')))}, started {esc(str(record.get('started')))}, "
        f"finished {esc(str(record.get('finished')))}.</p>", "<h2>Command line</h2>",
        f"<pre>cd {esc(shlex.quote(str(record.get('cwd', ''))))}\n{esc(str(record.get('command', '')))}</pre>",
    ]
    if record.get("book"):
        parts.append('<p><a href="book/_build/html/index.html">Open the book of this run</a>'
                     + ("" if record.get("complete") else " (incomplete)") + "</p>")
    elif not (run_dir / "book" / "_build" / "html" / "index.html").exists():
        parts.append("<p>No book was built for this run (re-run with <code>--book</code>).</p>")
    if record.get("pdf"):
        parts.append(f'<p>The whole book as one PDF: <a href="{esc(record["pdf"])}">{esc(record["pdf"])}</a>.</p>')
    parts.append('<p>Everything recorded: <a href="run.json">run.json</a>.</p>')
    parts.append("<h2>Notebooks</h2><table><tr><th>run</th><th>notebook</th><th>set here</th>"
                 "<th>how</th><th>seconds</th></tr>")
    for entry in record.get("runs", []):
        how = "executed" if entry.get("executed") else f"copied from {esc(str(entry.get('copied_from')))}"
        parts.append(f"<tr><td><a href=\"#{esc(entry['name'])}\">{esc(entry['name'])}</a></td>"
                     f"<td><a href=\"notebooks/{esc(entry['name'])}.ipynb\">{esc(entry['notebook'])}</a></td>"
                     f"<td><code>{esc(json.dumps(entry.get('parameters', {})))}</code></td><td>{how}</td>"
                     f"<td>{esc(str(entry.get('seconds')))}</td></tr>")
    parts.append("</table>")
    for entry in record.get("runs", []):
        parts.append(f"<h2 id=\"{esc(entry['name'])}\">{esc(entry.get('title') or entry['name'])}</h2>")
        parts.append("<table><tr><th>parameter</th><th>value</th></tr>" + "".join(
            f"<tr><td>{esc(k)}</td><td><code>{esc(json.dumps(v))}</code></td></tr>"
            for k, v in entry.get("values", {}).items()) + "</table>")
        parts += _results_html(run_dir, run_dir / "results" / entry["name"])
    parts.append("</body></html>")
    path = run_dir / "index.html"
    path.write_text("\n".join(parts) + "\n", encoding="utf-8")
    return path
