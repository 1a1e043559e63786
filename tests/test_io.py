"""The I/O layer (kincal.io): inputs read once, atomic writers, the JSON converter, CSV, the output policy."""

from __future__ import annotations

import json
import math
import os
import socket
import stat
from pathlib import Path

import numpy as np
import pytest

from kincal.errors import InputError
from kincal.io import files
from kincal.io.csv import MAX_FIELD_CHARS, format_csv, rows, write_csv
from kincal.io.files import InputFileError, atomic_open, atomic_symlink, atomic_write, read_input, read_text
from kincal.io.json import MAX_NESTING, dumps, loads, loads_toml, nesting_depth, read_json, read_toml, to_jsonable
from kincal.io.output import (
    MARKER,
    OutputError,
    check_failed_folder,
    check_output_file,
    check_output_folder,
    check_work_folder,
    is_kincal_folder,
    staged_folder,
    write_marker,
)


@pytest.fixture
def umask():
    """Set the process umask for one test (restored after)."""
    previous = os.umask(0o022)
    os.umask(previous)
    yield lambda value: os.umask(value)
    os.umask(previous)


# ---------------------------------------------------------------- reading


def test_read_input_returns_the_bytes(tmp_path):
    path = tmp_path / "a.csv"
    path.write_bytes(b"x,y\n1,2\n")
    assert read_input(path) == b"x,y\n1,2\n"
    assert read_text(path) == "x,y\n1,2\n"


def test_a_missing_file_or_dangling_link_is_file_not_found(tmp_path):
    with pytest.raises(FileNotFoundError, match="robot file .*nope.toml does not exist"):
        read_input(tmp_path / "nope.toml", "robot file")
    (tmp_path / "link").symlink_to(tmp_path / "gone")
    with pytest.raises(FileNotFoundError, match="symbolic link to a missing file"):
        read_input(tmp_path / "link")


def test_special_files_are_refused_before_any_read(tmp_path):
    fifo = tmp_path / "fifo.csv"
    os.mkfifo(fifo)  # no writer: a blocking open or read would hang here
    with pytest.raises(InputFileError, match=r"fifo.csv: is a FIFO \(named pipe\), not a dataset file"):
        read_input(fifo, "dataset file")
    with pytest.raises(InputFileError, match="/dev/zero: is a character device"):
        read_input("/dev/zero")
    with pytest.raises(InputFileError, match="is a directory, not a sidecar"):
        read_input(tmp_path, "sidecar")
    path = tmp_path / "s.sock"
    server = socket.socket(socket.AF_UNIX)
    try:
        server.bind(str(path))
        with pytest.raises(InputFileError, match="is a socket"):
            read_input(path)
    finally:
        server.close()


def test_the_size_limit_is_counted_while_reading_not_taken_from_st_size(tmp_path):
    path = tmp_path / "big.csv"
    path.write_bytes(b"x" * 1001)
    assert read_input(path, limit=1001) == b"x" * 1001
    with pytest.raises(InputFileError, match=r"longer than the 1,000 bytes limit of a dataset file \(SOME.LIMIT\)"):
        read_input(path, "dataset file", limit=1000, limit_name="SOME.LIMIT")
    status = Path("/proc/self/status")  # a regular file whose st_size is 0
    if status.exists() and status.stat().st_size == 0:
        assert read_input(status, limit=100_000)
        with pytest.raises(InputFileError, match="longer than"):
            read_input(status, limit=10)


def test_the_file_is_opened_once(tmp_path, monkeypatch):
    path = tmp_path / "a.csv"
    path.write_bytes(b"abc")
    opened = []
    real = os.open
    monkeypatch.setattr(files.os, "open", lambda p, *a, **k: opened.append(os.fspath(p)) or real(p, *a, **k))
    read_input(path)
    assert opened == [str(path)]


