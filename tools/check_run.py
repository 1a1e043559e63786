"""Check that a run folder holds what the main job must produce, made by this run.

Usage: python tools/check_run.py [--newer-than FILE] RUN_DIR

Checks: the book's index.html and the run's index page exist; run.json says the
run is complete; every extra run of notebooks/runs.toml has its own book page,
with its own title (not its base notebook's); no page loads anything from a CDN
(MathJax is served locally); every page with math loads the local MathJax;
and every file in REQUIRED exists, is non-empty and (with --newer-than) was
written after FILE — i.e. by this run, not left over from an earlier one.
Exits 1 with one line per problem.
"""

from __future__ import annotations

import argparse
import json
import re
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
]

REMOTE = re.compile(r"""(src|href)=["'](https?:)?//[^"']*(mathjax|jsdelivr|cdnjs|unpkg|googleapis)""", re.I)


def problems(run: Path, newer_than: float | None) -> list[str]:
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
        if ("\\(" in text or "\\[" in text or 'class="math' in text) and "_mathjax/tex-chtml.js" not in text:
            found.append(f"has math but does not load the local MathJax: {page}")
    if pages and not (html / "_static" / "_mathjax" / "tex-chtml.js").exists():
        found.append(f"local MathJax missing: {html / '_static' / '_mathjax' / 'tex-chtml.js'}")
    return found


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
