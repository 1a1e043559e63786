"""Interruptions and faults never lose a result (issue 15, data loss 4; items 15).

- Fault injection in the staged-folder replacement: an exception (KeyboardInterrupt included) at
  either rename leaves the previous result in place; a process killed between the two renames
  leaves it in ``.NAME.old.*`` and the next command puts it back.
- SIGINT / SIGTERM of ``simulate``: exit 130 / 143 with a message, nothing written.
- SIGTERM / SIGKILL of ``study --jobs 2``: no worker process is left.
- SIGINT (to the process group, as Ctrl-C) / SIGTERM of the main job with ``jobs=2``, while two
  notebooks execute: no worker or kernel process is left, no output or staging folder.
"""

import json
import os
import signal
import subprocess
import sys
import time

import pytest

from _helpers_rerun import listing, tree_hash

import kincal.io.output as output
from kincal.io.output import recover_folder, replace_folder, staged_folder, write_marker


def _result(folder, text):
    """A previous result of kincal (with its marker: --force replaces only kincal's folders)."""
    folder.mkdir()
    (folder / "result.txt").write_text(text)
    write_marker(folder)


@pytest.mark.parametrize("failing_call", [1, 2])
@pytest.mark.parametrize("fault", [KeyboardInterrupt, OSError])
def test_a_fault_at_either_rename_keeps_the_previous_result(tmp_path, monkeypatch, failing_call, fault):
    out = tmp_path / "out"
    _result(out, "old")
    calls = []
    real = os.replace

    def flaky(src, dst):
        calls.append((src, dst))
        if len(calls) == failing_call:
            raise fault("injected")
        real(src, dst)

    monkeypatch.setattr(output, "_rename", flaky)
    with pytest.raises(fault):
        with staged_folder(out, force=True) as tmp:
            (tmp / "result.txt").write_text("new")
    assert (out / "result.txt").read_text() == "old"
    assert listing(tmp_path) == ["out"]  # no staging or .old folder left
    monkeypatch.setattr(output, "_rename", real)
    with staged_folder(out, force=True) as tmp:
        (tmp / "result.txt").write_text("new")
    assert (out / "result.txt").read_text() == "new" and listing(tmp_path) == ["out"]


def test_signals_are_held_between_the_two_renames(tmp_path, monkeypatch):
    """A SIGINT arriving after the first rename is delivered only once the new folder is in place."""
    out, new = tmp_path / "out", tmp_path / "new"
    _result(out, "old")
    _result(new, "new")
    real = os.replace
    calls = []

    def rename_and_signal(src, dst):
        calls.append(src)
        real(src, dst)
        if len(calls) == 1:
            os.kill(os.getpid(), signal.SIGINT)  # lands in the window between the renames

    monkeypatch.setattr(output, "_rename", rename_and_signal)
    with pytest.raises(KeyboardInterrupt):
        replace_folder(new, out)
    assert len(calls) == 2  # the second rename ran before the interrupt was delivered
    assert (out / "result.txt").read_text() == "new"
    assert listing(tmp_path) == ["out"]


def test_a_kill_between_the_renames_is_recovered_by_the_next_run(tmp_path):
    """State a SIGKILL after the first rename leaves: OUT missing, the previous result in .OUT.old.*."""
    out = tmp_path / "out"
    script = f"""
import os, pathlib, kincal.io.output as o
out = pathlib.Path({str(out)!r}); out.mkdir(); (out / "result.txt").write_text("old")
new = out.parent / "new"; new.mkdir(); (new / "result.txt").write_text("new")
real = os.replace
def die_after_first(src, dst):
    real(src, dst)
    os.kill(os.getpid(), 9)
o._rename = die_after_first
o.replace_folder(new, out)
"""
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True)
    assert proc.returncode == -9
    assert not out.exists() and any(name.startswith(".out.old.") for name in listing(tmp_path))
    assert recover_folder(out) == out
    assert (out / "result.txt").read_text() == "old"
    assert sorted(listing(tmp_path)) == ["new", "out"]


def _start(args, cwd):
    return subprocess.Popen([sys.executable, "-m", "kincal", *args], cwd=cwd, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)


@pytest.mark.parametrize("signum, code, word", [(signal.SIGINT, 130, "interrupted"),
                                                (signal.SIGTERM, 143, "terminated")])
