"""Grading a class: ``kincal exercises grade FOLDER --out grades.csv``, as a teacher runs it.

The class folder holds a correct, a wrong, a stub, a crashing, a looping, a
memory-hungry and a malformed submission; every one is graded, with the right
row, within the limits (10 s and 1 GiB here), and nothing but the notebooks'
definitions is executed.
"""

from __future__ import annotations

import csv
import math
import inspect
import json
import os
from pathlib import Path

import pytest

from kincal.cli import main
from kincal.exercises import EXERCISES, NOTEBOOKS, exercises_for
from kincal.cli.arguments import parse_memory
from kincal.errors import InputError
from kincal.exercises.grading import GRADE_COLUMNS, grade_folder, summarise, survey_folder
from kincal.exercises.sandbox import execute_definitions
from kincal.exercises.submission import SubmissionError, extract_definitions

ROOT = Path(__file__).resolve().parents[1]
TEMPLATE = ROOT / "exercises" / NOTEBOOKS[1]
NAMES = [e.function for e in exercises_for(1)]  # craig_link_transform, standard_dh_transform, jacobian_columns
TIME_LIMIT, MEMORY = 10.0, "1GiB"


def submission(path: Path, replace=None, extra_cells=()) -> Path:
    """The chapter 1 student notebook with every stub replaced by the solution, or by ``replace[name]``.

    ``replace[name] = None`` keeps the stub.
    """
    notebook = json.loads(TEMPLATE.read_text(encoding="utf-8"))
    replace = replace or {}
    for cell in notebook["cells"]:
        if "exercise" in cell["metadata"].get("tags", []):
            name = next(n for n in NAMES if f"def {n}(" in "".join(cell["source"]))
            if name in replace and replace[name] is None:
                continue
            cell["source"] = replace.get(name) or inspect.getsource(EXERCISES[name].solution)
    for source in extra_cells:
        notebook["cells"].append({"cell_type": "code", "execution_count": None, "metadata": {}, "outputs": [],
                                  "source": source})
    path.write_text(json.dumps(notebook), encoding="utf-8")
    return path


WRONG = ("def craig_link_transform(alpha, a, theta, d):\n"
         "    import numpy as np\n"
         "    ct, st, ca, sa = np.cos(theta), np.sin(theta), np.cos(alpha), np.sin(alpha)\n"
         "    # the standard DH matrix, not Craig's\n"
         "    return np.array([[ct, -st * ca, st * sa, a * ct], [st, ct * ca, -ct * sa, a * st],\n"
         "                     [0, sa, ca, d], [0, 0, 0, 1.0]])\n")
CRASH = ("def standard_dh_transform(theta, d, a, alpha):\n"
         "    import ctypes\n"
         "    return ctypes.string_at(0)  # reads address 0: a segmentation fault\n")
LOOP = ("def craig_link_transform(alpha, a, theta, d):\n"
        "    while True:\n"
        "        pass\n")
HUNGRY = ("def jacobian_columns(frames, p, i):\n"
          "    import numpy as np\n"
          "    scratch = np.ones(10**11)  # 800 GB\n"
          "    return scratch[:3], scratch[:3]\n")


@pytest.fixture(scope="module")
def graded(tmp_path_factory):
    folder = tmp_path_factory.mktemp("class")
    side_effect = folder.parent / "side-effect.txt"
    # Cells a grader must not run: a loop at top level, a file written at top level.
    noise = ["while True:\n    pass\n", f"open({str(side_effect)!r}, 'w').write('ran')\n", "print('hello')\n"]
    submission(folder / "ana_correct.ipynb", extra_cells=noise)
    submission(folder / "ben_wrong.ipynb", {"craig_link_transform": WRONG})
    submission(folder / "cleo_stub.ipynb", {name: None for name in NAMES})
    submission(folder / "cid_stub.ipynb", {name: None for name in NAMES})
    submission(folder / "dan_crash.ipynb", {"standard_dh_transform": CRASH})
    submission(folder / "eve_loop.ipynb", {"craig_link_transform": LOOP})
    submission(folder / "fay_memory.ipynb", {"jacobian_columns": HUNGRY})
    (folder / "gus_malformed.ipynb").write_text("{this is not json", encoding="utf-8")
    (folder / "hal_not_a_notebook.ipynb").write_text('{"nbformat": 4}', encoding="utf-8")
    (folder / "readme.txt").write_text("not a submission", encoding="utf-8")
    rows = grade_folder(folder, time_limit=TIME_LIMIT, memory_bytes=parse_memory(MEMORY), jobs=2)
    return folder, side_effect, {(r.student, r.exercise): r for r in rows}, rows


