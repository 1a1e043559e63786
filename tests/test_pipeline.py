"""The main job's plumbing (kincal.pipeline): planning, checking and executing notebook runs."""

import contextlib
import importlib
import inspect
import json
import os
import re
import shutil
import subprocess
import textwrap
from pathlib import Path

import pytest

from kincal.pipeline.parameters import RESERVED_PARAMETERS, VALIDATORS, check_run, notebook_parameters
from kincal.pipeline.plan import NotebookRun, PipelineError, planned_runs
from kincal.pipeline.run import reproduce

ROOT = Path(__file__).resolve().parents[1]


def _notebook(cells, validator=None):
    meta = {"kernelspec": {"name": "python3", "display_name": "Python 3", "language": "python"}}
    if validator:
        meta["kincal"] = {"validator": validator}
    return {
        "cells": [
            {"cell_type": "code", "id": f"cell-{i}", "metadata": {"tags": ["parameters"]} if i == 0 else {},
             "source": src, "outputs": [], "execution_count": None}
            for i, src in enumerate(cells)
        ],
        "metadata": meta, "nbformat": 4, "nbformat_minor": 5,
    }


def _write_notebooks(root):
    """``root/notebooks``: a tiny notebook with a validator (``root/checks.py``) and one extra run."""
    folder = root / "notebooks"
    folder.mkdir()
    (root / "checks.py").write_text(textwrap.dedent("""
        def check(seed, count, label):
            if count < 0:
                raise ValueError(f"count must be >= 0, got {count}")
    """))
    cells = [
        'seed = 1\ncount = 3\nlabel = "a"\noutput_dir = "scratch"',
        "import json, pathlib\npathlib.Path(output_dir, 'out.json').write_text(json.dumps([seed, count, label]))",
    ]
    (folder / "01_tiny.ipynb").write_text(json.dumps(_notebook(cells, validator="checks:check")))
    (folder / "runs.toml").write_text('[[run]]\nnotebook = "01_tiny.ipynb"\nname = "01_tiny_big"\nparameters = { count = 30 }\n')
    return folder


@pytest.fixture
def notebooks(tmp_path, monkeypatch):
    monkeypatch.syspath_prepend(str(tmp_path))
    return _write_notebooks(tmp_path)


@pytest.fixture(scope="module")
def default_run(tmp_path_factory):
    """The tiny notebooks run once at their defaults, without a book (two kernels, shared by the tests
    that only read the run): ``(notebooks, run folder, what the run printed to stderr)``.

    The stderr of this process and of the kernels it starts (they inherit file descriptor 2) goes to a
    file while the run lasts, as ``capfd`` would capture it in a test.
    """
    root = tmp_path_factory.mktemp("default_run")
    notebooks = _write_notebooks(root)
    with pytest.MonkeyPatch.context() as patch, open(root / "stderr.txt", "w+") as sink:
        patch.syspath_prepend(str(root))
        saved = os.dup(2)
        os.dup2(sink.fileno(), 2)
        try:
            with contextlib.redirect_stderr(sink):
                out = reproduce(root / "runs" / "first", notebooks_dir=notebooks, book=False)
        finally:
            os.dup2(saved, 2)
            os.close(saved)
        sink.seek(0)
        return notebooks, out, sink.read()


def test_planned_runs_include_extra_runs(notebooks):
    runs = planned_runs(notebooks)
    assert [r.name for r in runs] == ["01_tiny", "01_tiny_big"]
    assert runs[1].parameters == {"count": 30}


def test_check_run_rejects_bad_parameters_before_running(notebooks):
    nb = notebooks / "01_tiny.ipynb"
    assert check_run(NotebookRun(nb, "x", {"seed": 5}))["seed"] == 5
    with pytest.raises(PipelineError, match="unknown parameter.*sed.*declared: count, label, output_dir, seed"):
        check_run(NotebookRun(nb, "x", {"sed": 5}))
    with pytest.raises(PipelineError, match="'count' expects int"):
        check_run(NotebookRun(nb, "x", {"count": "many"}))
    with pytest.raises(PipelineError, match="count must be >= 0, got -1"):
        check_run(NotebookRun(nb, "x", {"count": -1}))
    with pytest.raises(PipelineError, match="does not exist"):
        check_run(NotebookRun(notebooks / "nope.ipynb", "x"))