def test_simulate_stopped_by_a_signal_writes_nothing(tmp_path, signum, code, word):
    (tmp_path / "camp").mkdir()
    (tmp_path / "camp" / "old.txt").write_text("previous campaign")
    write_marker(tmp_path / "camp")  # a previous campaign of kincal's
    before = tree_hash(tmp_path)
    proc = _start(["simulate", "rs10n", "--n-identification", "99000", "--n-validation", "1", "--seed", "1",
                   "--out", "camp", "--force"], tmp_path)
    time.sleep(4)  # well inside the ~1 min simulation
    proc.send_signal(signum)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == code, err
    assert word in err and "Traceback" not in err
    assert tree_hash(tmp_path) == before  # the previous campaign untouched, no staging folder left


def _children(pid):
    import psutil

    try:
        return psutil.Process(pid).children(recursive=True)
    except psutil.NoSuchProcess:
        return []


def _wait_gone(processes, timeout):
    import psutil

    _, alive = psutil.wait_procs(processes, timeout=timeout)
    return [p for p in alive if p.is_running() and p.status() != psutil.STATUS_ZOMBIE]


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGKILL])
def test_a_stopped_study_leaves_no_worker_process(tmp_path, signum):
    pytest.importorskip("psutil")
    proc = _start(["study", "--size", "ci", "--jobs", "2", "--cache", "cache", "--out", "out"], tmp_path)
    deadline = time.time() + 120
    workers = []
    while time.time() < deadline and len(workers) < 2:
        time.sleep(0.5)
        workers = _children(proc.pid)
    assert len(workers) >= 2, "the study never started its workers"
    time.sleep(1)
    workers = _children(proc.pid)
    proc.send_signal(signum)
    _, err = proc.communicate(timeout=60)
    if signum == signal.SIGTERM:
        assert proc.returncode == 143 and "terminated" in err and "Traceback" not in err, err
    else:
        assert proc.returncode == -9
    left = _wait_gone(workers, timeout=15)
    assert left == [], f"processes left after {signal.Signals(signum).name}: {left}"
    assert not (tmp_path / "out").exists()
    assert not [n for n in listing(tmp_path) if n.startswith(".out.")]


_SLOW_NOTEBOOK_JOB = """
import signal, sys
from kincal.errors import Terminated

def terminate(*_):
    raise Terminated

signal.signal(signal.SIGTERM, terminate)
from kincal.pipeline.run import reproduce
try:
    reproduce(sys.argv[1], notebooks_dir=sys.argv[2], book=False, jobs=int(sys.argv[3]), quiet=True)
except KeyboardInterrupt as exc:
    print("terminated" if isinstance(exc, Terminated) else "interrupted", file=sys.stderr)
    sys.exit(143 if isinstance(exc, Terminated) else 130)
"""


def _slow_notebook(path):
    cells = ['output_dir = "scratch"',
             "import pathlib, time\npathlib.Path(output_dir, 'started').write_text('')\ntime.sleep(300)"]
    path.write_text(json.dumps({
        "cells": [{"cell_type": "code", "id": f"c{i}", "metadata": {"tags": ["parameters"]} if i == 0 else {},
                   "source": src, "outputs": [], "execution_count": None} for i, src in enumerate(cells)],
        "metadata": {"kernelspec": {"name": "python3", "display_name": "Python 3", "language": "python"}},
        "nbformat": 4, "nbformat_minor": 5}))


@pytest.mark.parametrize("signum, code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_a_stopped_parallel_main_job_leaves_no_process_and_no_output(tmp_path, signum, code):
    pytest.importorskip("psutil")
    notebooks = tmp_path / "notebooks"
    notebooks.mkdir()
    for name in ("01_slow", "02_slow", "03_slow"):
        _slow_notebook(notebooks / f"{name}.ipynb")
    runs = tmp_path / "runs"
    runs.mkdir()
    proc = subprocess.Popen([sys.executable, "-c", _SLOW_NOTEBOOK_JOB, str(runs / "out"), str(notebooks), "2"],
                            cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    deadline = time.time() + 180
    while time.time() < deadline and len(list(runs.glob(".out.partial.*/results/*/started"))) < 2:
        assert proc.poll() is None, proc.communicate()
        time.sleep(0.5)
    assert len(list(runs.glob(".out.partial.*/results/*/started"))) == 2, "two notebooks never ran at once"
    processes = _children(proc.pid)  # the two workers and their kernels
    assert len(processes) >= 4, processes
    if signum == signal.SIGINT:
        os.killpg(proc.pid, signal.SIGINT)  # what Ctrl-C in a terminal does: the whole foreground group
    else:
        proc.send_signal(signal.SIGTERM)  # the main process only
    _, err = proc.communicate(timeout=90)
    assert proc.returncode == code, err
    assert "Traceback" not in err, err
    left = _wait_gone(processes, timeout=15)
    assert left == [], f"processes left after {signal.Signals(signum).name}: {left}"
    assert listing(runs) == []  # no output, no staging folder, no .failed