def test_every_submission_gets_one_row_per_exercise(graded):
    folder, _, by_key, rows = graded
    students = [p.stem for p, refused in survey_folder(folder) if refused is None]
    assert len(students) == 9 and "readme" not in students
    graded_rows = [r for r in rows if r.kind != "refused"]
    assert [(r.student, r.exercise) for r in graded_rows] == [(s, n) for s in students for n in NAMES]
    # every other entry of the folder is accounted for, with the reason it is not graded
    (readme,) = [r for r in rows if r.kind == "refused"]
    assert (readme.file, readme.passed) == ("readme.txt", False) and "not a notebook" in readme.diagnosis


def test_correct_submission_passes_and_its_other_cells_never_run(graded):
    _, side_effect, by_key, _ = graded
    for name in NAMES:
        row = by_key["ana_correct", name]
        assert row.passed and row.kind == "passed" and row.diagnosis == "passed", row
        assert row.seconds > 0  # recorded; how long it took is the machine's, not the test's, business
    assert not side_effect.exists(), "a top-level cell of the notebook was executed"


def test_wrong_submission_is_diagnosed_by_name(graded):
    _, _, by_key, _ = graded
    row = by_key["ben_wrong", "craig_link_transform"]
    assert not row.passed and row.kind == "mistake"
    assert row.diagnosis.startswith("mistake: You wrote the standard (distal) DH transform")
    assert "Test case" in row.details and "To reproduce" in row.details
    assert by_key["ben_wrong", "standard_dh_transform"].passed and by_key["ben_wrong", "jacobian_columns"].passed


def test_stub_is_not_implemented_yet(graded):
    _, _, by_key, _ = graded
    for name in NAMES:
        row = by_key["cid_stub", name]
        assert not row.passed and row.kind == "not-implemented" and row.diagnosis == "not implemented yet"


def test_crash_is_reported_for_that_exercise_and_the_rest_is_graded(graded):
    _, _, by_key, _ = graded
    row = by_key["dan_crash", "standard_dh_transform"]
    assert not row.passed and row.kind == "crash"
    assert row.diagnosis == "crashed (killed by SIGSEGV (segmentation fault))"
    assert "standard_dh_transform" in row.details and "dan_crash.ipynb cell" in row.details
    assert by_key["dan_crash", "craig_link_transform"].passed and by_key["dan_crash", "jacobian_columns"].passed


def test_infinite_loop_is_stopped_at_the_time_limit(graded):
    _, _, by_key, _ = graded
    row = by_key["eve_loop", "craig_link_transform"]
    assert not row.passed and row.kind == "timeout" and row.diagnosis == "time limit exceeded (10 s)"
    assert TIME_LIMIT <= row.seconds < TIME_LIMIT + 30
    assert by_key["eve_loop", "standard_dh_transform"].passed and by_key["eve_loop", "jacobian_columns"].passed


def test_huge_allocation_hits_the_memory_limit(graded):
    _, _, by_key, _ = graded
    row = by_key["fay_memory", "jacobian_columns"]
    assert not row.passed and row.kind == "memory" and row.diagnosis == "memory limit exceeded (1 GiB)"
    assert "MemoryError" in row.details
    assert by_key["fay_memory", "craig_link_transform"].passed


def test_malformed_files_are_rows_with_a_clear_diagnosis(graded):
    _, _, by_key, _ = graded
    for name in NAMES:
        row = by_key["gus_malformed", name]
        assert not row.passed and row.kind == "unreadable" and row.diagnosis == "unreadable notebook: not JSON"
        assert "gus_malformed.ipynb: not JSON" in row.details and "line 1 column 2" in row.details
        row = by_key["hal_not_a_notebook", name]
        assert row.diagnosis == "unreadable notebook: JSON but not a notebook" and "no 'cells' list" in row.details


