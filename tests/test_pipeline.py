"""The main job's plumbing (kincal.pipeline): planning, checking and executing notebook runs."""

import json
import textwrap

import pytest

from kincal.pipeline import NotebookRun, PipelineError, check_run, planned_runs, reproduce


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


@pytest.fixture
def notebooks(tmp_path, monkeypatch):
    folder = tmp_path / "notebooks"
    folder.mkdir()
    (tmp_path / "checks.py").write_text(textwrap.dedent("""
        def check(seed, count, label):
            if count < 0:
                raise ValueError(f"count must be >= 0, got {count}")
    """))
    monkeypatch.syspath_prepend(str(tmp_path))
    cells = [
        'seed = 1\ncount = 3\nlabel = "a"\noutput_dir = "scratch"',
        "import json, pathlib\npathlib.Path(output_dir, 'out.json').write_text(json.dumps([seed, count, label]))",
    ]
    (folder / "01_tiny.ipynb").write_text(json.dumps(_notebook(cells, validator="checks:check")))
    (folder / "runs.toml").write_text('[[run]]\nnotebook = "01_tiny.ipynb"\nname = "01_tiny_big"\nparameters = { count = 30 }\n')
    return folder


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


def test_reproduce_executes_into_a_new_run_folder(notebooks, tmp_path):
    out = tmp_path / "runs" / "first"
    reproduce(out, notebooks_dir=notebooks, book=False, log=lambda *_: None)
    assert json.loads((out / "results" / "01_tiny" / "out.json").read_text()) == [1, 3, "a"]
    assert json.loads((out / "results" / "01_tiny_big" / "out.json").read_text()) == [1, 30, "a"]
    executed = json.loads((out / "notebooks" / "01_tiny.ipynb").read_text())
    assert any(c.get("metadata", {}).get("tags") == ["injected-parameters"] for c in executed["cells"])
    record = json.loads((out / "run.json").read_text())
    assert [r["name"] for r in record["runs"]] == ["01_tiny", "01_tiny_big"]
    assert (tmp_path / "runs" / "latest").resolve() == out.resolve()
    with pytest.raises(PipelineError, match="exists; choose another --out or pass --force"):
        reproduce(out, notebooks_dir=notebooks, book=False, log=lambda *_: None)


def test_invalid_parameters_leave_no_folder(notebooks, tmp_path):
    out = tmp_path / "runs" / "bad"
    with pytest.raises(PipelineError, match="count must be >= 0"):
        reproduce(out, notebooks_dir=notebooks, only=["01_tiny"], extra_parameters={"01_tiny": {"count": -2}},
                  book=False, log=lambda *_: None)
    assert not (tmp_path / "runs").exists()


def test_failing_notebook_keeps_nothing_at_the_target(notebooks, tmp_path):
    (notebooks / "02_broken.ipynb").write_text(json.dumps(_notebook(["x = 1", "raise RuntimeError('boom')"])))
    out = tmp_path / "runs" / "broken"
    with pytest.raises(PipelineError, match="02_broken.*failed"):
        reproduce(out, notebooks_dir=notebooks, book=False, log=lambda *_: None)
    assert not out.exists()
    assert (tmp_path / "runs" / "broken.failed" / "notebooks" / "02_broken.ipynb").exists()


def test_tag_for_book_hides_leading_code_and_removes_injected_parameters(tmp_path):
    from kincal.pipeline import tag_for_book

    nb = _notebook(["seed = 1", "seed = 2", "import math"])
    nb["cells"][1]["metadata"]["tags"] = ["injected-parameters"]
    nb["cells"].append({"cell_type": "markdown", "id": "title", "metadata": {}, "source": "# Title"})
    nb["cells"].append({"cell_type": "code", "id": "body", "metadata": {}, "source": "x = 1",
                        "outputs": [], "execution_count": None})
    path = tmp_path / "nb.ipynb"
    path.write_text(json.dumps(nb))
    tag_for_book(path)
    tags = [c["metadata"].get("tags", []) for c in json.loads(path.read_text())["cells"]]
    assert tags == [["parameters", "hide-cell"], ["injected-parameters", "remove-cell"], ["hide-cell"], [], []]
