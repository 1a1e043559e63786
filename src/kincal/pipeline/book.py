"""The book of a run: the sources assembled with the executed notebooks, built, and printed as one PDF.

The table of contents is ``book/_toc.yml`` (hand-kept: the chapters and pages) plus one page per
extra run of ``runs.toml``, placed under its base notebook's chapter with the run's ``title``
(:func:`generated_toc`).  The PDF is Jupyter Book's single-page HTML printed by headless
Chromium, offline, once MathJax has typeset it (:func:`build_pdf`).
"""

from __future__ import annotations

import ast
import copy
import html
import json
import logging
import os
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import yaml

from kincal.io.files import atomic_write
from kincal.pipeline.parameters import RESERVED_PARAMETERS, is_path_parameter
from kincal.pipeline.plan import REPO_ROOT, NotebookRun, PipelineError, PipelineInputError
from kincal.plotting.glue import book_substitutions

logger = logging.getLogger(__name__)

#: The whole book as one PDF, in the run folder (linked from its index.html and the book's front page).
BOOK_PDF = "book.pdf"

#: How Chromium prints the book: headless, offline (every host unresolvable, no proxy reachable),
#: and given virtual time for MathJax to typeset every equation before the page is printed.
PRINT_FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--no-first-run", "--disable-extensions",
               "--disable-background-networking", "--disable-component-update", "--disable-sync",
               "--host-resolver-rules=MAP * ~NOTFOUND, EXCLUDE localhost", "--proxy-server=http://127.0.0.1:9",
               "--no-pdf-header-footer", "--run-all-compositor-stages-before-draw", "--virtual-time-budget=180000"]

#: A regenerated memoir item in a page's Markdown: its ``:figclass:`` line and the caption after it.
_MEMOIR_ITEM = re.compile(r":figclass: memoir-(figure|table)-(\d+)\n(\s*\n)")

#: A page of the book in Jupyter Book's single-page HTML: MyST's top section of each document, its
#: title an ``<h1>`` (the root page), ``<h2>`` (a chapter) or ``<h3>`` (a section of a chapter).
_PAGE = re.compile(r'<section class="tex2jax_ignore mathjax_ignore" id="([^"]+)">(\s*)<h([123])>(.*?)'
                   r'<a class="headerlink"', re.S)


def tag_for_book(notebook_path: Path, *, title: str | None = None) -> None:
    """Tidy an executed notebook for reading: one collapsed box of set-up code, under the title.

    The cells before the first markdown cell (the ``parameters`` cell papermill needs first, with
    the values this run used except paths, then the imports) become one ``hide-cell`` cell after
    it.  With ``title`` (an extra run), the first heading becomes ``# title`` and the memoir's items
    regenerated on the page are captioned as counterparts: each memoir number appears once in the
    book, on its base page.
    """
    notebook = json.loads(notebook_path.read_text(encoding="utf-8"))
    cells = notebook.get("cells", [])
    first_markdown = next((i for i, c in enumerate(cells) if c.get("cell_type") == "markdown"), None)
    if first_markdown:
        setup, rest = cells[:first_markdown], cells[first_markdown:]
        injected = {}
        for cell in setup:
            if "injected-parameters" in _tags(cell):
                injected.update(_assignments(_source(cell)))
        shown = {k: v for k, v in injected.items() if not (is_path_parameter(k) or k in RESERVED_PARAMETERS)}
        kept = [cell for cell in setup if "injected-parameters" not in _tags(cell)]
        parts = [(_with_values(_source(c), shown) if "parameters" in _tags(c) else _source(c)).rstrip("\n")
                 for c in kept]
        merged = {"cell_type": "code", "execution_count": None, "id": setup[0].get("id", "setup"),
                  "metadata": {"tags": ["hide-cell"]}, "outputs": [o for c in kept for o in c.get("outputs", [])],
                  "source": "\n\n".join(parts)}
        cells[:] = [rest[0], merged, *rest[1:]]
    markdown = [cell for cell in cells if cell.get("cell_type") == "markdown"]
    if title and markdown:
        _retitle(markdown[0], title)
        for cell in markdown:
            cell["source"] = _MEMOIR_ITEM.sub(_counterpart, _source(cell))
    notebook_path.write_text(json.dumps(notebook, indent=1, ensure_ascii=False) + "\n", encoding="utf-8")