def test_bad_encoding_is_named(tmp_path):
    path = tmp_path / "r.toml"
    path.write_bytes(b"name = \"\xff\"\n")
    with pytest.raises(InputFileError, match=r"r.toml: robot file is not UTF-8 text"):
        read_text(path, "robot file")


# ---------------------------------------------------------------- writing


@pytest.mark.parametrize("mask", [0o022, 0o077, 0o002])
def test_atomic_write_gives_the_mode_of_any_new_file(tmp_path, umask, mask):
    umask(mask)
    atomic_write(tmp_path / "a.txt", "text\n")
    with atomic_open(tmp_path / "b.bin", "wb") as handle:
        handle.write(b"\0")
    plain = tmp_path / "plain"
    plain.write_text("x")  # what open() gives
    for name in ("a.txt", "b.bin"):
        assert stat.S_IMODE((tmp_path / name).stat().st_mode) == stat.S_IMODE(plain.stat().st_mode) == 0o666 & ~mask


def test_atomic_write_never_touches_the_umask(tmp_path, monkeypatch):
    monkeypatch.setattr(os, "umask", lambda *_: pytest.fail("os.umask called"))
    atomic_write(tmp_path / "a.txt", b"x")
    assert (tmp_path / "a.txt").read_bytes() == b"x"


def test_a_failed_write_leaves_the_previous_file_and_no_temporary(tmp_path):
    path = tmp_path / "a.json"
    atomic_write(path, "old")
    with pytest.raises(RuntimeError):
        with atomic_open(path) as handle:
            handle.write("half of the new")
            raise RuntimeError("disk full")
    assert path.read_text() == "old" and sorted(p.name for p in tmp_path.iterdir()) == ["a.json"]
    atomic_write(path, "new\n")
    assert path.read_text() == "new\n" and sorted(p.name for p in tmp_path.iterdir()) == ["a.json"]


def test_atomic_symlink_replaces_a_link(tmp_path):
    (tmp_path / "run1").mkdir()
    (tmp_path / "run2").mkdir()
    atomic_symlink("run1", tmp_path / "latest")
    atomic_symlink("run2", tmp_path / "latest")
    assert os.readlink(tmp_path / "latest") == "run2" and len(list(tmp_path.iterdir())) == 3


# ---------------------------------------------------------------- JSON, TOML


def test_to_jsonable_round_trips_numpy_values():
    value = {"f": np.float64(0.1), "g": np.float32(0.5), "i": np.int64(7), "b": np.bool_(True),
             "a": np.arange(6.0).reshape(2, 3), "t": (np.int32(1), 2), 3: Path("x/y.csv")}
    back = json.loads(json.dumps(to_jsonable(value)))
    assert back == {"f": 0.1, "g": 0.5, "i": 7, "b": True, "a": [[0.0, 1.0, 2.0], [3.0, 4.0, 5.0]], "t": [1, 2],
                    "3": "x/y.csv"}
    assert type(back["i"]) is int and type(back["b"]) is bool


def test_numpy_inside_nested_containers_becomes_plain_python():
    value = {1: np.float64(2.5), "a": (np.arange(3), [np.int64(4)]), "b": np.array([[1.0, 2.0]])}
    out = to_jsonable(value)
    assert out == {"1": 2.5, "a": [[0, 1, 2], [4]], "b": [[1.0, 2.0]]}
    assert type(out["1"]) is float and type(out["a"][1][0]) is int
    json.dumps(out, allow_nan=False)


def test_to_jsonable_nonfinite_values():
    value = np.array([np.nan, np.inf, -np.inf, 1.0])
    assert to_jsonable(value) == [None, "inf", "-inf", 1.0]
    kept = json.loads(json.dumps(to_jsonable(value, nonfinite="keep")))
    assert math.isnan(kept[0]) and kept[1:] == [math.inf, -math.inf, 1.0]
    assert json.loads(dumps({"x": np.float64("nan")})) == {"x": None}
    with pytest.raises(ValueError, match="nonfinite"):
        to_jsonable(value, nonfinite="drop")