def test_summary_counts_passes_and_the_most_common_failure(graded):
    _, _, _, rows = graded
    table = {r["exercise"]: r for r in summarise(rows)}
    craig = table["craig_link_transform"]
    # passed: correct, crash, memory; failed: wrong, two stubs, loop, two malformed
    assert (craig["students"], craig["passed"], craig["failed"]) == (9, 3, 6)
    assert (craig["most_common_diagnosis"], craig["most_common_count"]) == ("not implemented yet", 2)
    assert table["jacobian_columns"]["passed"] == 4 and table["jacobian_columns"]["pass_rate"] == round(4 / 9, 3)


# --------------------------------------------------------------------------- the definitions only


def test_only_definitions_are_kept(tmp_path):
    path = tmp_path / "nb.ipynb"
    submission(path, extra_cells=["x = compute()\nTOL = 1e-9\nfor i in range(3):\n    print(i)\n",
                                  "%matplotlib inline\nimport math\ndef helper(v):\n    return math.sqrt(v) + TOL\n",
                                  "def broken(:\n    pass\n"])
    definitions = extract_definitions(path)
    assert {"craig_link_transform", "standard_dh_transform", "jacobian_columns", "helper"} <= definitions.defined_names
    assert definitions.dropped >= 4  # the check calls, x = compute(), the for loop, ...
    assert any("syntax error" in w for w in definitions.warnings)
    namespace, errors = execute_definitions(definitions.kept, path.name)
    assert not errors and "x" not in namespace and namespace["helper"](4.0) == pytest.approx(2.0 + 1e-9)
    assert inspect.getsource(namespace["helper"]).startswith("def helper")


def test_a_failing_import_does_not_hide_the_functions_after_it(tmp_path):
    path = tmp_path / "nb.ipynb"
    submission(path, extra_cells=["import package_that_does_not_exist\ndef helper():\n    return 1\n"])
    namespace, errors = execute_definitions(extract_definitions(path).kept, path.name)
    assert namespace["helper"]() == 1
    assert errors == [f"cell {len(json.loads(path.read_text())['cells'])}, line 1 raised ModuleNotFoundError: "
                      "No module named 'package_that_does_not_exist'"]


def test_definitions_that_never_finish_loading_are_stopped(tmp_path):
    from kincal.exercises.grader import grade_submission

    path = submission(tmp_path / "slow.ipynb", extra_cells=["def forever(f):\n    while True:\n        pass\n\n"
                                                            "@forever\ndef decorated():\n    pass\n"])
    outcome = grade_submission(path, time_limit=2.0, memory_bytes=parse_memory(MEMORY))
    assert outcome["unreadable"].startswith("loading the notebook's definitions took longer than the time limit")
    folder = tmp_path / "one"
    folder.mkdir()
    path.rename(folder / "slow.ipynb")
    rows = grade_folder(folder, chapters=[1], time_limit=2.0, memory_bytes=parse_memory(MEMORY))
    assert [(r.exercise, r.kind, r.diagnosis) for r in rows] == [
        (name, "timeout", "time limit exceeded (2 s) while loading") for name in NAMES]


def test_unreadable_files_raise_a_submission_error(tmp_path):
    binary = tmp_path / "b.ipynb"
    binary.write_bytes(b"\xff\xfe\x00binary")
    with pytest.raises(SubmissionError, match="b.ipynb: not a text file") as info:
        extract_definitions(binary)
    assert info.value.reason == "not UTF-8 text"
    listing = tmp_path / "l.ipynb"
    listing.write_text("[1, 2]", encoding="utf-8")
    with pytest.raises(SubmissionError, match="not a Jupyter notebook"):
        extract_definitions(listing)


@pytest.mark.parametrize("text, expected", [("1GiB", 1024**3), ("512MiB", 512 * 1024**2), ("2G", 2 * 1024**3),
                                            ("1500MB", 1_500_000_000), ("67108864", 64 * 1024**2)])
def test_parse_memory(text, expected):
    assert parse_memory(text) == expected


@pytest.mark.parametrize("text", ["lots", "-1GiB", "1XB", "", "4096", "10MiB", "nanGiB", "1e300TB", "10000000TB"])
def test_parse_memory_refuses_nonsense(text):
    with pytest.raises(InputError, match="memory-limit"):
        parse_memory(text)