def _tags(cell: dict) -> list:
    return cell.get("metadata", {}).get("tags", [])


def _source(cell: dict) -> str:
    source = cell.get("source", "")
    return "".join(source) if isinstance(source, list) else source


def _single_assignments(code: str):
    for node in ast.parse(code).body:
        if isinstance(node, ast.Assign) and len(node.targets) == 1 and isinstance(node.targets[0], ast.Name):
            yield node.targets[0].id, node


def _assignments(code: str) -> dict:
    """``{name: source of its value}`` of the top-level assignments of ``code``."""
    return {name: ast.get_source_segment(code, node.value) for name, node in _single_assignments(code)}


def _with_values(code: str, values: dict) -> str:
    """The parameters cell ``code`` with the value of each name in ``values`` replaced (comments kept)."""
    lines = code.split("\n")
    for name, node in _single_assignments(code):
        if name in values and node.lineno == node.end_lineno:
            line, start, end = lines[node.lineno - 1], node.value.col_offset, node.value.end_col_offset
            lines[node.lineno - 1] = line[:start] + values[name] + line[end:]
    return "\n".join(lines)


def _counterpart(match) -> str:
    """``:figclass: memoir-figure-23`` -> ``companion-figure`` ("Figure C.n"), the caption naming the memoir's."""
    kind, number, blank = match.groups()
    return f":figclass: companion-{kind}\n{blank}The counterpart of the memoir's {kind.capitalize()} {number} on this page's run. "


def _retitle(cell: dict, title: str) -> None:
    lines = _source(cell).split("\n")
    heading = next((i for i, line in enumerate(lines) if line.startswith("# ")), None)
    if heading is None:
        lines.insert(0, f"# {title}\n")
    else:
        lines[heading] = f"# {title}"
    cell["source"] = "\n".join(lines)


def _toc_entries(node):
    """Yield ``(key, list, index, entry)`` for every entry with a ``file`` in a Jupyter Book toc (``key``: chapters...)."""
    if isinstance(node, dict):
        for key in ("parts", "chapters", "sections"):
            children = node.get(key)
            if isinstance(children, list):
                for i, child in enumerate(children):
                    if isinstance(child, dict) and "file" in child:
                        yield key, children, i, child
                    yield from _toc_entries(child)


def generated_toc(toc: dict, runs: list[NotebookRun]) -> dict:
    """The hand-kept ``_toc.yml`` with a page for every extra run, under its base notebook.

    An extra run's page goes right after its base notebook's entry when that entry is a section,
    or becomes a section of it when the base is a chapter; its title is the run's ``title`` (else
    its name).  An entry already listing the extra run is replaced.

    Raises
    ------
    PipelineInputError
        An extra run whose base notebook is not in the table of contents.
    """
    toc = copy.deepcopy(toc)
    extras = [r for r in runs if r.extra]
    names = {f"notebooks/{r.name}" for r in extras}
    for _, children, _, entry in reversed(list(_toc_entries(toc))):
        if entry["file"] in names:
            children.remove(entry)
    for run in extras:
        base = f"notebooks/{run.notebook.stem}"
        found = [(key, children, i) for key, children, i, entry in _toc_entries(toc) if entry["file"] == base]
        if not found:
            raise PipelineInputError(f"runs.toml: run {run.name!r} is based on {run.notebook.name}, "
                                     f"which book/_toc.yml does not list (add 'file: {base}')")
        key, children, i = found[0]
        page = {"file": f"notebooks/{run.name}", "title": run.title or run.name}
        if key == "chapters":
            children[i].setdefault("sections", []).append(page)
        else:
            position = i + 1
            while position < len(children) and children[position]["file"] in names:
                position += 1
            children.insert(position, page)
    return toc


