"""The study on Dask: a local cluster and a real ``dask scheduler`` / ``dask worker`` pair give the local results.

The records are compared exactly: a trial depends on its specification only (its seeds derive
from it), so the backend and the number of workers may change the timings and nothing else.
"""

import json
import os
import signal
import subprocess
import sys
import time

import dask.config
import pandas as pd
import pytest

from kincal.study import run_study, trial, without_timings
from kincal.study.report import DASK_WORKER_CONFIG, local_cluster, run_sized_study

distributed = pytest.importorskip("distributed")

#: The Dask configuration of a cluster's workers that chapter 6 ("Running the full study") gives.
WORKER_CONFIG = """\
distributed:
  nanny:
    pre-spawn-environ:
      MALLOC_TRIM_THRESHOLD_: null
  worker:
    profile:
      enabled: false
    memory:
      monitor-interval: 1s
  admin:
    tick:
      interval: 1s
    system-monitor:
      interval: 5s
"""


def _worker_setup(client) -> set:
    """What each worker of ``client`` runs with: its MALLOC_TRIM_THRESHOLD_ and the DASK_WORKER_CONFIG values."""
    env = client.run(os.getenv, "MALLOC_TRIM_THRESHOLD_")
    settings = {key: client.run(dask.config.get, key) for key in DASK_WORKER_CONFIG if "pre-spawn" not in key}
    return {(env[w], *(str(settings[key][w]) for key in sorted(settings))) for w in env}


def _expected_setup() -> set:
    return {(None, *(str(value) for key, value in sorted(DASK_WORKER_CONFIG.items()) if "pre-spawn" not in key))}


#: A tiny study with every sub-study: 6 main trials, 2 pose-sweep trials (the one with 12 poses is a main
#: trial), 2 perturbed starts (ekf, lm): 9 distinct trials of cheap methods on few poses.
TINY = dict(seeds=1, pose_seeds=1, start_seeds=1, noises=("gaussian", "student-t"), truths=("realistic",),
            methods=("lse", "ekf", "lm"), pose_methods=("lse",), pose_counts=(8, 12), n_identification=12,
            n_validation=6)


def test_loky_and_a_two_worker_local_cluster_give_the_local_results():
    from joblib import parallel_backend

    specs = [trial(noise, "realistic", label, seed=0, n_identification=12, n_validation=6)
             for noise in ("gaussian", "student-t", "tracker") for label in ("lse", "ekf")]
    local = without_timings(run_study(specs, n_jobs=1, progress_stream=False))
    loky = without_timings(run_study(specs, n_jobs=2, progress_stream=False))
    pd.testing.assert_frame_equal(loky, local, check_exact=True)
    with local_cluster(2) as cluster, distributed.Client(cluster) as client:
        with parallel_backend("dask"):
            dask = without_timings(run_study(specs, n_jobs=-1, progress_stream=False))
        workers = client.run(os.getpid)
    assert len(workers) == 2
    pd.testing.assert_frame_equal(dask, local, check_exact=True)


def test_the_study_workers_run_with_glibcs_malloc_and_no_profiler(monkeypatch):
    """The study's cluster: no MALLOC_TRIM_THRESHOLD_ (16 % slower trials), no profiler (20 %), fewer wake-ups.

    A cluster started with Dask's defaults is checked too, to show that the test tells them apart
    (its nanny sets the variable in this process as well).
    """
    monkeypatch.delenv("MALLOC_TRIM_THRESHOLD_", raising=False)
    with local_cluster(1) as cluster, distributed.Client(cluster) as client:
        assert _worker_setup(client) == _expected_setup()
    with (distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=True,
                                   dashboard_address=None) as dask_default,
          distributed.Client(dask_default) as client):
        default = _worker_setup(client)
    assert len(default) == 1 and default != _expected_setup()
    assert next(iter(default))[0] == "65536"
    monkeypatch.delenv("MALLOC_TRIM_THRESHOLD_", raising=False)  # the default nanny set it here too


def _scheduler_address(path, processes, timeout=60.0) -> str:
    """The address the scheduler wrote to its scheduler file (it writes it once it listens)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if any(p.poll() is not None for p in processes):
            raise RuntimeError("the dask scheduler exited before it listened")
        try:
            return json.loads(path.read_text())["address"]
        except (OSError, ValueError, KeyError):  # not written yet, or half written
            time.sleep(0.2)
    raise TimeoutError("the dask scheduler wrote no scheduler file")


@pytest.fixture
def dask_scheduler(tmp_path):
    """A real ``dask scheduler`` and one single-threaded ``dask worker``, as subprocesses; stopped afterwards.

    The worker reads the Dask configuration chapter 6 gives for the study's workers (``DASK_CONFIG``).

    Each runs in its own session, so the whole group (the worker's nanny and its worker process)
    is terminated, then killed if it lingers, whether the test passed or failed.
    """
    processes = []
    log = open(tmp_path / "dask.log", "w")
    (tmp_path / "dask-config").mkdir()
    (tmp_path / "dask-config" / "kincal-workers.yaml").write_text(WORKER_CONFIG)
    env = {key: value for key, value in os.environ.items() if key != "MALLOC_TRIM_THRESHOLD_"}
    env["DASK_CONFIG"] = str(tmp_path / "dask-config")

    def start(*args):
        processes.append(subprocess.Popen([sys.executable, "-m", *args], stdout=log, stderr=subprocess.STDOUT,
                                          cwd=tmp_path, start_new_session=True, env=env))

    try:
        start("distributed.cli.dask_scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
              "--scheduler-file", "scheduler.json")
        address = _scheduler_address(tmp_path / "scheduler.json", processes)
        start("distributed.cli.dask_worker", address, "--nworkers", "1", "--nthreads", "1", "--no-dashboard")
        with distributed.Client(address, timeout=60) as client:
            client.wait_for_workers(1, timeout=60)
            assert _worker_setup(client) == _expected_setup()
        yield address
    finally:
        for process in reversed(processes):  # the worker first: it leaves the scheduler cleanly
            for sig, wait in ((signal.SIGTERM, 20), (signal.SIGKILL, 10)):
                try:
                    os.killpg(process.pid, sig)
                    process.wait(timeout=wait)
                    break
                except ProcessLookupError:
                    break
                except subprocess.TimeoutExpired:
                    continue
        log.close()


def test_a_dask_scheduler_run_gives_the_local_results(tmp_path, dask_scheduler):
    local = run_sized_study("ci", cache_dir=tmp_path / "local", progress_stream=False, **TINY)
    remote = run_sized_study("ci", cache_dir=tmp_path / "remote", dask_scheduler=dask_scheduler,
                             progress_stream=False, **TINY)
    assert remote["timing"]["workers"] == 1
    assert remote["timing"]["backend"] == f"dask ({dask_scheduler})"
    assert remote["timing"]["trials"] == local["timing"]["trials"] == 9
    assert (remote["all"]["status"] == "ok").all(), remote["all"]["error"].tolist()
    for name in ("main", "poses", "start"):
        pd.testing.assert_frame_equal(without_timings(remote[name]), without_timings(local[name]), check_exact=True)