def test_nesting_limits_are_named(tmp_path):
    assert nesting_depth({"a": [1, {"b": []}]}) == 4 and nesting_depth(5) == 0
    ok = "[" * MAX_NESTING + "]" * MAX_NESTING
    assert nesting_depth(loads(ok, "ok.json")) == MAX_NESTING
    for depth in (MAX_NESTING + 1, 100_000):  # the second is beyond Python's recursion limit
        path = tmp_path / f"deep{depth}.json"
        path.write_text("[" * depth + "]" * depth)
        with pytest.raises(InputFileError, match=rf"deep{depth}.json: .* deeper than {MAX_NESTING} levels "
                                                 r"\(kincal.io.json.MAX_NESTING\)"):
            read_json(path, "sidecar")
        toml = tmp_path / f"deep{depth}.toml"
        toml.write_text("a = " + "[" * depth + "]" * depth + "\n")
        with pytest.raises(InputFileError, match=f"deeper than {MAX_NESTING} levels"):
            read_toml(toml)
    assert loads_toml("[a.b]\nc = 1\n", "x.toml") == {"a": {"b": {"c": 1}}}
    with pytest.raises(InputFileError, match="bad.json: not valid JSON"):
        loads("{", "bad.json")


# ---------------------------------------------------------------- CSV


def test_csv_writer_round_trips_floats(tmp_path):
    values = np.random.default_rng(1).normal(size=(5, 3)) * 1e3
    text = format_csv(["a", "b", "c"], values.tolist())
    assert text.splitlines()[0] == "a,b,c" and text.endswith("\n") and "\r" not in text
    assert np.array_equal(np.array([[float(c) for c in r] for r in list(rows(text, "t.csv"))[1:]]), values)
    write_csv(tmp_path / "t.csv", ["a", "b", "c"], values.tolist())
    assert (tmp_path / "t.csv").read_text() == text
    assert format_csv(["name"], [["with, comma"]]) == 'name\n"with, comma"\n'


def test_a_cell_over_the_field_limit_is_named():
    text = "a,b\n1,2\n3," + "4" * (MAX_FIELD_CHARS + 1) + "\n"
    with pytest.raises(InputFileError, match=rf"big.csv: line 3: a cell is longer than {MAX_FIELD_CHARS:,} characters"):
        list(rows(text, "big.csv"))


# ---------------------------------------------------------------- the output policy


def test_force_replaces_only_empty_or_marked_folders(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "ch1.tex").write_text("x")
    with pytest.raises(OutputError, match=rf"mine exists and was not written by kincal \(it has no {MARKER}\)"):
        check_output_folder(mine, force=True)
    empty = tmp_path / "empty"
    empty.mkdir()
    assert check_output_folder(empty, force=True) == empty
    write_marker(mine)
    assert is_kincal_folder(mine) and check_output_folder(mine, force=True) == mine
    (mine / MARKER).write_text("{}")  # a marker of another schema is not kincal's
    assert not is_kincal_folder(mine)


def test_staged_folders_carry_the_marker(tmp_path):
    with staged_folder(tmp_path / "out", force=False) as tmp:
        (tmp / "a.txt").write_text("a")
    marker = json.loads((tmp_path / "out" / MARKER).read_text())
    assert marker["schema"] == "kincal-output/1" and marker["made_by"].startswith("kincal ") and marker["created"]
    with staged_folder(tmp_path / "out", force=True) as tmp:  # kincal's own: replaced
        (tmp / "b.txt").write_text("b")
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == [MARKER, "b.txt"]