def test_reproduce_executes_into_a_new_run_folder(default_run):
    notebooks, out, _ = default_run
    assert json.loads((out / "results" / "01_tiny" / "out.json").read_text()) == [1, 3, "a"]
    assert json.loads((out / "results" / "01_tiny_big" / "out.json").read_text()) == [1, 30, "a"]
    executed = json.loads((out / "notebooks" / "01_tiny.ipynb").read_text())
    assert any(c.get("metadata", {}).get("tags") == ["injected-parameters"] for c in executed["cells"])
    record = json.loads((out / "run.json").read_text())
    assert [r["name"] for r in record["runs"]] == ["01_tiny", "01_tiny_big"]
    assert record["complete"] is False  # no book
    assert not (out.parent / "latest").exists()  # latest only points at complete runs
    assert (out / "index.html").is_file()
    with pytest.raises(PipelineError, match="already exists; choose another --out or pass --force"):
        reproduce(out, notebooks_dir=notebooks, book=False)


def test_kernels_run_on_local_sockets_and_say_nothing_about_their_transport(default_run, tmp_path):
    from kincal.pipeline.execution import kernel_config

    config = kernel_config(tmp_path / "sockets")
    assert config.KernelManager.transport == "ipc" and config.KernelManager.ip == str(tmp_path / "sockets" / "kernel")
    err = default_run[2]  # what the run of the two notebooks printed to stderr
    # ipykernel's transport warning, printed once per notebook before.  (Other kernel lines are not this
    # test's business: under xdist a kernel stopped by an earlier test of this file may still print its
    # "KeyboardInterrupt caught in kernel" to the shared stderr while this test runs.)
    assert "without encryption" not in err and "running over TCP" not in err


def test_the_run_index_links_a_folder_of_many_files_once(tmp_path):
    from kincal.pipeline.record import BULKY_FOLDER_FILES, write_index

    results = tmp_path / "results" / "06_study"
    (results / "cache").mkdir(parents=True)
    for i in range(BULKY_FOLDER_FILES + 5):
        (results / "cache" / f"trial-{i}.json").write_text("{}")
    (results / "few").mkdir()
    (results / "few" / "one.csv").write_text("a\n")
    (results / "table.csv").write_text("a\n")
    page = write_index(tmp_path, {"runs": [{"name": "06_study", "notebook": "06.ipynb"}]}).read_text()
    assert "trial-" not in page
    assert '<a href="results/06_study/cache/">cache/</a> (25 files)' in page
    assert "few/one.csv" in page and "table.csv" in page  # small folders and files: one link each


def test_invalid_parameters_leave_no_folder(notebooks, tmp_path):
    out = tmp_path / "runs" / "bad"
    with pytest.raises(PipelineError, match="count must be >= 0"):
        reproduce(out, notebooks_dir=notebooks, only=["01_tiny"], extra_parameters={"01_tiny": {"count": -2}},
                  book=False)
    assert not (tmp_path / "runs").exists()


def test_failing_notebook_keeps_nothing_at_the_target(notebooks, tmp_path):
    (notebooks / "02_broken.ipynb").write_text(json.dumps(_notebook(["x = 1", "raise RuntimeError('boom')"])))
    out = tmp_path / "runs" / "broken"
    with pytest.raises(PipelineError, match="02_broken.*failed"):
        reproduce(out, notebooks_dir=notebooks, book=False)
    assert not out.exists()
    assert (tmp_path / "runs" / "broken.failed" / "notebooks" / "02_broken.ipynb").exists()


