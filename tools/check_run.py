"""Check that a run folder holds what the main job must produce, made by this run.

Usage: python tools/check_run.py [--newer-than FILE] RUN_DIR

Every file of REQUIRED exists, is non-empty and (with --newer-than) newer than FILE; run.json says
the run is complete; every extra run of notebooks/runs.toml has a book page with its own title; no
page loads anything from a CDN, shows the path of the checkout it was built in (a reader has no use
for the build machine's folders: an absolute default in an API signature, a printed path) and every
page with math loads the local MathJax; book.pdf holds
every chapter's title and no raw TeX (its text by ``pdftotext``, else the single-page HTML it was
printed from).  Exits 1 with one line per problem.
"""

from __future__ import annotations

import argparse
import html as html_module
import json
import re
import shutil
import subprocess
import sys
from pathlib import Path

#: Files (relative to the run folder) that the main job must produce.
REQUIRED: list[str] = [
    "book/_build/html/index.html",
    "index.html",
    "run.json",
    # The memoir's Table 3 and Figures 23-24, regenerated (notebooks/04_rs10n_experiments), with
    # Gaussian noise and again with Student-t noise (notebooks/runs.toml).
    *[f"results/{run}/{name}" for run in ("04_rs10n_experiments", "04_rs10n_experiments_student_t")
      for name in ("table3.csv", "figure23.png", "figure24.png", "summary.csv", "metrics.json")],
    "book/_build/html/notebooks/04_rs10n_experiments.html",
    "book/_build/html/notebooks/04_rs10n_experiments_student_t.html",
    "book.pdf",
]

#: TeX that MathJax typesets: in the PDF's text it means an equation was printed untypeset.
RAW_TEX = re.compile(r"\$\$|\\begin\{|\\end\{|\\frac\{|\\mathrm\{|\\left[(\[]")

#: The checkout this tool belongs to (the main job builds the book in it).
CHECKOUT = Path(__file__).resolve().parents[1]

REMOTE = re.compile(r"""(src|href)=["'](https?:)?//[^"']*(mathjax|jsdelivr|cdnjs|unpkg|googleapis)""", re.I)


def problems(run: Path, newer_than: float | None, checkout: Path = CHECKOUT) -> list[str]:
    found = []
    for name in REQUIRED:
        path = run / name
        if not path.exists() or path.stat().st_size == 0:
            found.append(f"missing or empty: {path}")
        elif newer_than is not None and path.stat().st_mtime < newer_than:
            found.append(f"not produced by this run (older than the CI start): {path}")
    html = run / "book" / "_build" / "html"
    try:
        record = json.loads((run / "run.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        record = {}
    if record and record.get("complete") is not True:
        found.append(f"run.json does not say the run is complete: {run / 'run.json'}")
    heading = re.compile(r"<h1>([^<]*)")
    for entry in record.get("runs", []):
        if not entry.get("title"):
            continue
        page = html / "notebooks" / f"{entry['name']}.html"
        base = html / "notebooks" / f"{Path(entry['notebook']).stem}.html"
        if not page.exists():
            found.append(f"extra run {entry['name']} has no book page: {page}")
            continue
        own = heading.search(page.read_text(encoding="utf-8", errors="replace"))
        if not own or own.group(1).strip() != entry["title"]:
            found.append(f"page {page} is not titled {entry['title']!r}")
        if base.exists() and own:
            theirs = heading.search(base.read_text(encoding="utf-8", errors="replace"))
            if theirs and theirs.group(1).strip() == own.group(1).strip():
                found.append(f"page {page} has the same title as {base}")
    pages = sorted(html.rglob("*.html")) if html.exists() else []
    for page in pages:
        text = page.read_text(encoding="utf-8", errors="replace")
        if REMOTE.search(text):
            found.append(f"loads a remote script or style: {page}")
        if str(checkout) in text:
            at = text.index(str(checkout))
            end = text.find("<", at)
            shown = html_text(text[text.rfind(">", 0, at) + 1:end if end > 0 else at + 200])
            found.append(f"shows the build machine's checkout path {str(checkout)!r}: {page}: {shown!r}")
        if ("\\(" in text or "\\[" in text or 'class="math' in text) and "_mathjax/tex-chtml.js" not in text:
            found.append(f"has math but does not load the local MathJax: {page}")
    if pages and not (html / "_static" / "_mathjax" / "tex-chtml.js").exists():
        found.append(f"local MathJax missing: {html / '_static' / '_mathjax' / 'tex-chtml.js'}")
    found += pdf_problems(run, html)
    return found


def pdf_problems(run: Path, html: Path) -> list[str]:
    """The PDF has a page for every chapter (its title in the text) and no untypeset equation."""
    pdf = run / "book.pdf"
    if not pdf.exists() or pdf.stat().st_size == 0:
        return []  # reported as a missing required file
    if not pdf.read_bytes()[:5] == b"%PDF-":
        return [f"not a PDF: {pdf}"]
    titles = []
    for page in sorted((html / "notebooks").glob("*.html")) + [html / "index.html"]:
        own = re.search(r'<h1>((?:(?!</?h1).)*?)<a class="headerlink"', page.read_text(encoding="utf-8", errors="replace"), re.S)
        if own:
            titles.append(html_text(own.group(1)))
    pdftotext = shutil.which("pdftotext")
    if pdftotext:
        proc = subprocess.run([pdftotext, "-layout", str(pdf), "-"], capture_output=True, text=True, check=False)
        if proc.returncode != 0:
            return [f"pdftotext cannot read {pdf}: {proc.stderr.strip()}"]
        text, where = proc.stdout, f"the text of {pdf}"
        found = [f"raw TeX in {where} (an equation not typeset): {m.group(0)!r}" for m in RAW_TEX.finditer(text)][:5]
    else:
        single = run / "book" / "_build" / "singlehtml" / "intro.html"  # the root page (index.html redirects)
        if not single.exists():
            return [f"the single-page book the PDF is printed from is missing: {single}"]
        text, where = html_text(single.read_text(encoding="utf-8", errors="replace")), f"{single} (no pdftotext)"
        found = []
    flat = " ".join(text.split())
    found += [f"chapter {title!r} missing from {where}" for title in titles if " ".join(title.split()) not in flat]
    return found


def html_text(fragment: str) -> str:
    """The text of an HTML fragment (tags dropped, entities decoded)."""
    return html_module.unescape(re.sub(r"<[^>]+>", "", fragment)).strip()


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("run", type=Path)
    parser.add_argument("--newer-than", type=Path, help="files must be newer than this file")
    args = parser.parse_args(argv)
    newer = args.newer_than.stat().st_mtime if args.newer_than else None
    found = problems(args.run.resolve(), newer)
    for line in found:
        print(f"check_run: {line}")
    if not found:
        print(f"check_run: {args.run} has everything ({len(REQUIRED)} required files, book offline-clean)")
    return 1 if found else 0


if __name__ == "__main__":
    sys.exit(main())