def test_a_failed_run_never_deletes_a_foreign_failed_folder(tmp_path):
    out, failed = tmp_path / "run", tmp_path / "run.failed"
    failed.mkdir()
    (failed / "notes.txt").write_text("mine")
    with pytest.raises(OutputError, match="run.failed exists and was not written by kincal"):
        check_failed_folder(failed)
    with pytest.raises(OutputError, match="run.failed exists and was not written by kincal"):
        with staged_folder(out, force=False, keep_failed=failed):
            pytest.fail("the block must not run")
    assert (failed / "notes.txt").read_text() == "mine" and not out.exists()
    (failed / "notes.txt").unlink()
    write_marker(failed)  # now a failed run of kincal's: replaced by the next one
    with pytest.raises(RuntimeError):
        with staged_folder(out, force=False, keep_failed=failed) as tmp:
            (tmp / "partial.txt").write_text("p")
            raise RuntimeError("notebook failed")
    assert sorted(p.name for p in failed.iterdir()) == [MARKER, "partial.txt"] and not out.exists()


def test_a_foreign_failed_folder_appearing_during_the_run_is_kept(tmp_path):
    out, failed = tmp_path / "run", tmp_path / "run.failed"
    with pytest.raises(RuntimeError):
        with staged_folder(out, force=False, keep_failed=failed):
            failed.mkdir()
            (failed / "notes.txt").write_text("mine")
            raise RuntimeError("notebook failed")
    assert sorted(p.name for p in failed.iterdir()) == ["notes.txt"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.failed"]  # the partial run is dropped


def test_a_dangling_symlink_output_is_refused(tmp_path):
    link = tmp_path / "out"
    link.symlink_to(tmp_path / "missing")
    with pytest.raises(OutputError, match="symbolic link to a missing folder"):
        check_output_folder(link, force=True)
    with pytest.raises(OutputError, match="symbolic link to a missing file"):
        check_output_file(link, force=True)


def test_one_file_outputs_replace_only_regular_files(tmp_path):
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    with pytest.raises(OutputError, match=r"fifo is a FIFO \(named pipe\); kincal replaces only regular files"):
        check_output_file(fifo, force=True)
    with pytest.raises(OutputError, match="/dev/null is a character device"):
        check_output_file("/dev/null", force=True)
    with pytest.raises(OutputError, match="is a folder"):
        check_output_file(tmp_path, force=True)
    (tmp_path / "a.urdf").write_text("old")
    with pytest.raises(OutputError, match="already exists"):
        check_output_file(tmp_path / "a.urdf", force=False)
    assert check_output_file(tmp_path / "a.urdf", force=True) == tmp_path / "a.urdf"
    assert stat.S_ISFIFO(fifo.stat().st_mode)


def test_work_folders_follow_the_policy(tmp_path, monkeypatch):
    from kincal.io.output import repository_root

    monkeypatch.chdir(tmp_path)
    for folder, reason in ((".", "current folder"), (tmp_path.parent, "current folder")):
        with pytest.raises(OutputError, match=reason):
            check_work_folder(folder, label="--cache")
    root = repository_root()
    if root is not None:
        with pytest.raises(OutputError, match="--cache .* is inside the kincal sources"):
            check_work_folder(root / "src" / "kincal" / "x", label="--cache")
    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / "a.txt").write_text("x")
    with pytest.raises(OutputError, match="--cache .*mine exists and was not written by kincal"):
        check_work_folder("mine", label="--cache")
    (tmp_path / "f").write_text("x")
    with pytest.raises(OutputError, match="--cache f is a file, not a folder"):
        check_work_folder("f", label="--cache")
    assert check_work_folder("new", label="--cache") == tmp_path / "new"


def test_refusals_are_input_errors():
    assert issubclass(OutputError, InputError) and issubclass(InputFileError, InputError)


@pytest.mark.parametrize("mask", [0o022, 0o027])
def test_staged_folders_get_the_mode_of_any_new_folder(tmp_path, umask, mask):
    umask(mask)
    with staged_folder(tmp_path / "out", force=False) as tmp:
        (tmp / "a.txt").write_text("a")
    plain = tmp_path / "plain"
    plain.mkdir()  # what mkdir gives
    assert stat.S_IMODE((tmp_path / "out").stat().st_mode) == stat.S_IMODE(plain.stat().st_mode) == 0o777 & ~mask
