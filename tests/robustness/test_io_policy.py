"""The I/O policy from the command line (issue 23): ``--force`` replaces only kincal's outputs, every
written path follows the output policy, one-file outputs replace only regular files, inputs are read
once and special files are refused before any read.

Commands run as a user runs them (a subprocess from a scratch folder, with a timeout so that a hang
fails the test instead of blocking the suite); each case checks the exit code, the culprit named in
the message, no traceback, and that nothing the user had was touched.
"""

from __future__ import annotations

import json
import os
import signal
import stat

import numpy as np
import pytest

from _helpers_rerun import REPO, assert_clean_error, kincal, listing, tree_hash
from _scratch import work  # noqa: F401  (work: the fixture)

import kincal.io.files as files
from kincal.formats.dataset import read_dataset, sidecar_path
from kincal.model.dataset import DatasetError
from kincal.formats.importing import ImportFileError, import_measurements, read_mapping
from kincal.io.output import MARKER
from kincal.formats.targets import TargetsError, read_targets


@pytest.fixture
def deadline():
    """Fail (instead of hanging) if the test's own reads block for more than 20 s."""
    def expired(signum, frame):
        raise TimeoutError("the read blocked: a special file was opened or read")

    previous = signal.signal(signal.SIGALRM, expired)
    signal.alarm(20)
    yield
    signal.alarm(0)
    signal.signal(signal.SIGALRM, previous)


# ---------------------------------------------------------------- --force and kincal's own folders


def test_force_does_not_erase_a_user_folder(tmp_path):
    """Issue 23's case: ``--out mywork --force`` where mywork holds a thesis."""
    (tmp_path / "mywork" / "thesis").mkdir(parents=True)
    (tmp_path / "mywork" / "thesis" / "ch1.tex").write_text("x\n")
    before = tree_hash(tmp_path)
    proc = kincal("simulate", "rs10n", "--seed", "1", "--out", "mywork", "--force", cwd=tmp_path)
    assert_clean_error(proc, 2, "mywork", "was not written by kincal", MARKER)
    assert tree_hash(tmp_path) == before and listing(tmp_path) == ["mywork"]