def test_tag_for_book_puts_one_hidden_setup_cell_with_the_values_used_under_the_title(tmp_path):
    from kincal.pipeline.book import tag_for_book

    nb = _notebook(['seed = 1  # the seed\nnoise = "gaussian:0.01"\noutput_dir = "scratch"',
                    'seed = 2\noutput_dir = "/tmp/run/results"', "import math"])
    nb["cells"][1]["metadata"]["tags"] = ["injected-parameters"]
    nb["cells"].append({"cell_type": "markdown", "id": "title", "metadata": {}, "source": "# Title"})
    nb["cells"].append({"cell_type": "code", "id": "body", "metadata": {}, "source": "x = 1",
                        "outputs": [], "execution_count": None})
    path = tmp_path / "nb.ipynb"
    path.write_text(json.dumps(nb))
    tag_for_book(path)
    cells = json.loads(path.read_text())["cells"]
    assert [c["cell_type"] for c in cells] == ["markdown", "code", "code"]  # the title first, one box under it
    assert [c["metadata"].get("tags", []) for c in cells] == [[], ["hide-cell"], []]
    setup = cells[1]["source"]
    # the value this run used (injected), the comment kept; the run folder stays the default; then the imports
    assert setup == 'seed = 2  # the seed\nnoise = "gaussian:0.01"\noutput_dir = "scratch"\n\nimport math'


def test_an_extra_runs_page_captions_the_memoirs_items_as_counterparts(tmp_path):
    from kincal.pipeline.book import tag_for_book

    nb = _notebook(["seed = 1"])
    caption = "```{glue:figure} fig23\n:figclass: memoir-figure-23\n\nRegenerated: the deviations.\n```\n"
    table = "```{glue:figure} table3\n:figclass: memoir-table-3\n\nRegenerated, in the memoir's layout.\n```\n"
    nb["cells"] += [{"cell_type": "markdown", "id": "t", "metadata": {}, "source": "# Base title\n\n" + caption},
                    {"cell_type": "markdown", "id": "u", "metadata": {}, "source": table}]
    path = tmp_path / "nb.ipynb"
    path.write_text(json.dumps(nb))
    tag_for_book(path, title="Under Student-t noise")
    text = "".join(c["source"] for c in json.loads(path.read_text())["cells"] if c["cell_type"] == "markdown")
    assert "memoir-figure-23" not in text and "memoir-table-3" not in text
    assert ":figclass: companion-figure\n\nThe counterpart of the memoir's Figure 23 on this page's run." in text
    assert ":figclass: companion-table\n\nThe counterpart of the memoir's Table 3 on this page's run." in text
    assert text.startswith("# Under Student-t noise")


def _fake_build(book_dir):
    """Stand-in for the Jupyter Book build: records the toc it was given."""
    html = book_dir / "_build" / "html"
    html.mkdir(parents=True)
    (html / "index.html").write_text((book_dir / "_toc.yml").read_text())
    return html


@pytest.fixture
def book_src(tmp_path):
    book = tmp_path / "book"
    book.mkdir()
    (book / "_config.yml").write_text("title: tiny\nexecute:\n  execute_notebooks: 'off'\n")
    (book / "intro.md").write_text("# Tiny\n\nA tiny book.\n")
    (book / "_toc.yml").write_text("format: jb-book\nroot: intro\nchapters:\n  - file: notebooks/01_tiny\n")
    return book


def test_relative_out_and_path_parameters_resolve_from_the_current_folder(notebooks, tmp_path, monkeypatch):
    from kincal.pipeline.parameters import resolve_path_parameters

    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    out = reproduce("runs/rel", notebooks_dir=notebooks, only=["01_tiny"], book=False)
    assert out == elsewhere / "runs" / "rel"
    assert json.loads((elsewhere / "runs" / "rel" / "results" / "01_tiny" / "out.json").read_text()) == [1, 3, "a"]
    assert not (notebooks / "runs").exists() and not list(notebooks.glob("*.partial*"))
    assert resolve_path_parameters({"cache_dir": "c", "seed": "s", "x_path": "/abs"}) == {
        "cache_dir": str(elsewhere / "c"), "seed": "s", "x_path": "/abs"}


