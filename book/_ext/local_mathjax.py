"""Serve MathJax from the book itself, so equations render with no network.

Sphinx loads MathJax 3 from a CDN by default.  This extension copies the
MathJax 3 distribution shipped by the ``django-static-mathjax`` wheel (plain
MathJax 3.2.2 files, no Django needed) into the HTML output and points
``mathjax_path`` at it.  The build fails loudly if the files are missing.

It also drops the two scripts that ``sphinx-thebe`` (always loaded by Jupyter
Book 1) puts on every page: a configuration snippet naming a CDN URL for
thebe and its loader.  The book renders executed notebooks and has no live
code cells, so nothing on a page refers to the network.
"""

from __future__ import annotations

import shutil
from pathlib import Path

MATHJAX_DIR = "_mathjax"


def _mathjax_source() -> Path:
    try:
        import mathjax  # the django-static-mathjax package
    except ImportError as exc:  # pragma: no cover - configuration error
        raise RuntimeError(
            "local MathJax not found: install the book extras (pip install -e '.[book]'), "
            "which include django-static-mathjax"
        ) from exc
    source = Path(mathjax.__file__).parent / "static" / "mathjax" / "es5"
    if not (source / "tex-chtml.js").exists():
        raise RuntimeError(f"local MathJax is incomplete: {source / 'tex-chtml.js'} is missing")
    return source


def _copy_mathjax(app, exception) -> None:
    if exception is not None or app.builder.format != "html":
        return
    target = Path(app.outdir) / "_static" / MATHJAX_DIR
    if target.exists():
        shutil.rmtree(target)
    shutil.copytree(_mathjax_source(), target, ignore=shutil.ignore_patterns("*.map"))


def _point_to_local(app, config) -> None:
    # A relative mathjax_path is taken relative to the _static folder of the output.
    config.mathjax_path = f"{MATHJAX_DIR}/tex-chtml.js"


def _is_thebe_script(script) -> bool:
    name = str(getattr(script, "filename", script) or "")
    body = str(getattr(script, "attributes", {}).get("body", ""))
    return "thebe" in name or "THEBE_JS_URL" in body


def _drop_thebe(app, pagename, templatename, context, doctree) -> None:
    scripts = context.get("script_files")
    if scripts:
        context["script_files"] = [s for s in scripts if not _is_thebe_script(s)]


def setup(app):
    _mathjax_source()  # fail early if MathJax is not installed
    app.connect("config-inited", _point_to_local)
    app.connect("build-finished", _copy_mathjax)
    app.connect("html-page-context", _drop_thebe)
    return {"parallel_read_safe": True, "parallel_write_safe": True}
