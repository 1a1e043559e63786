"""Both directions for every exercise: reference solutions pass, the notebooks' own stubs fail helpfully.

The stubs are taken from the committed student notebooks (``exercises/*.ipynb``):
the cells tagged ``exercise`` are parsed out of the JSON and executed.
"""

from __future__ import annotations

import ast
import inspect
import json
import subprocess
import sys
from pathlib import Path

import pytest

from kincal.cli import main
from kincal.exercises import EXERCISES, NOTEBOOKS, ExerciseFailure, exercises_for
from kincal.exercises.build_notebooks import build
from kincal.exercises.notebook import check_file, execute_cells
from kincal.exercises.submission import read_code_cells

ROOT = Path(__file__).resolve().parents[1]
NOTEBOOK_DIR = ROOT / "exercises"
NAMES = list(EXERCISES)


def stub_namespace(chapter: int) -> dict:
    """Execute the cells tagged ``exercise`` of a chapter's student notebook."""
    cells = [(label, source) for label, source, tags in read_code_cells(NOTEBOOK_DIR / NOTEBOOKS[chapter])
             if "exercise" in tags]
    namespace, errors = execute_cells(cells)
    assert not errors, errors
    return namespace


def test_every_chapter_has_enough_exercises():
    counts = {chapter: len(exercises_for(chapter)) for chapter in NOTEBOOKS}
    assert counts[1] >= 3 and counts[2] >= 3 and counts[3] >= 3 and counts[4] >= 2, counts
    assert counts[5] >= 2 and counts[6] >= 2 and counts[7] >= 2 and counts[8] >= 3, counts
    assert counts[3] >= 4, counts  # with the SMC sampler's independent Metropolis–Hastings move
    labels = [e.label for e in EXERCISES.values()]
    assert len(set(labels)) == len(labels)


@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_reference_solution_passes(name, seed):
    result = EXERCISES[name].checker(EXERCISES[name].solution, seed=seed)
    result.assert_passes()
    assert result.n_passed == result.n_cases >= 4
    assert "✓" in repr(result) and "✓" in result._repr_html_()


@pytest.mark.parametrize("name", NAMES)
def test_notebook_stub_fails_with_not_implemented_message(name):
    exercise = EXERCISES[name]
    stub = stub_namespace(exercise.chapter)[name]
    result = exercise.checker(stub, seed=0)
    assert not result.passed
    assert result.kind == "not-implemented"
    assert f"✗ {name}: not implemented yet" in str(result)
    assert "NotImplementedError" in result.message and "Replace the" in result.message
    with pytest.raises(ExerciseFailure, match="not implemented yet"):
        result.assert_passes()


@pytest.mark.parametrize("name", NAMES)
def test_stub_has_the_solution_signature_and_docstring(name):
    stub = stub_namespace(EXERCISES[name].chapter)[name]
    reference = EXERCISES[name].solution
    assert inspect.signature(stub) == inspect.signature(reference)
    assert inspect.getdoc(stub) == inspect.getdoc(reference)


@pytest.mark.parametrize("chapter", sorted(NOTEBOOKS))
def test_notebook_layout(chapter):
    notebook = json.loads((NOTEBOOK_DIR / NOTEBOOKS[chapter]).read_text(encoding="utf-8"))
    cells = read_code_cells(NOTEBOOK_DIR / NOTEBOOKS[chapter])
    first_label, first_source, first_tags = cells[0]
    assert first_label == "cell 1" and "parameters" in first_tags
    tree = ast.parse(first_source)
    assert all(isinstance(node, ast.Assign) and isinstance(node.value, ast.Constant) for node in tree.body)
    assert "seed" in {t.id for node in tree.body for t in node.targets}
    assert notebook["metadata"]["kernelspec"] == {"name": "python3", "display_name": "Python 3", "language": "python"}
    sources = {tag: [s for _, s, tags in cells if tag in tags] for tag in ("exercise", "check")}
    for exercise in exercises_for(chapter):
        defining = [s for s in sources["exercise"] if f"def {exercise.function}(" in s]
        assert len(defining) == 1, exercise.function
        assert f"{exercise.checker_name}({exercise.function}, seed=seed)" in sources["check"]
    assert all(not c.get("outputs") and c.get("execution_count") is None
               for c in notebook["cells"] if c["cell_type"] == "code"), "commit notebooks without outputs"


def test_notebooks_are_generated_from_the_solutions(tmp_path):
    for path in build(tmp_path):
        assert path.read_text(encoding="utf-8") == (NOTEBOOK_DIR / path.name).read_text(encoding="utf-8"), (
            f"{path.name} is stale: run python -m kincal.exercises.build_notebooks")


def test_notebooks_are_clear():
    completed = subprocess.run([sys.executable, str(ROOT / "tools" / "clear_notebooks.py"), "--check",
                                *map(str, sorted(NOTEBOOK_DIR.glob("*.ipynb")))], capture_output=True, text=True)
    assert completed.returncode == 0, completed.stdout