def test_output_dir_cannot_be_set_by_the_user(notebooks):
    nb = notebooks / "01_tiny.ipynb"
    with pytest.raises(PipelineError, match="output_dir is set by kincal.*--out"):
        check_run(NotebookRun(nb, "x", {"output_dir": "/x"}))


def test_float_for_an_int_parameter_is_refused(notebooks):
    nb = notebooks / "01_tiny.ipynb"
    for value in (3.0, 1e400, True):
        with pytest.raises(PipelineError, match="'count' expects int"):
            check_run(NotebookRun(nb, "x", {"count": value}))


def test_extra_runs_become_pages_under_their_base_notebook(tmp_path):
    from kincal.pipeline.book import generated_toc

    toc = {"format": "jb-book", "root": "intro", "parts": [
        {"caption": "A", "chapters": [
            {"file": "notebooks/01_a"},
            {"file": "page", "sections": [{"file": "notebooks/04_b"}, {"file": "notebooks/04_c"}]}]}]}
    runs = [NotebookRun(tmp_path / "01_a.ipynb", "01_a"), NotebookRun(tmp_path / "04_b.ipynb", "04_b"),
            NotebookRun(tmp_path / "04_b.ipynb", "04_b_t", title="B under t", extra=True),
            NotebookRun(tmp_path / "04_b.ipynb", "04_b_l", extra=True),
            NotebookRun(tmp_path / "01_a.ipynb", "01_a_x", title="A again", extra=True)]
    new = generated_toc(toc, runs)
    chapters = new["parts"][0]["chapters"]
    assert chapters[0] == {"file": "notebooks/01_a", "sections": [{"file": "notebooks/01_a_x", "title": "A again"}]}
    assert chapters[1]["sections"] == [{"file": "notebooks/04_b"}, {"file": "notebooks/04_b_t", "title": "B under t"},
                                       {"file": "notebooks/04_b_l", "title": "04_b_l"}, {"file": "notebooks/04_c"}]
    assert toc["parts"][0]["chapters"][0] == {"file": "notebooks/01_a"}  # the hand-kept toc is not modified
    assert generated_toc(new, runs) == new  # a toc already listing them: replaced, not repeated
    with pytest.raises(PipelineError, match="based on 09_z.ipynb.*does not list"):
        generated_toc(toc, [NotebookRun(tmp_path / "09_z.ipynb", "z", extra=True)])


def test_runs_toml_titles_and_errors(notebooks):
    (notebooks / "runs.toml").write_text('[[run]]\nnotebook = "01_tiny.ipynb"\nname = "big"\ntitle = "Big"\n')
    assert planned_runs(notebooks)[1].title == "Big" and planned_runs(notebooks)[1].extra
    for text, message in (('[[run]]\nnotebook = "nope.ipynb"\nname = "n"\n', "does not exist"),
                          ('[[run]]\nnotebook = "01_tiny.ipynb"\nname = "n"\ncolour = 1\n', "unknown key"),
                          ('[[run]]\nnotebook = "01_tiny.ipynb"\nname = "n"\nparameters = 3\n', "must be a table"),
                          ("[[run]\n", "not valid TOML")):
        (notebooks / "runs.toml").write_text(text)
        with pytest.raises(PipelineError, match=message):
            planned_runs(notebooks)