def test_force_replaces_a_folder_kincal_wrote(tmp_path):
    args = ["simulate", "rs10n", "--n-identification", "8", "--n-validation", "2", "--out", "camp"]
    assert kincal(*args, "--seed", "1", cwd=tmp_path).returncode == 0
    marker = json.loads((tmp_path / "camp" / MARKER).read_text())
    assert marker["made_by"].startswith("kincal ") and "simulate" in marker["command"]
    (tmp_path / "camp" / "my-notes.txt").write_text("kincal made this folder: --force may replace it")
    proc = kincal(*args, "--seed", "2", "--force", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert not (tmp_path / "camp" / "my-notes.txt").exists() and listing(tmp_path) == ["camp"]


def test_a_dangling_symlink_out_fails_before_computing(tmp_path):
    (tmp_path / "out").symlink_to(tmp_path / "elsewhere" / "gone")
    proc = kincal("simulate", "rs10n", "--seed", "1", "--n-identification", "99000", "--out", "out", cwd=tmp_path,
                  timeout=60)  # refused at once: 99,000 poses would take a minute
    assert_clean_error(proc, 2, "out", "symbolic link to a missing folder")
    assert listing(tmp_path) == ["out"] and not (tmp_path / "elsewhere").exists()


def test_a_failed_run_keeps_a_foreign_failed_folder(tmp_path):
    """``run-notebook --out OUT`` never deletes an ``OUT.failed`` it did not make (refused before running)."""
    (tmp_path / "r.failed").mkdir()
    (tmp_path / "r.failed" / "analysis.txt").write_text("mine")
    before = tree_hash(tmp_path)
    proc = kincal("run-notebook", "04_rs10n_experiments", "--out", "r", cwd=tmp_path)
    assert_clean_error(proc, 2, "r.failed", "was not written by kincal")
    assert tree_hash(tmp_path) == before and listing(tmp_path) == ["r.failed"]


# ---------------------------------------------------------------- every written path: caches, *_dir parameters


@pytest.mark.parametrize("cache, culprit", [
    ("src/kincal/x", "inside the kincal sources"),
    (".", "is the current folder"),
    ("mine", "was not written by kincal"),
    ("notes.txt", "is a file, not a folder"),
])
def test_study_cache_follows_the_output_policy(tmp_path, cache, culprit):
    here = tmp_path / "here"
    (here / "mine").mkdir(parents=True)
    (here / "mine" / "paper.tex").write_text("x")
    (here / "notes.txt").write_text("x")
    cwd = REPO if cache.startswith("src/") else here
    before = tree_hash(tmp_path)
    proc = kincal("study", "--size", "ci", "--cache", cache, "--out", str(tmp_path / "S"), cwd=cwd)
    assert_clean_error(proc, 2, "--cache", culprit)
    assert tree_hash(tmp_path) == before and not (REPO / "src" / "kincal" / "x").exists()


@pytest.mark.parametrize("value, culprit", [("notebooks/x", "is inside the"),  # the notebooks: an input and a source
                                            (".", "is the current folder")])
def test_a_cache_dir_parameter_follows_the_output_policy(tmp_path, value, culprit):
    (tmp_path / "here").mkdir()
    cwd = REPO if value.startswith("notebooks") else tmp_path / "here"
    proc = kincal("run-notebook", "06_monte_carlo", "-p", "cache_dir", value, "--out", str(tmp_path / "r"), cwd=cwd)
    assert_clean_error(proc, 2, "cache_dir", culprit)
    assert listing(tmp_path) == ["here"] and listing(tmp_path / "here") == []
    assert not (REPO / "notebooks" / "x").exists()


def test_the_study_cache_carries_the_marker(tmp_path):
    from kincal.study.engine import TrialCache

    cache = TrialCache(tmp_path / "cache")
    assert (tmp_path / "cache" / MARKER).is_file() and len(cache) == 0  # the marker is not a trial record


# ---------------------------------------------------------------- one-file outputs


def test_export_never_replaces_a_fifo(tmp_path):
    os.mkfifo(tmp_path / "pipe")
    proc = kincal("export", "rs10n", "--out", "pipe", "--force", cwd=tmp_path, timeout=60)
    assert_clean_error(proc, 2, "pipe", "FIFO", "only regular files")
    assert stat.S_ISFIFO((tmp_path / "pipe").stat().st_mode)
    proc = kincal("export", "rs10n", "--out", "/dev/null", "--force", cwd=tmp_path, timeout=60)
    assert_clean_error(proc, 2, "/dev/null", "character device")
    assert stat.S_ISCHR(os.stat("/dev/null").st_mode)


# ---------------------------------------------------------------- inputs: special files, read once


@pytest.mark.parametrize("kind", ["fifo", "directory", "/dev/zero"])
def test_a_special_measurement_file_is_refused_before_reading(work, kind):
    path = {"fifo": "meas.csv", "directory": "meas.csv", "/dev/zero": "/dev/zero"}[kind]
    if kind == "fifo":
        os.mkfifo(work / path)
    elif kind == "directory":
        (work / path).mkdir()
    words = {"fifo": "FIFO", "directory": "directory", "/dev/zero": "character device"}[kind]
    proc = kincal("calibrate", "ur5.toml", path, "--out", "out", "-q", cwd=work, timeout=60)
    assert_clean_error(proc, 2, path, words)
    assert not (work / "out").exists()


def test_special_sidecars_targets_and_imports_are_refused(work, deadline):
    (work / "identification.meta.json").unlink()
    os.mkfifo(work / "identification.meta.json")
    with pytest.raises(DatasetError, match="identification.meta.json: is a FIFO"):
        read_dataset(work / "identification.csv", n_parameters=0)
    os.mkfifo(work / "targets.csv")
    with pytest.raises(TargetsError, match="targets.csv: is a FIFO"):
        read_targets(work / "targets.csv")
    os.mkfifo(work / "map.toml")
    with pytest.raises(ImportFileError, match="map.toml: is a FIFO"):
        read_mapping(work / "map.toml")
    (work / "good.toml").write_text('schema = "kincal-import/1"\n[joints]\ncolumns = ["a","b","c","d","e","f"]\n'
                                    'unit = "deg"\n[position]\ncolumns = ["x","y","z"]\n')
    with pytest.raises(ImportFileError, match="/dev/zero: is a character device"):
        import_measurements("/dev/zero", read_mapping(work / "good.toml"), robot="ur5")


def test_a_file_rewritten_while_read_gives_the_first_content(work, monkeypatch):
    """The dataset is opened once: a rewrite after that open changes nothing that was read."""
    path = work / "identification.csv"
    sidecar_path(path).unlink()
    original = read_dataset(path, "ur5")
    opened = []
    real_open, real_read = os.open, os.read
    monkeypatch.setattr(files.os, "open", lambda p, *a, **k: opened.append(os.fspath(p)) or real_open(p, *a, **k))

    def read_then_rewrite(fd, n):
        chunk = real_read(fd, n)
        if not chunk:  # the whole file is read: a writer replaces its rows now
            text = path.read_text()
            head, _, body = text.partition("\n")
            path.write_text(head + "\n" + body.replace("1", "9"))
        return chunk

    monkeypatch.setattr(files.os, "read", read_then_rewrite)
    again = read_dataset(path, "ur5")
    assert opened.count(str(path)) == 1
    assert np.array_equal(again.joints, original.joints) and np.array_equal(again.positions, original.positions)
    assert path.read_text() != "" and "9" in path.read_text()


# ---------------------------------------------------------------- bad text: CR-only, blank, long cells, deep nesting


@pytest.mark.parametrize("content, words", [
    (b"\r\r\r", ["empty file"]),
    (b"   \n \t \n", ["empty file"]),
    (b"q1_deg,q2_deg,q3_deg,q4_deg,q5_deg,q6_deg,x_mm,y_mm,z_mm\r1,2,3,4,5,6,7,8,9\r", ["bare carriage return"]),
    (("q1_deg,q2_deg,q3_deg,q4_deg,q5_deg,q6_deg,x_mm,y_mm,z_mm\n1,1,1,1,1,1,1,1," + "1" * 200_000 + "\n").encode(),
     ["line 2", "131,072 characters", "MAX_FIELD_CHARS"]),
    (('q1_deg,q2_deg,q3_deg,q4_deg,q5_deg,q6_deg,x_mm,y_mm,z_mm\n"' + "1" * 200_000 + '",1,1,1,1,1,1,1,1\n').encode(),
     ["line 2", "131,072 characters"]),
])
def test_malformed_text_is_a_named_input_error(work, content, words):
    (work / "bad.csv").write_bytes(content)
    proc = kincal("calibrate", "ur5.toml", "bad.csv", "--out", "out", "-q", cwd=work, timeout=120)
    assert_clean_error(proc, 2, "bad.csv", *words)


def test_a_deeply_nested_sidecar_is_a_named_input_error(work):
    (work / "identification.meta.json").write_text("[" * 100_000 + "]" * 100_000)
    proc = kincal("calibrate", "ur5.toml", "identification.csv", "--out", "out", "-q", cwd=work, timeout=120)
    assert_clean_error(proc, 2, "identification.meta.json", "deeper than", "MAX_NESTING")


# ---------------------------------------------------------------- files get the umask's mode


def test_written_files_respect_the_umask(tmp_path, monkeypatch):
    from kincal.cli import main

    monkeypatch.chdir(tmp_path)
    previous = os.umask(0o027)
    try:
        assert main(["-q", "simulate", "rs10n", "--n-identification", "8", "--n-validation", "2", "--seed", "1",
                     "--out", "camp"]) == 0
    finally:
        os.umask(previous)
    modes = {p.name: stat.S_IMODE(p.stat().st_mode) for p in (tmp_path / "camp").iterdir()}
    assert set(modes.values()) == {0o640}, modes