# --------------------------------------------------------------------------- the command line


def test_cli_from_another_folder_with_relative_paths(tmp_path, monkeypatch, capsys):
    folder = tmp_path / "class"
    folder.mkdir()
    submission(folder / "zoe.ipynb")
    submission(folder / "yan.ipynb", {"craig_link_transform": WRONG})
    monkeypatch.chdir(tmp_path)
    before = {p.name: p.read_bytes() for p in folder.iterdir()}
    assert main(["exercises", "grade", "class", "--out", "class/grades.csv", "--jobs", "2",
                 "--time-limit", "30", "--memory-limit", "1GiB"]) == 0
    out = capsys.readouterr().out
    assert "grading 2 notebook(s)" in out and "craig_link_transform" in out and "1/2" in out
    assert "wrote class/grades.csv and class/grades-summary.csv" in out
    with open(folder / "grades.csv", newline="", encoding="utf-8") as handle:
        rows = list(csv.DictReader(handle))
    assert tuple(rows[0]) == GRADE_COLUMNS
    assert [(r["student"], r["exercise"], r["passed"]) for r in rows] == (
        [("yan", n, str(n != "craig_link_transform")) for n in NAMES] + [("zoe", n, "True") for n in NAMES])
    with open(folder / "grades-summary.csv", newline="", encoding="utf-8") as handle:
        summary = {r["exercise"]: r for r in csv.DictReader(handle)}
    assert summary["craig_link_transform"]["passed"] == "1" and summary["craig_link_transform"]["failed"] == "1"
    assert summary["craig_link_transform"]["most_common_diagnosis"].startswith("mistake: You wrote the standard")
    assert {p.name: p.read_bytes() for p in folder.iterdir() if p.suffix == ".ipynb"} == before
    assert not [p for p in folder.iterdir() if p.name.startswith(".")], "a temporary file was left behind"

    # an existing output is refused without --force, and left as it was
    sheet = (folder / "grades.csv").read_bytes()
    assert main(["exercises", "grade", "class", "--out", "class/grades.csv"]) == 2
    assert "already exists (use --force" in capsys.readouterr().err
    assert (folder / "grades.csv").read_bytes() == sheet
    assert main(["exercises", "grade", "class", "--out", "class/grades.csv", "--force", "--chapter", "1"]) == 0
    capsys.readouterr()


@pytest.mark.parametrize("arguments, message", [
    (["missing", "--out", "g.csv"], "missing: no such folder"),
    (["empty", "--out", "g.csv"], "no notebooks (*.ipynb) to grade"),
    (["class", "--out", "class/zoe.ipynb", "--force"], "is one of the notebooks to grade"),
    (["class", "--out", "class/new.ipynb"], "is one of the notebooks to grade"),
    (["class", "--out", "nowhere/g.csv"], "does not exist"),
    (["class", "--out", "g.csv", "--memory-limit", "lots"], "--memory-limit"),
    (["class", "--out", "g.csv", "--jobs", "-1"], "--jobs: the value must be a whole number"),
    (["class", "--out", "g.csv", "--time-limit", "0"], "--time-limit: must be a finite number in (0, 86400]"),
    (["class", "--out", "g.csv", "--time-limit", "inf"], "--time-limit: the value must be a finite number"),
    (["class", "--out", "g.csv", "--memory-limit", "10MiB"], "--memory-limit must be at least 64 MiB"),
])
def test_cli_bad_input_exits_2_and_writes_nothing(tmp_path, monkeypatch, capsys, arguments, message):
    (tmp_path / "empty").mkdir()
    (tmp_path / "class").mkdir()
    zoe = submission(tmp_path / "class" / "zoe.ipynb")
    before = zoe.read_bytes()
    monkeypatch.chdir(tmp_path)
    assert main(["exercises", "grade", *arguments]) == 2
    assert message in capsys.readouterr().err
    assert zoe.read_bytes() == before
    assert not (tmp_path / "g.csv").exists() and sorted(os.listdir(tmp_path / "class")) == ["zoe.ipynb"]