def test_single_run_with_book_copies_the_other_chapters_from_the_last_complete_run(
        notebooks, book_src, tmp_path, monkeypatch):
    import kincal.pipeline.run as pipeline

    monkeypatch.setattr(pipeline, "build_book", _fake_build)
    monkeypatch.setattr(pipeline, "build_pdf", lambda book_dir, run_dir: None)  # printed in the real build below
    runs = tmp_path / "runs"
    monkeypatch.setattr(pipeline, "RUNS_ROOT", runs)
    quiet = dict(notebooks_dir=notebooks, book_src=book_src)
    full = reproduce(runs / "full", **quiet)
    assert (runs / "latest").resolve() == full
    toc = (full / "book" / "_build" / "html" / "index.html").read_text()
    assert "notebooks/01_tiny_big" in toc  # the extra run got its page
    # A single re-run without a book: results, but latest stays on the complete run.
    alone = reproduce(runs / "alone", only=["01_tiny"], extra_parameters={"01_tiny": {"seed": 7}}, book=False, **quiet)
    assert json.loads((alone / "run.json").read_text())["complete"] is False
    assert (runs / "latest").resolve() == full
    # With the book: the other run is copied (same source and parameters), the book is complete.
    single = reproduce(runs / "single", only=["01_tiny"], extra_parameters={"01_tiny": {"seed": 7}}, **quiet)
    record = json.loads((single / "run.json").read_text())
    how = {r["name"]: (r["executed"], r.get("copied_from")) for r in record["runs"]}
    assert how == {"01_tiny": (True, None), "01_tiny_big": (False, str(full))}
    assert json.loads((single / "results" / "01_tiny" / "out.json").read_text()) == [7, 3, "a"]
    assert json.loads((single / "results" / "01_tiny_big" / "out.json").read_text()) == [1, 30, "a"]
    assert record["complete"] is True and (runs / "latest").resolve() == single
    index = (single / "index.html").read_text()
    assert "results/01_tiny/out.json" in index and "&quot;seed&quot;: 7" in index and "copied from" in index
    # An edited notebook is not copied: it is executed again.
    nb = json.loads((notebooks / "01_tiny.ipynb").read_text())
    nb["cells"][1]["source"] += "\n# edited"
    (notebooks / "01_tiny.ipynb").write_text(json.dumps(nb))
    again = reproduce(runs / "again", only=["01_tiny_big"], **quiet)
    how = {r["name"]: r["executed"] for r in json.loads((again / "run.json").read_text())["runs"]}
    assert how == {"01_tiny": True, "01_tiny_big": True}


