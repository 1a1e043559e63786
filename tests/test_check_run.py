"""tools/check_run.py's check of the book's PDF: every chapter in its text, no untypeset equation."""

from __future__ import annotations

import importlib.util
import shutil
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import pytest  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
spec = importlib.util.spec_from_file_location("check_run", ROOT / "tools" / "check_run.py")
check_run = importlib.util.module_from_spec(spec)
sys.modules["check_run"] = check_run
spec.loader.exec_module(check_run)

TITLES = ["Geometric modelling", "The experiments under Student-t noise"]


def _run(tmp_path: Path, lines: list[str]) -> Path:
    html = tmp_path / "book" / "_build" / "html"
    (html / "notebooks").mkdir(parents=True)
    (html / "index.html").write_text('<h1>kincal: the memoir, re-run<a class="headerlink" href="#">#</a></h1>')
    for i, title in enumerate(TITLES):
        (html / "notebooks" / f"0{i}.html").write_text(  # a title without a link first, as the theme has
            f'<h1>kincal</h1><nav>Contents</nav><h1>{title}<a class="headerlink" href="#">#</a></h1>')
    fig = plt.figure(figsize=(8, 6))
    for k, line in enumerate(lines):
        fig.text(0.05, 0.9 - 0.1 * k, line, usetex=False)
    fig.savefig(tmp_path / "book.pdf")
    plt.close(fig)
    return tmp_path


@pytest.mark.skipif(shutil.which("pdftotext") is None, reason="pdftotext (poppler-utils) is not installed")
def test_a_pdf_with_every_chapter_and_typeset_equations_passes(tmp_path):
    run = _run(tmp_path, ["kincal: the memoir, re-run", *TITLES, "T = R P (I.1)"])
    assert check_run.pdf_problems(run, run / "book" / "_build" / "html") == []


@pytest.mark.skipif(shutil.which("pdftotext") is None, reason="pdftotext (poppler-utils) is not installed")
def test_a_missing_chapter_and_raw_tex_are_reported(tmp_path):
    run = _run(tmp_path, ["kincal: the memoir, re-run", TITLES[0], r"\begin{split} T = R \end{split}"])
    found = check_run.pdf_problems(run, run / "book" / "_build" / "html")
    assert any("chapter 'The experiments under Student-t noise' missing" in p for p in found)
    assert any("raw TeX" in p and "begin{" in p for p in found)


def test_a_file_that_is_not_a_pdf_is_reported(tmp_path):
    run = _run(tmp_path, TITLES)
    (run / "book.pdf").write_text("<html>not a pdf</html>")
    assert check_run.pdf_problems(run, run / "book" / "_build" / "html") == [f"not a PDF: {run / 'book.pdf'}"]


def test_a_page_that_shows_the_checkout_path_is_reported(tmp_path):
    checkout = tmp_path / "some" / "checkout"
    run = _run(tmp_path, TITLES)
    api = run / "book" / "_build" / "html" / "api.html"
    api.write_text(f"<dt><em class=\"sig-param\">pages=PosixPath('{checkout}/book/exercises')</em></dt>")
    found = [p for p in check_run.problems(run, None, checkout=checkout) if "checkout path" in p]
    assert found == [f"shows the build machine's checkout path {str(checkout)!r}: {api}: "
                     f"\"pages=PosixPath('{checkout}/book/exercises')\""]
    api.write_text("<dt><em class=\"sig-param\">pages=None</em></dt>")
    assert not [p for p in check_run.problems(run, None, checkout=checkout) if "checkout path" in p]