def assemble_book(run_dir: Path, *, book_src: Path | None = None, runs: list[NotebookRun] | None = None) -> Path:
    """Copy the book sources into ``run_dir/book`` with the executed notebooks (tidied by :func:`tag_for_book`).

    With ``runs``, the table of contents gets a page per extra run (:func:`generated_toc`) and
    every executed notebook must be listed in it.
    """
    target = run_dir / "book"
    shutil.copytree(Path(book_src or REPO_ROOT / "book"), target, ignore=shutil.ignore_patterns("_build", "generated"))
    for folder in ("notebooks", "results"):
        if (run_dir / folder).exists():
            shutil.copytree(run_dir / folder, target / folder, dirs_exist_ok=True)
    config = target / "_config.yml"
    if config.exists():  # the numbers the Markdown pages state, computed
        data = yaml.safe_load(config.read_text(encoding="utf-8")) or {}
        data.setdefault("parse", {}).setdefault("myst_substitutions", {}).update(book_substitutions())
        _write_generated(config, "book/_config.yml, with the computed substitutions", data)
    titles = {r.name: r.title for r in runs or [] if r.extra}
    notebooks = sorted((target / "notebooks").glob("*.ipynb"))
    for notebook in notebooks:
        tag_for_book(notebook, title=titles.get(notebook.stem))
    if runs is not None and (target / "_toc.yml").exists():
        toc = generated_toc(yaml.safe_load((target / "_toc.yml").read_text(encoding="utf-8")), runs)
        listed = {entry["file"] for *_, entry in _toc_entries(toc)}
        missing = sorted(f"notebooks/{p.stem}" for p in notebooks if f"notebooks/{p.stem}" not in listed)
        if missing:
            raise PipelineInputError(f"book/_toc.yml does not list {', '.join(missing)}: add each new notebook as a "
                                     "chapter or section (extra runs of runs.toml are added automatically)")
        _write_generated(target / "_toc.yml", "book/_toc.yml (hand-kept chapters and pages)\n# and "
                         "notebooks/runs.toml (one page per extra run). Edit those, not this file", toc)
    return target


def _write_generated(path: Path, source: str, data: dict) -> None:
    path.write_text(f"# Generated by kincal.pipeline from {source}.\n"
                    + yaml.safe_dump(data, sort_keys=False, allow_unicode=True), encoding="utf-8")


def _jupyter_book(book_dir: Path, *options: str) -> subprocess.CompletedProcess:
    """``jupyter-book build BOOK_DIR OPTIONS`` in this interpreter (Jupyter Book 1 has no ``python -m``)."""
    return subprocess.run([sys.executable, "-c", "from jupyter_book.cli.main import main; main()", "build",
                           str(book_dir), *options], capture_output=True, text=True, check=False)


def build_book(book_dir: Path) -> Path:
    """Build the book with Jupyter Book 1 (warnings are errors); return the HTML folder."""
    logger.info("building the book ...")
    proc = _jupyter_book(book_dir, "--warningiserror", "--keep-going")
    (book_dir / "build.log").write_text(proc.stdout + proc.stderr, encoding="utf-8")
    if proc.returncode != 0:
        tail = "\n".join((proc.stdout + proc.stderr).splitlines()[-40:])
        raise PipelineError(f"the book build failed (log: {book_dir / 'build.log'}):\n{tail}")
    logger.info("  book built")
    return book_dir / "_build" / "html"