def test_output_inside_the_inputs_or_sources_is_refused(notebooks, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    from kincal.pipeline.plan import REPO_ROOT

    for out in (notebooks, notebooks / "runs", REPO_ROOT / "notebooks", REPO_ROOT / "src" / "x", REPO_ROOT):
        with pytest.raises(PipelineError, match="contains|inside"):
            reproduce(out, notebooks_dir=notebooks, force=True, book=False)
    assert sorted(p.name for p in notebooks.iterdir()) == ["01_tiny.ipynb", "runs.toml"]


def test_a_real_book_build_has_the_extra_run_page(notebooks, book_src, tmp_path):
    nb = json.loads((notebooks / "01_tiny.ipynb").read_text())
    nb["cells"].insert(1, {"cell_type": "markdown", "id": "title", "metadata": {}, "source": "# Tiny chapter"})
    (notebooks / "01_tiny.ipynb").write_text(json.dumps(nb))
    (notebooks / "runs.toml").write_text('[[run]]\nnotebook = "01_tiny.ipynb"\nname = "01_tiny_big"\n'
                                         'title = "The big one"\nparameters = { count = 30 }\n')
    out = reproduce(tmp_path / "runs" / "book", notebooks_dir=notebooks, book_src=book_src)
    html = out / "book" / "_build" / "html"
    assert (html / "notebooks" / "01_tiny_big.html").is_file()
    assert "01_tiny_big" in (html / "notebooks" / "01_tiny.html").read_text()  # in the navigation
    assert "<h1>The big one" in (html / "notebooks" / "01_tiny_big.html").read_text()  # its own title
    # The whole book as one PDF beside it, with a table of contents, linked from the run's index.
    from kincal.pipeline.book import find_chromium

    if find_chromium() is None:
        pytest.skip("no chromium: the PDF is skipped (an error in CI)")
    pdf = out / "book.pdf"
    assert pdf.read_bytes().startswith(b"%PDF") and json.loads((out / "run.json").read_text())["pdf"] == "book.pdf"
    assert '<a href="book.pdf">' in (out / "index.html").read_text()
    single = (out / "book" / "_build" / "singlehtml" / "intro.html").read_text()  # index.html sends to the root page
    assert 'class="kincal-pdf-contents"' in single and "The big one" in single and "Tiny chapter" in single
    if shutil.which("pdftotext"):
        text = subprocess.run(["pdftotext", str(pdf), "-"], capture_output=True, text=True, check=True).stdout
        assert "Contents" in text and "The big one" in text and "Tiny chapter" in text


def test_printable_contents_lists_every_page_after_the_first_title():
    from kincal.pipeline.book import printable_contents

    def section(anchor, level, title, body=""):
        return (f'<section class="tex2jax_ignore mathjax_ignore" id="{anchor}">\n<h{level}>{title}'
                f'<a class="headerlink" href="#{anchor}">#</a></h{level}>{body}</section>')

    page = section("tiny", 1, "Tiny", "<p>intro</p>" + section("one", 2, "Chapter <em>1</em>")
                   + section("two", 2, "Two", section("two-a", 3, "Two, a")))
    text, titles = printable_contents(page)
    assert titles == ["Tiny", "Chapter 1", "Two", "Two, a"]
    assert text.index("kincal-pdf-contents") < text.index('id="one"')
    assert ('<li class="kincal-pdf-level-2"><a href="#one">Chapter 1</a></li>'
            '<li class="kincal-pdf-level-2"><a href="#two">Two</a></li>'
            '<li class="kincal-pdf-level-3"><a href="#two-a">Two, a</a></li>') in text
    assert text.count("kincal-page") == 4  # each page starts a new sheet in print


def _outputs(run_dir):
    """What a run computed: its result files and the executed cells' sources and outputs.

    Papermill's injected-parameters cell is left out: it names the run's (staging) folder.
    """
    files = {p.relative_to(run_dir).as_posix(): p.read_bytes()
             for p in sorted((run_dir / "results").rglob("*")) if p.is_file()}
    cells = {p.stem: [(c["source"], c.get("outputs")) for c in json.loads(p.read_text())["cells"]
                      if "injected-parameters" not in c["metadata"].get("tags", [])]
             for p in sorted((run_dir / "notebooks").glob("*.ipynb"))}
    return files, cells


def test_jobs_change_nothing_but_the_timings(notebooks, tmp_path):
    nb = json.loads((notebooks / "01_tiny.ipynb").read_text())
    nb["cells"].append({"cell_type": "code", "id": "shown", "metadata": {}, "execution_count": None,
                        "outputs": [], "source": "print(seed * count, label)\nsorted({label: count}.items())"})
    (notebooks / "01_tiny.ipynb").write_text(json.dumps(nb))
    (notebooks / "02_other.ipynb").write_text(json.dumps(_notebook(
        ['output_dir = "scratch"', "import pathlib\npathlib.Path(output_dir, 'x.txt').write_text('x')\nprint('two')"])))
    one = reproduce(tmp_path / "runs" / "one", notebooks_dir=notebooks, book=False, jobs=1)
    two = reproduce(tmp_path / "runs" / "two", notebooks_dir=notebooks, book=False, jobs=2)
    assert _outputs(one) == _outputs(two)
    assert len(_outputs(two)[0]) == 3 and len(_outputs(two)[1]) == 3
    records = [json.loads((run / "run.json").read_text()) for run in (one, two)]
    assert [r["jobs"] for r in records] == [1, 2]
    for r in records:  # the notebook phase's wall time: positive, at most the notebooks' summed seconds + overhead
        assert 0 < r["notebooks_wall_s"] <= sum(e["seconds"] for e in r["runs"]) + 60
    assert [e["name"] for e in records[1]["runs"]] == ["01_tiny", "02_other", "01_tiny_big"]  # planned order


@pytest.mark.parametrize("jobs", [1, 2])
def test_a_failing_notebook_is_reported_by_name_and_the_others_are_kept(notebooks, tmp_path, jobs):
    (notebooks / "02_broken.ipynb").write_text(json.dumps(_notebook(["x = 1", "raise RuntimeError('boom')"])))
    (notebooks / "03_broken_too.ipynb").write_text(json.dumps(_notebook(["y = 1", "1 / 0"])))
    out = tmp_path / "runs" / "broken"
    with pytest.raises(PipelineError) as caught:
        reproduce(out, notebooks_dir=notebooks, book=False, jobs=jobs)
    message = str(caught.value)
    assert "2 of 4 notebooks failed (02_broken, 03_broken_too)" in message
    assert "RuntimeError" in message and "boom" in message and "ZeroDivisionError" in message
    assert not out.exists()
    kept = tmp_path / "runs" / "broken.failed"
    assert json.loads((kept / "results" / "01_tiny" / "out.json").read_text()) == [1, 3, "a"]
    assert json.loads((kept / "results" / "01_tiny_big" / "out.json").read_text()) == [1, 30, "a"]
    record = json.loads((kept / "run.json").read_text())
    assert record["complete"] is False
    assert {e["name"]: "error" in e for e in record["runs"]} == {
        "01_tiny": False, "02_broken": True, "03_broken_too": True, "01_tiny_big": False}


def test_longest_first_uses_the_recorded_times_then_the_hints(notebooks):
    from kincal.pipeline.record import expected_seconds, longest_first

    runs = [(NotebookRun(notebooks / "01_tiny.ipynb", name), {}) for name in ("a", "b", "c", "d", "e")]
    order = longest_first(runs, {"a": 1.0, "b": 30.0, "d": 5.0})
    assert [run.name for run, _ in order] == ["b", "d", "a", "c", "e"]  # unknown ones last, in planned order
    assert [run.name for run, _ in longest_first(runs, {})] == ["a", "b", "c", "d", "e"]
    nb = json.loads((notebooks / "01_tiny.ipynb").read_text())
    assert expected_seconds(runs[0][0], {}) is None
    nb["metadata"]["kincal"]["expected_seconds"] = 40
    (notebooks / "01_tiny.ipynb").write_text(json.dumps(nb))
    assert expected_seconds(runs[0][0], {}) == 40.0
    assert expected_seconds(runs[0][0], {"a": 3.5}) == 3.5  # the last complete run's time wins


@pytest.mark.parametrize("jobs", [0, -1, 1.5, True])
def test_bad_jobs_is_refused_before_anything_runs(notebooks, tmp_path, jobs):
    from kincal.pipeline.plan import PipelineInputError

    with pytest.raises(PipelineInputError, match="jobs must be a whole number of at least 1"):
        reproduce(tmp_path / "runs" / "x", notebooks_dir=notebooks, book=False, jobs=jobs)
    assert not (tmp_path / "runs").exists()


#: Validators that hand some parameters to another function's checks (the notebook's own messages).
VALIDATOR_DELEGATES = {"04_rs10n_experiments": ("kincal.experiments:check_parameters",)}


def _source(target: str) -> str:
    module, function = target.split(":")
    return inspect.getsource(getattr(importlib.import_module(module), function))


@pytest.mark.parametrize("stem", sorted(VALIDATORS))
def test_every_parameter_of_a_chapter_notebook_is_checked_by_its_validator(stem):
    """A validator taking ``**values`` cannot refuse a parameter it does not know: each parameter a
    notebook declares must be named in its validator (or in the checks that validator hands it to),
    so one added to a notebook without a check fails here instead of going unchecked."""
    source = "\n".join(_source(t) for t in (VALIDATORS[stem], *VALIDATOR_DELEGATES.get(stem, ())))
    declared = notebook_parameters(ROOT / "notebooks" / f"{stem}.ipynb")
    unchecked = [name for name in declared if name not in RESERVED_PARAMETERS
                 and not re.search(rf"\b{re.escape(name)}\b", source)]
    assert not unchecked, f"{stem}: parameters no check names: {unchecked}"