def test_console_script_and_module_entry_point(tmp_path):
    """The installed ``kincal`` script (its checking processes re-read the script as their main module)."""
    import subprocess
    import sys

    folder = tmp_path / "class"
    folder.mkdir()
    submission(folder / "zoe.ipynb")
    script = Path(sys.executable).with_name("kincal")
    commands = [[sys.executable, "-m", "kincal.exercises", "grade", "class", "--out", "by-module.csv"]]
    if script.exists():
        commands.append([str(script), "exercises", "grade", "class", "--out", "by-script.csv"])
    for command in commands:
        completed = subprocess.run(command + ["--time-limit", "30"], cwd=tmp_path, capture_output=True, text=True)
        assert completed.returncode == 0, completed.stderr
        assert "3 of 3 checked exercise(s) pass" in completed.stdout and "jacobian_columns        1/1" in completed.stdout
    assert (tmp_path / "by-module.csv").exists() and (tmp_path / "by-module-summary.csv").exists()


def test_a_grading_script_without_main_guard_runs_once(tmp_path):
    """multiprocessing would re-run the caller's main script in every checking process; the grader prevents it."""
    import subprocess
    import sys

    folder = tmp_path / "class"
    folder.mkdir()
    submission(folder / "zoe.ipynb")
    submission(folder / "yan.ipynb", {"craig_link_transform": WRONG})
    script = tmp_path / "grade.py"
    script.write_text(
        "from kincal.exercises.grading import grade_folder\n"
        "open('runs.log', 'a').write('ran\\n')\n"
        "rows = grade_folder('class', jobs=2, time_limit=30)\n"
        "print(sum(r.passed for r in rows), len(rows))\n", encoding="utf-8")
    completed = subprocess.run([sys.executable, str(script)], cwd=tmp_path, capture_output=True, text=True)
    assert completed.returncode == 0, completed.stderr
    assert completed.stdout.split() == ["5", "6"]
    assert (tmp_path / "runs.log").read_text() == "ran\n"


# --------------------------------------------------------------------------- rules read on meaning


@pytest.mark.parametrize("source", [
    "import numpy as np\ndef f(S):\n    return np.linalg.inv(S)\n",
    "from numpy.linalg import inv as invert\ndef f(S):\n    return invert(S)\n",
    "import numpy.linalg as la\ndef f(S):\n    return la.pinv(S)\n",
    "from scipy import linalg\ndef f(S):\n    return linalg.inv(S)\n",
    "import scipy.linalg\ndef f(S):\n    return scipy.linalg.pinvh(S)\n",
    "from numpy.linalg import matrix_power\ndef f(S):\n    return matrix_power(S, -1)\n",
    "import numpy as np\ndef f(S):\n    return np.linalg.matrix_power(S, n=-2)\n",
    "def f(S):\n    return S ** -1\n",
    "import numpy as np\ndef f(S):\n    return np.matrix(S).I\n",
    "import numpy as np\ndef f(S):\n    return np.linalg.solve(S, np.eye(len(S)))\n",
    "import scipy.linalg as sl\ndef f(S):\n    return sl.cho_solve(sl.cho_factor(S), np.identity(3))\n",
    "import numpy as np\ndef f(S):\n    return getattr(np.linalg, 'inv')(S)\n",
    "import numpy as np\ndef _helper(S):\n    return np.linalg.inv(S)\ndef f(S):\n    return _helper(S) @ S\n",
])
def test_an_explicit_inverse_is_found_however_it_is_spelled(source):
    import ast

    from kincal.exercises.analysis import explicit_inverses

    assert explicit_inverses("f", ast.parse(source).body)


@pytest.mark.parametrize("source", [
    "import numpy as np\ndef f(S, B):\n    return np.linalg.solve(S, B)\n",
    "import scipy.linalg as sl\ndef f(S, B):\n    return sl.cho_solve(sl.cho_factor(S), B)\n",
    "import numpy as np\ndef inverse_free(S):\n    return S @ S\ndef f(S):\n    return inverse_free(S) ** 2\n",
])
def test_a_solve_is_not_an_inverse(source):
    import ast

    from kincal.exercises.analysis import explicit_inverses

    assert explicit_inverses("f", ast.parse(source).body) == []


