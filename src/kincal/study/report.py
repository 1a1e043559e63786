"""Run a sized study and write its tables and figures (used by ``kincal study`` and notebook 06)."""

from __future__ import annotations

import contextlib
import json
import logging
import os
import time
from datetime import datetime, timezone
from pathlib import Path

import pandas as pd

from kincal import __version__
from kincal.io.files import atomic_write
from kincal.study import claims, summary
from kincal.study.design import SIZES, all_trials, design, run_design
from kincal.study.fingerprint import code_fingerprint
from kincal.study.engine import worker_environment

logger = logging.getLogger(__name__)

#: Dask configuration for the study's workers, so that a trial costs what it costs in loky's workers
#: (``environment.md`` gives the measurements): glibc's own malloc (no ``MALLOC_TRIM_THRESHOLD_``), no
#: statistical profiler, fewer wake-ups of the worker's event loop.
DASK_WORKER_CONFIG = {"distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_": None,
                      "distributed.worker.profile.enabled": False, "distributed.admin.tick.interval": "1s",
                      "distributed.worker.memory.monitor-interval": "1s",
                      "distributed.admin.system-monitor.interval": "5s"}


def local_cluster(workers: int):
    """A local Dask cluster of ``workers`` single-threaded processes set up for the study's trials.

    Each worker gets its share of the cores for numba's and the BLAS' threads
    (:func:`~kincal.study.engine.worker_environment`) and :data:`DASK_WORKER_CONFIG`.

    Returns
    -------
    distributed.LocalCluster
        Started; the caller closes it.
    """
    import dask.config
    from distributed import LocalCluster

    with dask.config.set(DASK_WORKER_CONFIG):
        return LocalCluster(n_workers=int(workers), threads_per_worker=1, processes=True, dashboard_address=None,
                            env=worker_environment(int(workers)))


def run_sized_study(size: str = "ci", *, cache_dir, n_jobs: int = 1, base_seed: int = 0, dask_scheduler=None,
                    dask_local: int | None = None, progress_every: int = 20, progress_stream=None, **overrides) -> dict:
    """Run (or load) the ``size`` study, locally with joblib or on a Dask cluster.

    Parameters
    ----------
    size : {"ci", "book", "full"}
    cache_dir : path
        Per-trial cache (reruns resume from it).
    n_jobs : int
        joblib workers locally (-1: all cores).
    base_seed : int
    dask_scheduler : str, optional
        Address of a running Dask scheduler (``tcp://host:8786``): the trials
        run on its workers through ``joblib.parallel_backend("dask")``.
    dask_local : int, optional
        Start a local Dask cluster with this many single-threaded worker
        processes instead (:func:`local_cluster`; a remote cluster's workers are set up by whoever
        starts them: chapter 6 says how).
    progress_every : int
    progress_stream : file or False, optional
    **overrides
        :func:`kincal.study.design.settings` overrides (``seeds``, ``noises``...).

    Returns
    -------
    dict
        The sub-study frames (:func:`~kincal.study.design.run_design`) and
        ``"timing"``: wall time [s], summed trial time [s], trials, workers,
        backend, kincal version, end time (UTC, ISO 8601), ``code``: the code
        fingerprint of each method's trials when the run started
        (:func:`~kincal.study.fingerprint.code_fingerprint`), and the machine's
        load average (1, 5, 15 min) at the end.
    """
    sub_studies = design(size, base_seed=base_seed, **overrides)
    code = {method: code_fingerprint(method) for method in sorted({s.method for s in all_trials(sub_studies)})}
    start = time.perf_counter()
    options = dict(cache_dir=cache_dir, progress_every=progress_every, progress_stream=progress_stream)
    if dask_scheduler is not None and dask_local is not None:
        raise ValueError("give either a Dask scheduler address or a local Dask cluster size, not both")
    if dask_scheduler is not None or dask_local is not None:
        from distributed import Client
        from joblib import parallel_backend

        if dask_local is not None:
            logger.info("starting a local Dask cluster of %d worker processes", int(dask_local))
        else:
            logger.info("connecting to the Dask scheduler at %s", dask_scheduler)
        with (local_cluster(dask_local) if dask_local is not None else contextlib.nullcontext()) as cluster, \
                Client(cluster or dask_scheduler) as client, parallel_backend("dask"):
            workers = len(client.scheduler_info()["workers"])
            logger.info("%d Dask workers", workers)
            out = run_design(sub_studies, n_jobs=-1, **options)
        backend = f"dask ({dask_scheduler or 'local cluster'})"
    else:
        workers = os.cpu_count() if n_jobs == -1 else int(n_jobs)
        out = run_design(sub_studies, n_jobs=n_jobs, **options)
        backend = "joblib loky" if n_jobs != 1 else "sequential"
    wall = time.perf_counter() - start
    frame = out["all"]
    out["timing"] = {"size": size, "wall_s": wall, "trial_time_s": float(frame["trial_time_s"].sum()),
                     "trials": int(len(frame)), "workers": workers, "backend": backend, "kincal": __version__,
                     "finished": datetime.now(timezone.utc).isoformat(timespec="seconds"), "code": code,
                     "load_average": list(os.getloadavg())}
    return out


