import os
import subprocess
import sys

import pytest

from kincal.io.output import MARKER, OutputError, check_output_folder, remove_stale_partials, staged_folder


def _names(folder):
    """The files of an output folder but its kincal marker (which every output folder carries)."""
    assert (folder / MARKER).is_file(), f"{folder} has no {MARKER}"
    return sorted(p.name for p in folder.iterdir() if p.name != MARKER)


def test_staged_folder_appears_only_when_complete(tmp_path):
    out = tmp_path / "result"
    with staged_folder(out, force=False) as tmp:
        (tmp / "a.txt").write_text("a")
        assert not out.exists() and tmp.parent == tmp_path
    assert _names(out) == ["a.txt"]
    assert oct(out.stat().st_mode & 0o777) == "0o755"
    with pytest.raises(OutputError, match="already exists"):
        with staged_folder(out, force=False):
            pass
    with pytest.raises(RuntimeError):
        with staged_folder(out, force=True) as tmp:
            (tmp / "b.txt").write_text("b")
            raise RuntimeError("boom")
    assert _names(out) == ["a.txt"]
    with staged_folder(out, force=True) as tmp:
        (tmp / "b.txt").write_text("b")
    assert _names(out) == ["b.txt"]
    assert [p.name for p in tmp_path.iterdir()] == ["result"]


def test_stale_partials_of_dead_processes_are_removed_only(tmp_path):
    out = tmp_path / "result"
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    pid_dead = int(dead.stdout)
    stale = tmp_path / ".result.partial.dead"
    live = tmp_path / ".result.partial.live"
    foreign = tmp_path / ".result.partial.foreign"
    for folder, pid in ((stale, pid_dead), (live, os.getppid()), (foreign, None)):
        folder.mkdir()
        if pid is not None:
            (folder / ".kincal-pid").write_text(f"{pid}\n")
    assert remove_stale_partials(out) == [stale]
    assert live.exists() and foreign.exists() and not stale.exists()


def test_output_folder_checks(tmp_path):
    (tmp_path / "file").write_text("x")
    with pytest.raises(OutputError, match="not a folder"):
        check_output_folder(tmp_path / "file", force=True)
    inputs = tmp_path / "inputs"
    inputs.mkdir()
    (inputs / "data.csv").write_text("x")
    with pytest.raises(OutputError, match="contains the input"):
        check_output_folder(inputs, force=True, inputs=[inputs / "data.csv"])
    with pytest.raises(OutputError, match="contains the input"):
        check_output_folder(tmp_path, force=True, inputs=[inputs / "data.csv"])
    assert check_output_folder(tmp_path / "new", force=False, inputs=[inputs / "data.csv"]) == tmp_path / "new"


def test_output_policy_refuses_sources_cwd_and_input_folders(tmp_path, monkeypatch):
    from kincal.io.output import protected_paths, repository_root

    root = repository_root()
    assert root is not None and (root / "src" / "kincal").is_dir()
    monkeypatch.chdir(tmp_path)
    for out in (root, root / "notebooks", root / "data" / "new", root / "src" / "kincal", root.parent):
        # A checkout cloned into /tmp has /tmp as root.parent, which is also a parent of the current
        # folder (tmp_path): refused for that reason first, just as rightly.
        reason = "kincal sources|current folder" if tmp_path.is_relative_to(out) else "kincal sources"
        with pytest.raises(OutputError, match=reason):
            check_output_folder(out, force=True)
    assert check_output_folder(root / "runs" / "x", force=False) == root / "runs" / "x"
    for out in (".", tmp_path, tmp_path.parent):
        with pytest.raises(OutputError, match="current folder"):
            check_output_folder(out, force=True)
    inputs = tmp_path / "inputs"
    inputs.mkdir()
    with pytest.raises(OutputError, match="inside the input folder"):
        check_output_folder(inputs / "out", force=False, inputs=[inputs])
    link = tmp_path / "link"
    link.symlink_to(inputs)
    with pytest.raises(OutputError, match="contains the input"):
        check_output_folder(link, force=True, inputs=[inputs / "x.csv"])
    assert all(p.is_absolute() for p in protected_paths())


def test_a_previous_result_left_by_a_killed_replacement_is_restored(tmp_path):
    out = tmp_path / "result"
    old = tmp_path / ".result.old.abc"
    (old / "result").mkdir(parents=True)
    (old / "result" / "a.txt").write_text("previous")
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    (old / ".kincal-pid").write_text(dead.stdout)
    with pytest.raises(OutputError, match="already exists"):  # restored, then protected as any result
        with staged_folder(out, force=False):
            pass
    assert (out / "a.txt").read_text() == "previous" and sorted(p.name for p in tmp_path.iterdir()) == ["result"]