def _filled_in(tmp_path, chapter, replace=None) -> Path:
    """A copy of a student notebook with every stub replaced by its solution's source (or ``replace``)."""
    notebook = json.loads((NOTEBOOK_DIR / NOTEBOOKS[chapter]).read_text(encoding="utf-8"))
    for cell in notebook["cells"]:
        if "exercise" in cell["metadata"].get("tags", []):
            name = next(e.function for e in exercises_for(chapter) if f"def {e.function}(" in "".join(cell["source"]))
            source = (replace or {}).get(name) or inspect.getsource(EXERCISES[name].solution)
            cell["source"] = source
    path = tmp_path / NOTEBOOKS[chapter]
    path.write_text(json.dumps(notebook), encoding="utf-8")
    return path


@pytest.mark.parametrize("chapter", sorted(NOTEBOOKS))
def test_check_file_on_stub_and_on_filled_in_notebook(tmp_path, chapter):
    report = check_file(NOTEBOOK_DIR / NOTEBOOKS[chapter])
    assert not report.passed and not report.errors
    assert [e.function for e, _ in report.results] == [e.function for e in exercises_for(chapter)]
    assert all(r.kind == "not-implemented" for _, r in report.results)
    filled = check_file(_filled_in(tmp_path, chapter), seed=3)
    assert filled.passed, str(filled)


def test_cli_check_exit_codes_and_messages(tmp_path, capsys):
    assert main(["exercises", "check", str(NOTEBOOK_DIR / NOTEBOOKS[1])]) == 4  # an exercise fails: exit 4
    out = capsys.readouterr().out
    assert "craig_link_transform: not implemented yet" in out and "0 of 3 exercises pass" in out
    assert main(["exercises", "check", str(_filled_in(tmp_path, 1))]) == 0
    assert "3 of 3 exercises pass" in capsys.readouterr().out
    assert main(["exercises", "check", str(tmp_path / "missing.ipynb")]) == 2
    assert "no such file" in capsys.readouterr().err


def test_cli_check_reads_the_source_for_the_inverse_rule(tmp_path, capsys):
    inverse = ("def kalman_gain(P, H, R):\n"
               "    return P @ H.T @ np.linalg.inv(H @ P @ H.T + R)\n")
    path = _filled_in(tmp_path, 2, replace={"kalman_gain": inverse})
    assert main(["exercises", "check", str(path)]) == 4
    out = capsys.readouterr().out
    # ekf_update calls the notebook's kalman_gain: the inverse of its helper is its own
    assert "explicit matrix inverse (`kalman_gain` line 2: numpy.linalg.inv(…))" in out
    assert "2 of 4 exercises pass" in out


def test_cli_check_python_file_and_renamed_function(tmp_path, capsys):
    script = tmp_path / "mine.py"
    script.write_text("import numpy as np\n" + inspect.getsource(EXERCISES["ukf_weights"].solution), encoding="utf-8")
    assert main(["exercises", "check", str(script)]) == 0
    assert "ukf_weights: all" in capsys.readouterr().out
    path = _filled_in(tmp_path, 3, replace={"systematic_resample": "def my_resample(weights, u):\n    return 0\n"})
    assert main(["exercises", "check", str(path)]) == 4
    assert "No function named `systematic_resample`" in capsys.readouterr().out


def test_cli_list_and_module_entry_point(capsys):
    assert main(["exercises", "list"]) == 0
    out = capsys.readouterr().out
    for exercise in EXERCISES.values():
        assert exercise.label in out and exercise.function in out
    from kincal.cli.exercises import CHAPTERS

    assert CHAPTERS == sorted(NOTEBOOKS), "the CLI's --chapter choices must list every exercise chapter"
    assert main(["exercises", "list", "--chapter", "8"]) == 0
    assert "dls_step" in capsys.readouterr().out
    completed = subprocess.run([sys.executable, "-m", "kincal.exercises", "list", "--chapter", "3"],
                               capture_output=True, text=True, cwd=ROOT)
    assert completed.returncode == 0 and "systematic_resample" in completed.stdout
    assert "craig_link_transform" not in completed.stdout


BOOK = ROOT / "book"
PAGES = {1: "01_dh.md", 2: "02_kalman.md", 3: "03_particles.md", 4: "04_experiments.md", 5: "05_identifiability.md",
         6: "06_monte_carlo.md", 7: "07_real_arm.md", 8: "08_shop_floor.md"}


def _blocks(text: str, directive: str) -> dict[str, str]:
    """``{label or argument: body}`` of the colon-fenced ``{directive}`` blocks of a MyST page."""
    import re

    out = {}
    for match in re.finditer(r"^:::\{" + directive + r"\}(.*?)\n(.*?)^:::$", text, flags=re.S | re.M):
        argument, body = match.group(1).strip(), match.group(2)
        label = re.search(r"^:label: (\S+)", body, flags=re.M)
        out[label.group(1) if label else argument] = body
    return out