def _csv_ready(frame):
    frame = frame.copy()
    for name in frame.columns:
        if frame[name].map(lambda v: isinstance(v, tuple)).any():
            frame[name] = frame[name].map(lambda v: "; ".join(map(str, v)) if isinstance(v, tuple) else v)
    return frame


def write_outputs(results: dict, out) -> dict:
    """Tables (CSV and Markdown-free JSON) and figures of a study run into ``out``.

    Writes ``trials.csv`` (every trial), ``floor_ratio.csv``, ``failures.csv``,
    ``run_time.csv``, ``poses.csv``, ``claims.csv``, ``table1.csv``,
    ``timing.json`` and the figures ``floor_ratio``, ``run_time``,
    ``pose_counts`` (png, svg); keeps the claims table in ``results["claims"]``.
    Returns ``{name: path}``.
    """
    import matplotlib.pyplot as plt

    from kincal.plotting import save_figure
    from kincal.plotting import study as splot

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    main, poses, start = results["main"], results.get("poses"), results.get("start")
    tables = {
        "trials": _csv_ready(results["all"]),
        "floor_ratio": summary.ratio_table(main),
        "failures": summary.failure_table(results["all"]),
        "run_time": summary.runtime_table(results["all"]),
        "claims": claims.claims_table(results),
        "table1": claims.table1(main, start),
    }
    if poses is not None and len(poses):
        tables["poses"] = summary.pose_table(poses)
    results["claims"] = tables["claims"]
    written = {name: atomic_write(out / f"{name}.csv", table.to_csv(index=name not in ("trials", "claims"),
                                                                   lineterminator="\n"))
               for name, table in tables.items()}
    if "timing" in results:
        written["timing"] = atomic_write(out / "timing.json", json.dumps(results["timing"], indent=2) + "\n")
    figures = {"floor_ratio": splot.plot_floor_ratios(main), "run_time": splot.plot_run_times(results["all"])}
    if poses is not None and len(poses):
        figures["pose_counts"] = splot.plot_pose_counts(poses)
    for name, fig in figures.items():
        written[f"figure_{name}"] = save_figure(fig, out / name)[0]
        plt.close(fig)
    return written


def full_size_comparison(claims_table, folder) -> dict:
    """This run's verdicts beside those of the full size, as ``kincal study --size full`` wrote them.

    Parameters
    ----------
    claims_table : pandas.DataFrame
        :func:`kincal.study.claims.claims_table` of this run.
    folder : path
        Holds the ``claims.csv`` and ``timing.json`` of a full-size run (its ``--out`` folder;
        chapter 6 takes it as ``full_size_dir``).

    Returns
    -------
    dict
        ``table`` (claim, verdict here, verdict at full size, whether they agree), ``differ`` (the
        claims whose verdicts differ), ``timing`` (the full run's ``timing.json``) and ``changed``:
        the methods whose code fingerprint is no longer the one the full run recorded (its
        verdicts may then be stale).
    """
    folder = Path(folder)
    full = pd.read_csv(folder / "claims.csv")
    timing = json.loads((folder / "timing.json").read_text(encoding="utf-8"))
    table = pd.DataFrame({"claim": claims_table["claim"], "this run": claims_table["verdict"]})
    table = table.merge(full[["claim", "verdict"]].rename(columns={"verdict": "full size"}), on="claim", how="left")
    table["same"] = table["this run"] == table["full size"]
    changed = [method for method, code in timing.get("code", {}).items() if code_fingerprint(method) != code]
    return {"table": table, "differ": table.loc[~table["same"], "claim"].tolist(), "timing": timing,
            "changed": changed}


def validate_notebook_parameters(**parameters) -> None:
    """The study size of ``notebooks/06_monte_carlo`` (its other bounds: :func:`kincal.pipeline.parameters.monte_carlo`)."""
    size = parameters.get("size", "ci")
    if size not in SIZES:
        raise ValueError(f"size must be one of {', '.join(SIZES)}, got {size!r}")