def test_imports_of_the_reference_are_found_in_the_code(tmp_path):
    import ast

    from kincal.exercises.analysis import reference_uses

    path = submission(tmp_path / "nb.ipynb", extra_cells=[
        "from kincal.exercises.dh import craig_link_transform as mine\n"
        "import kincal\n"
        "def helper():\n    return kincal.exercises\n"
        "def standard_dh_transform(theta, d, a, alpha):\n    return helper()\n"])
    definitions = extract_definitions(path)
    assert definitions.reference_names == {"mine"}
    assert any("kincal.exercises.dh import craig_link_transform" in r for r in definitions.reference_imports)
    # the template's own `from kincal.exercises.dh import check_…` is not an offence
    assert not any("check_craig_link_transform" in r for r in definitions.reference_imports)
    assert reference_uses("standard_dh_transform", definitions.nodes, definitions.reference_names)
    assert not reference_uses("jacobian_columns", definitions.nodes, definitions.reference_names)
    assert isinstance(ast.parse("x = 1").body[0], ast.Assign)


def test_computed_constants_are_kept_and_calls_of_other_code_are_not(tmp_path):
    path = submission(tmp_path / "nb.ipynb", extra_cells=[
        "import math\nimport numpy as np\nfrom kincal.formats.robots import rs10n\n"
        "I3 = np.eye(3)\nLOG_HALF = math.log(0.5)\nTWICE = 2 * LOG_HALF\nROBOT = rs10n()\nrows = [i for i in range(3)]\n"])
    definitions = extract_definitions(path)
    namespace, errors = execute_definitions(definitions.kept, path.name)
    assert not errors
    assert namespace["I3"].shape == (3, 3) and namespace["TWICE"] == pytest.approx(2 * math.log(0.5))
    assert "ROBOT" not in namespace and "rows" not in namespace
    assert set(definitions.dropped_names) >= {"ROBOT", "rows"}


# --------------------------------------------------------------------------- what comes back from a submission


@pytest.mark.parametrize("payload", [
    b'["a","|O8",[1],"AAAAAAAAAAA=",false]',       # an object array
    b'["a","<f8",[2],"AAAAAAAA+D8=",false]',       # wrong size for its shape
    b'["p","cos\\nsystem\\n"]',                    # an unknown tag
    b"\x80\x04\x95",                               # a pickle
    b'["d",[[["a","<f8",[1],"AAAAAAAA+D8=",false],["n"]]]]',  # an array as a dict key
])
def test_answers_other_than_plain_values_are_refused(payload):
    from kincal.exercises.sandbox import ProtocolError, decode

    with pytest.raises(ProtocolError):
        decode(payload)


def test_plain_values_round_trip():
    import numpy as np

    from kincal.exercises.sandbox import Unsupported, decode, encode

    value = ({"mean": np.float64(1.5), 3: [np.arange(6).reshape(2, 3), None, True]}, "text", 2**70,
             np.array([[1 + 2j]]), object())
    back = decode(encode(value))
    assert isinstance(back, tuple) and back[0]["mean"] == 1.5 and np.asarray(back[0]["mean"]).shape == ()
    assert np.array_equal(back[0][3][0], np.arange(6).reshape(2, 3)) and back[0][3][1:] == [None, True]
    assert back[1:4] == ("text", 2**70, back[3]) and back[3].dtype == complex
    assert isinstance(back[4], Unsupported) and back[4].type_name == "object"


# --------------------------------------------------------------------------- the folder and the grade sheet


def test_every_entry_of_a_folder_is_surveyed(tmp_path):
    submission(tmp_path / "Eve.IPYNB")
    (tmp_path / "notes.txt").write_text("x")
    (tmp_path / "sub").mkdir()
    (tmp_path / "dangling.ipynb").symlink_to(tmp_path / "none.ipynb")
    os.mkfifo(tmp_path / "pipe.ipynb")
    (tmp_path / ".ipynb_checkpoints").mkdir()
    reasons = {path.name: reason for path, reason in survey_folder(tmp_path)}
    assert reasons["Eve.IPYNB"] is None
    assert "not a notebook" in reasons["notes.txt"] and "folder" in reasons["sub"]
    assert "symbolic link" in reasons["dangling.ipynb"] and "FIFO" in reasons["pipe.ipynb"]
    assert ".ipynb_checkpoints" not in reasons