@pytest.mark.parametrize("chapter", sorted(PAGES))
def test_book_page_has_each_exercise_with_a_dropdown_solution_equal_to_the_reference(chapter):
    import re

    text = (BOOK / "exercises" / PAGES[chapter]).read_text(encoding="utf-8")
    exercises, solutions_ = _blocks(text, "exercise"), _blocks(text, "solution")
    assert list(exercises) == [e.label for e in exercises_for(chapter)]
    assert set(solutions_) == set(exercises)
    for exercise in exercises_for(chapter):
        statement = exercises[exercise.label]
        assert f"`{exercise.function}(" in statement, "the statement names the function to write"
        assert f"{exercise.checker_name}({exercise.function}, seed=seed)" in statement, "and how to check it"
        solution = solutions_[exercise.label]
        assert ":class: dropdown" in solution
        code = re.search(r"```python\n(.*?)```", solution, flags=re.S).group(1)
        assert code == inspect.getsource(exercise.solution), (
            f"the solution of {exercise.label} in the book differs from {exercise.checker.__module__}")
    assert f"exercises/{NOTEBOOKS[chapter]}" in text


def test_toc_lists_the_exercise_pages_and_the_teachers_page():
    toc = (BOOK / "_toc.yml").read_text(encoding="utf-8")
    part = toc.split("caption: Course exercises", 1)[1]
    for name in PAGES.values():
        assert f"file: exercises/{name.removesuffix('.md')}" in part
    assert "file: teachers" in part
    from kincal.plotting.glue import book_substitutions

    teachers = (BOOK / "teachers.md").read_text(encoding="utf-8")
    assert "kincal exercises check" in teachers and "python -m kincal.exercises check" in teachers
    for name, value in book_substitutions().items():  # the page as the built book shows it
        teachers = teachers.replace("{{ " + name + " }}", value)
    for exercise in EXERCISES.values():
        assert f"`{exercise.function}`" in teachers


def test_every_chapter_of_the_book_has_at_least_two_checked_exercises():
    import yaml

    from kincal.exercises import BOOK_CHAPTERS

    toc = yaml.safe_load((BOOK / "_toc.yml").read_text(encoding="utf-8"))
    chapters = []
    for part in toc["parts"]:
        if part["caption"] in ("Course exercises", "Reference"):
            continue
        for chapter in part["chapters"]:
            chapters.append(chapter["file"])
            chapters += [section["file"] for section in chapter.get("sections", [])]
    served = {}
    for exercise_chapter, book_files in BOOK_CHAPTERS.items():
        for book_file in book_files:
            served[book_file] = served.get(book_file, 0) + len(exercises_for(exercise_chapter))
    # the section pages of chapter 4 (a variant of the experiments) share their chapter's exercises
    missing = [c for c in chapters if served.get(c, served.get(c.rsplit("_student_t", 1)[0], 0)) < 2]
    assert not missing, f"book chapters with fewer than two checked exercises: {missing}"
    assert set(NOTEBOOKS) == set(BOOK_CHAPTERS)
    teachers = (BOOK / "teachers.md").read_text(encoding="utf-8")
    for book_files in BOOK_CHAPTERS.values():
        for book_file in book_files:
            name = book_file.split("/")[-1]
            assert name in teachers, f"the teachers' page does not map {book_file}"
    assert "kincal exercises grade" in teachers and "--memory-limit" in teachers and "--time-limit" in teachers


def test_every_tolerance_a_check_uses_is_stated(monkeypatch):
    """The rtol and atol each checker passes to `check` appear in the book's "How it is checked"."""
    import importlib

    from kincal.exercises import checking
    from kincal.exercises.build_notebooks import checked_statements

    CHECKED = checked_statements()  # the book's statements, which the notebooks repeat

    used = {}
    original = checking.check

    def spy(student_function, reference, cases, **options):
        used[options.get("name")] = (options.get("rtol", 1e-9), options.get("atol", 1e-12), options.get("accept"))
        return original(student_function, reference, cases, **options)

    for module in {e.checker.__module__ for e in EXERCISES.values()}:
        monkeypatch.setattr(importlib.import_module(module), "check", spy)
    for exercise in EXERCISES.values():
        exercise.checker(exercise.solution, seed=0)
    assert set(used) == set(EXERCISES) == set(CHECKED)
    for name, (rtol, atol, accept) in used.items():
        text = CHECKED[name]
        if accept is None and "exactly" not in text:
            short = {key: f"{value:g}".replace("e-0", "e-") for key, value in (("rtol", rtol), ("atol", atol))}
            assert f"rtol = {short['rtol']}" in text and f"atol = {short['atol']}" in text, (name, rtol, atol, text)
    nb = json.loads((NOTEBOOK_DIR / NOTEBOOKS[8]).read_text(encoding="utf-8"))
    assert any("within 1e-6 mm" in "".join(c["source"]) for c in nb["cells"] if c["cell_type"] == "markdown")