def find_chromium() -> str | None:
    """Debian's ``chromium`` (or another Chromium-based browser on PATH), or None."""
    found = (shutil.which(name) for name in ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable"))
    return next((path for path in found if path), None)


def printable_contents(page_html: str) -> tuple[str, list[str]]:
    """The single-page book with a table of contents after its first page; and the page titles.

    Each page (chapter or section) gets the class ``kincal-page`` (``book/_static/kincal.css``
    starts each on a new sheet); the contents list links them all, sections under their chapter.
    """
    pages = [(m.group(1), int(m.group(3)), re.sub(r"<[^>]+>", "", m.group(4)).strip()) for m in _PAGE.finditer(page_html)]
    titles = [title for _, _, title in pages]
    marked = _PAGE.sub(lambda m: f'<section class="tex2jax_ignore mathjax_ignore kincal-page" id="{m.group(1)}">'
                                 f'{m.group(2)}<h{m.group(3)}>{m.group(4)}<a class="headerlink"', page_html)
    if len(pages) < 2:
        return marked, titles
    items = "".join(f'<li class="kincal-pdf-level-{level}"><a href="#{html.escape(anchor)}">{html.escape(title)}</a></li>'
                    for anchor, level, title in pages[1:])
    second = marked.rindex("<section", 0, marked.index(f'id="{pages[1][0]}"'))
    return (marked[:second] + f'<nav class="kincal-pdf-contents"><h2>Contents</h2><ul>{items}</ul></nav>'
            + marked[second:], titles)


def _followed(page: Path) -> Path:
    """``page``, or the page its ``<meta http-equiv="Refresh">`` sends to (Jupyter Book's index.html)."""
    if not page.exists():
        return page
    moved = re.search(r'http-equiv="Refresh" content="0; url=([^"]+)"', page.read_text(encoding="utf-8"), re.I)
    return page.parent / html.unescape(moved.group(1)) if moved else page


def build_pdf(book_dir: Path, run_dir: Path) -> Path | None:
    """Print the whole book as one PDF, ``RUN/book.pdf``; None when skipped.

    Without Chromium the PDF is skipped with a message, except in CI (``CI`` set), where it is
    an error.
    """
    chromium = find_chromium()
    if chromium is None:
        message = "chromium not found: the book's PDF needs it (apt-get install chromium)"
        if os.environ.get("CI"):
            raise PipelineError(message)
        logger.info("  %s; the PDF is skipped", message)
        return None
    logger.info("printing the book as one PDF ...")
    proc = _jupyter_book(book_dir, "--builder", "singlehtml", "--keep-going")
    with (book_dir / "build.log").open("a", encoding="utf-8") as handle:
        handle.write("\n# single-page build for the PDF\n" + proc.stdout + proc.stderr)
    page = _followed(book_dir / "_build" / "singlehtml" / "index.html")
    if proc.returncode != 0 or not page.exists():
        tail = "\n".join((proc.stdout + proc.stderr).splitlines()[-20:])
        raise PipelineError(f"the single-page book for the PDF failed (log: {book_dir / 'build.log'}):\n{tail}")
    text, pages = printable_contents(page.read_text(encoding="utf-8"))
    page.write_text(text, encoding="utf-8")
    target = Path(run_dir) / BOOK_PDF
    with tempfile.TemporaryDirectory(prefix="kincal-chromium-") as profile:
        printed = Path(profile) / BOOK_PDF
        proc = subprocess.run([chromium, *PRINT_FLAGS, f"--user-data-dir={profile}", f"--print-to-pdf={printed}",
                               page.resolve().as_uri()], capture_output=True, text=True, timeout=900, check=False)
        if not printed.exists() or printed.stat().st_size == 0:
            raise PipelineError(f"chromium did not print the book ({chromium}, exit {proc.returncode}): "
                                + "\n".join(proc.stderr.splitlines()[-10:]))
        atomic_write(target, printed.read_bytes())
    logger.info("  %s: %d chapters and pages, %d KiB", BOOK_PDF, len(pages), target.stat().st_size // 1024)
    return target
