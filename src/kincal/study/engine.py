"""Run many trials: in parallel, on a cluster, cached, resumable.

:func:`run_study` takes a list of :class:`~kincal.study.spec.TrialSpec` and
returns one DataFrame row per trial.

Parallelism is joblib's: ``Parallel(n_jobs=...)`` with the loky backend (one
process per core) on this machine, or any joblib backend active around the
call — in particular Dask's, which runs the same trials on a cluster::

    from dask.distributed import Client
    from joblib import parallel_backend
    with Client("tcp://scheduler:8786"), parallel_backend("dask"):
        table = run_study(specs, cache_dir="cache")

(``kincal study --dask-scheduler ADDRESS`` does this; ``--dask-local N`` starts
a local cluster of N worker processes.)  The workers need ``kincal`` and its
dependencies importable — the same environment as the client.  Each trial
depends on its specification only (seeds derived from it), so the backend and
the number of workers change nothing but the timings.

Cache.  Results come back to the calling process as trials finish, in any
order; each is written at once to ``cache_dir/<key>.json`` (written to a
temporary file in the same folder, then renamed: a file is either complete or
absent).  On a rerun the finished trials are loaded and only the missing ones
run, so an interrupted study resumes without losing or repeating trials.  The
key hashes the specification, not the code: clear the cache after changing a
method.

Progress: one line on stderr every ``progress_every`` finished trials (and at
the end) with counts, elapsed time and a naive remaining-time estimate.
"""

from __future__ import annotations

import json
import math
import os
import sys
import tempfile
import time
from pathlib import Path
from typing import Callable, Iterable

from kincal.study.spec import SCHEMA, TrialSpec
from kincal.study.trial import run_trial


class TrialCache:
    """One JSON file per finished trial, keyed by :meth:`TrialSpec.key`.

    Parameters
    ----------
    folder : str or os.PathLike
        Created if missing.
    """

    def __init__(self, folder):
        self.folder = Path(folder)
        self.folder.mkdir(parents=True, exist_ok=True)

    def path(self, key: str) -> Path:
        return self.folder / f"{key}.json"

    def load(self, spec: TrialSpec) -> dict | None:
        """The cached record of ``spec``, or None (also for an unreadable or foreign file)."""
        path = self.path(spec.key())
        try:
            record = json.loads(path.read_text())
        except (OSError, ValueError):
            return None
        if record.get("key") != spec.key() or record.get("schema") != SCHEMA:
            return None
        return record

    def store(self, record: dict) -> Path:
        """Write ``record`` atomically as ``<key>.json``."""
        target = self.path(record["key"])
        fd, tmp = tempfile.mkstemp(dir=self.folder, prefix=f".{target.stem}.", suffix=".tmp")
        try:
            with os.fdopen(fd, "w") as handle:
                json.dump(record, handle, sort_keys=True, allow_nan=True)
            os.replace(tmp, target)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise
        return target

    def __len__(self) -> int:
        return sum(1 for _ in self.folder.glob("*.json"))


class Progress:
    """Progress lines on a stream: every ``every`` trials and at the end."""

    def __init__(self, total: int, cached: int, *, every: int = 10, stream=None, label: str = "study"):
        self.total, self.cached, self.every = int(total), int(cached), max(1, int(every))
        self.stream = sys.stderr if stream is None else stream
        self.label = label
        self.done = 0
        self.failed = 0
        self.start = time.perf_counter()
        todo = self.total - self.cached
        self._line(f"{self.total} trials, {self.cached} from the cache, {todo} to run")

    def _line(self, text: str) -> None:
        if self.stream is not False:
            print(f"{self.label}: {text}", file=self.stream, flush=True)

    def update(self, record: dict) -> None:
        self.done += 1
        self.failed += record.get("status") != "ok"
        todo = self.total - self.cached
        if self.done % self.every == 0 or self.done == todo:
            elapsed = time.perf_counter() - self.start
            left = elapsed / self.done * (todo - self.done)
            self._line(f"{self.cached + self.done}/{self.total} done ({self.failed} failed), "
                       f"{elapsed:.0f} s elapsed, ~{left:.0f} s left")


def run_study(specs: Iterable[TrialSpec], *, cache_dir=None, n_jobs: int = 1, progress_every: int = 10,
              progress_stream=None, trial_function: Callable[[TrialSpec], dict] = run_trial,
              label: str = "study"):
    """Run (or load from the cache) every trial of ``specs``.

    Parameters
    ----------
    specs : iterable of TrialSpec
        Duplicates are run once.
    cache_dir : str or os.PathLike, optional
        Folder of the per-trial cache; without it nothing is cached.
    n_jobs : int
        joblib workers (``-1``: all cores; with the Dask backend active, the
        cluster's workers are used whatever this is, unless 1).
    progress_every : int
        A progress line every this many finished trials.
    progress_stream : file, optional
        Where progress goes (default stderr; ``False`` for none).
    trial_function : callable
        ``spec -> record``; :func:`~kincal.study.trial.run_trial` (tests count
        executions through it).
    label : str
        Prefix of the progress lines.

    Returns
    -------
    pandas.DataFrame
        One row per unique spec, in the order of ``specs`` (see
        :func:`records_to_frame`).
    """
    from joblib import Parallel, delayed

    unique = list(dict.fromkeys(specs))
    cache = None if cache_dir is None else TrialCache(cache_dir)
    records: dict[str, dict] = {}
    todo = []
    for spec in unique:
        record = cache.load(spec) if cache is not None else None
        if record is None:
            todo.append(spec)
        else:
            records[spec.key()] = record
    progress = Progress(len(unique), len(records), every=progress_every, stream=progress_stream, label=label)
    if todo:
        if n_jobs == 1:
            results = (trial_function(spec) for spec in todo)
        else:
            results = Parallel(n_jobs=n_jobs, return_as="generator_unordered", batch_size=1)(
                delayed(trial_function)(spec) for spec in todo)
        for record in results:
            if cache is not None:
                cache.store(record)
            records[record["key"]] = record
            progress.update(record)
    return records_to_frame([records[spec.key()] for spec in unique])


def records_to_frame(records: list[dict]):
    """Trial records as a DataFrame (one row per trial; list fields kept as tuples)."""
    import pandas as pd

    rows = []
    for record in records:
        row = dict(record)
        for key, value in row.items():
            if isinstance(value, list):
                row[key] = tuple(value)
        rows.append(row)
    from kincal.study.trial import RECORD_FIELDS

    frame = pd.DataFrame(rows)
    known = [c for c in RECORD_FIELDS if c in frame.columns]
    frame = frame[known + sorted(c for c in frame.columns if c not in RECORD_FIELDS)]
    for name in frame.columns:
        if frame[name].dtype == object and all(isinstance(v, float) or v is None for v in frame[name]):
            frame[name] = frame[name].astype(float)
    for name in ("rank", "rank_at_truth"):
        if name in frame:
            frame[name] = frame[name].astype("Int64")
    return frame


def without_timings(frame):
    """The frame without the machine-dependent columns (for comparisons)."""
    from kincal.study.trial import TIMING_FIELDS

    return frame.drop(columns=[c for c in TIMING_FIELDS if c in frame.columns])


def estimate_duration(frame, n_workers: int = 2) -> dict:
    """Total trial time [s] of a study frame and its wall time on ``n_workers``."""
    total = float(frame["trial_time_s"].sum())
    return {"cpu_s": total, "n_workers": n_workers, "wall_s": total / max(1, n_workers),
            "trials": int(len(frame)), "per_trial_s": total / max(1, len(frame)) if len(frame) else math.nan}