@pytest.mark.parametrize("kind", ["symlink", "fifo"])
def test_the_grade_sheet_replaces_only_a_regular_file(tmp_path, capsys, kind):
    folder = tmp_path / "class"
    folder.mkdir()
    submission(folder / "ana.ipynb")
    out = tmp_path / "grades.csv"
    if kind == "symlink":
        target = tmp_path / "precious.txt"
        target.write_text("keep")
        out.symlink_to(target)
    else:
        os.mkfifo(out)
    assert main(["exercises", "grade", str(folder), "--out", str(out), "--force"]) == 2
    assert ("symbolic link" if kind == "symlink" else "FIFO") in capsys.readouterr().err
    if kind == "symlink":
        assert (tmp_path / "precious.txt").read_text() == "keep"


def test_the_isolation_in_use_is_named():
    from kincal.exercises.sandbox import file_isolation, landlock_abi

    text = file_isolation()
    assert text.startswith("Landlock (ABI") if landlock_abi() else text.startswith("no Landlock")


def test_require_isolation_refuses_a_kernel_without_landlock(tmp_path, monkeypatch, capsys):
    from kincal.exercises import sandbox

    folder = tmp_path / "class"
    folder.mkdir()
    submission(folder / "ana.ipynb")
    monkeypatch.setattr(sandbox, "landlock_abi", lambda: 0)
    assert main(["exercises", "grade", str(folder), "--out", str(tmp_path / "g.csv"), "--require-isolation"]) == 2
    assert "file isolation is no Landlock" in capsys.readouterr().err and not (tmp_path / "g.csv").exists()


@pytest.mark.skipif(not __import__("kincal.exercises.sandbox").exercises.sandbox.landlock_abi(),
                    reason="the kernel offers no Landlock")
def test_require_isolation_grades_where_landlock_works(tmp_path):
    folder = tmp_path / "class"
    folder.mkdir()
    submission(folder / "ana.ipynb")
    rows = grade_folder(folder, chapters=[1], seeds=1, time_limit=TIME_LIMIT, memory_bytes=parse_memory(MEMORY),
                        require_isolation=True)
    assert [r.passed for r in rows] == [True, True, True]


def test_without_landlock_a_mount_namespace_makes_the_files_read_only(tmp_path):
    """The fallback, run in a process of its own: only the throw-away folder is writable, the hidden ones empty."""
    import subprocess
    import sys

    hidden = tmp_path / "class"
    (hidden / "work").mkdir(parents=True)
    (hidden / "other.ipynb").write_text("someone else's")
    workdir = hidden / "work"
    script = (
        "import os, sys\n"
        "from kincal.exercises.sandbox import restrict_files_namespace\n"
        "try:\n"
        f"    print(restrict_files_namespace({str(workdir)!r}, [{str(hidden)!r}]))\n"
        "except OSError as exc:\n"
        "    print('unavailable', exc); sys.exit(0)\n"
        f"open(os.path.join({str(workdir)!r}, 'mine'), 'w').write('x')\n"
        f"print('visible', sorted(os.listdir({str(hidden)!r})))\n"
        f"for path in ({str(tmp_path / 'outside')!r}, {str(hidden / 'other.ipynb')!r}):\n"
        "    try:\n"
        "        open(path, 'w').write('x'); print('wrote', path)\n"
        "    except OSError as exc:\n"
        "        print('refused', exc.strerror)\n"
        "import kincal\n"
        "print('exercises', os.listdir(os.path.join(kincal.__path__[0], 'exercises')))\n")
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=60,
                         env={**os.environ, "PYTHONPATH": str(ROOT / "src"), "OPENBLAS_NUM_THREADS": "1",
                              "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"},  # unshare needs one thread
                         check=True).stdout
    if out.startswith("unavailable"):
        pytest.skip(out)
    assert out.startswith("user and mount namespace")
    assert "visible ['work']" in out and "wrote" not in out and out.count("refused") == 2
    assert "exercises []" in out
    assert (workdir / "mine").read_text() == "x" and (hidden / "other.ipynb").read_text() == "someone else's"
