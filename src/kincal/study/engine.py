"""Run many trials: in parallel, on a cluster, cached, resumable.

:func:`run_study` takes a list of :class:`~kincal.study.spec.TrialSpec` and returns one DataFrame
row per trial.  Each trial depends on its specification only (its seeds are derived from it), so
the backend and the number of workers change nothing but the timings.

- Parallelism: tasks of whole campaigns (:func:`trial_batches`) go to loky's worker processes
  (:func:`worker_environment`; they exit when the study process dies) or, with joblib's Dask
  backend active around the call, to the workers of its client, which need the same environment::

      from dask.distributed import Client
      from joblib import parallel_backend
      with Client("tcp://scheduler:8786"), parallel_backend("dask"):
          table = run_study(specs, cache_dir="cache", n_jobs=-1)

  (``kincal study --dask-scheduler ADDRESS``; ``--dask-local N`` starts a local cluster.)
- Cache (:class:`TrialCache`): each finished trial is written at once, atomically, so an
  interrupted study resumes without losing or repeating trials; the file name includes the code
  fingerprint of the method (:func:`kincal.study.fingerprint.code_fingerprint`), so edited code runs
  its trials again, and a record that does not match its SHA-256 is refused (:class:`StudyCacheError`).
- Progress: a tqdm bar on a terminal, else INFO log lines (:func:`run_study`'s ``progress_*``);
  the library installs no log handler (``kincal study`` shows the lines).
"""

from __future__ import annotations

import functools
import hashlib
import json
import logging
import os
import sys
import threading
import time
from concurrent.futures import FIRST_COMPLETED, wait
from pathlib import Path
from typing import Callable, Iterable

import pandas as pd
from joblib.externals.loky import get_reusable_executor
from joblib.parallel import get_active_backend
from tqdm import tqdm

from kincal.errors import InputError
from kincal.io.files import InputFileError, atomic_write, read_text
from kincal.io.output import MARKER, write_marker
from kincal.progress import report_progress
from kincal.study.fingerprint import code_fingerprint
from kincal.study.spec import SCHEMA, TrialSpec, campaign_key
from kincal.study.trial import RECORD_FIELDS, TIMING_FIELDS, run_trial
from kincal.workers import watch_parent

logger = logging.getLogger(__name__)


class StudyCacheError(InputError):
    """A file in the study cache is not a valid trial record (the message names it)."""


def record_digest(record: dict) -> str:
    """SHA-256 (hex) of a record's canonical JSON, without its ``content_sha256`` field."""
    body = {k: v for k, v in record.items() if k != "content_sha256"}
    text = json.dumps(body, sort_keys=True, allow_nan=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()


def _code(spec: TrialSpec) -> str:
    try:
        return code_fingerprint(spec.method)
    except ValueError:  # an unknown method: its trial records the error
        return "unknown-method"


class TrialCache:
    """One JSON file per finished trial: ``<spec key>-<code fingerprint>.json``.

    Parameters
    ----------
    folder : str or os.PathLike
        Created if missing.

    Raises
    ------
    StudyCacheError
        ``folder`` exists and is not a folder.
    """

    def __init__(self, folder):
        self.folder = Path(folder)
        if self.folder.exists() and not self.folder.is_dir():
            raise StudyCacheError(f"study cache {self.folder} is a file, not a folder; give a folder to --cache")
        self.folder.mkdir(parents=True, exist_ok=True)
        if not (self.folder / MARKER).exists() and not any(self.folder.iterdir()):
            write_marker(self.folder)  # a folder kincal made: a later --cache or --force recognises it

    def path(self, spec: TrialSpec) -> Path:
        """The file of ``spec``'s record for the current code."""
        return self.folder / f"{spec.key()}-{_code(spec)}.json"

    def load(self, spec: TrialSpec) -> dict | None:
        """The cached record of ``spec`` for the current code, or None if there is none.

        Raises
        ------
        StudyCacheError
            The file exists but is not a JSON object, is not the record of ``spec``, or its
            content does not match its ``content_sha256`` (edited by hand).
        """
        path = self.path(spec)

        def bad(why):
            return StudyCacheError(f"study cache record {path} {why}; delete it to run that trial again")

        try:
            text = read_text(path, "study cache record")  # once, a regular file only
        except FileNotFoundError:
            return None
        except InputFileError as exc:
            raise bad(f"cannot be read ({exc})") from None
        try:
            record = json.loads(text)
        except ValueError as exc:
            raise bad(f"is not valid JSON ({exc})") from None
        if not isinstance(record, dict):
            raise bad(f"is not a trial record (a JSON {type(record).__name__}, not an object)")
        if record.get("key") != spec.key() or record.get("schema") != SCHEMA:
            raise bad(f"holds another trial (key {record.get('key')!r}, schema {record.get('schema')!r})")
        if record.get("content_sha256") != record_digest(record):
            raise bad("was modified after it was written (its content no longer matches its content_sha256)")
        return record

    def store(self, record: dict, spec: TrialSpec) -> Path:
        """Write ``spec``'s ``record`` atomically, with its code fingerprint and its ``content_sha256``."""
        record = {**record, "code": _code(spec)}
        record["content_sha256"] = record_digest(record)
        target = self.path(spec)
        atomic_write(target, json.dumps(record, sort_keys=True, allow_nan=True))
        return target

    def __len__(self) -> int:
        return sum(1 for path in self.folder.glob("*.json") if not path.name.startswith("."))


def worker_environment(workers: int) -> dict[str, str]:
    """Thread counts for a study worker process: the cores shared out, numba's and the BLAS' alike.

    Without it each of ``workers`` processes would start as many kernel threads as the machine has
    cores (numba's parallel kernels, OpenBLAS), and on two cores four threads take turns.
    """
    threads = str(max(1, (os.cpu_count() or 1) // max(1, int(workers))))
    return {name: threads for name in ("NUMBA_NUM_THREADS", "OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS",
                                       "MKL_NUM_THREADS")}


def _parallel(function, tasks, workers: int, executor=None):
    """Yield the items of ``function(task)`` (a list) for every task, as they finish, from ``workers`` processes.

    At most two tasks per worker are in flight.  Without ``executor``, loky's processes, which get
    :func:`worker_environment` and watch this process (:func:`kincal.workers.watch_parent`); when the consumer
    stops early (an exception, Ctrl-C, SIGTERM) the queued tasks are cancelled and the workers
    killed before the exception goes on.  A given executor (a Dask client's) has its queued tasks
    cancelled instead.
    """
    own = executor is None
    if own:
        executor = get_reusable_executor(max_workers=workers, initializer=watch_parent, initargs=(os.getpid(),),
                                         reuse=False, env=worker_environment(workers))
    todo = iter(tasks)
    pending: set = set()
    finished = False

    def refill():
        for task in todo:
            pending.add(executor.submit(function, task))
            if len(pending) >= 2 * workers:
                break

    try:
        refill()
        while pending:
            done, pending = wait(pending, return_when=FIRST_COMPLETED)
            for future in done:
                yield from future.result()
            refill()
        finished = True
    finally:
        for future in pending:
            future.cancel()
        if own and finished:
            executor.shutdown(wait=True)
        elif own:
            # loky's manager thread can trip over the work items a killing shutdown removes
            # (a KeyError in that thread, harmless): keep it off the user's terminal.
            previous_hook = threading.excepthook

            def quiet_manager(hook_args):
                if getattr(hook_args.thread, "name", "") != "ExecutorManagerThread" and \
                        type(hook_args.thread).__name__ != "_ExecutorManagerThread":
                    previous_hook(hook_args)

            threading.excepthook = quiet_manager
            try:
                executor.shutdown(wait=True, kill_workers=True)
            finally:
                threading.excepthook = previous_hook


class _StudyProgress:
    """The progress bar and log lines of :func:`run_study` (module notes, "Progress"; ``stream``: its ``progress_stream``)."""

    def __init__(self, total: int, cached: int, *, every: int = 10, stream=None):
        self.total, self.cached, self.every = int(total), int(cached), max(1, int(every))
        self.done = self.failed = 0
        self.start = time.perf_counter()
        logger.info("study: %d trials, %d from the cache, %d to run", self.total, self.cached, self.todo)
        # stream None: a bar only when stderr is a terminal (tqdm's disable=None); False: none; a file: always
        self.bar = tqdm(total=self.total, initial=self.cached, desc="study", unit="trial", file=stream or sys.stderr,
                        disable=None if stream is None else stream is False, dynamic_ncols=True)

    @property
    def todo(self) -> int:
        return self.total - self.cached

    def update(self, record: dict) -> None:
        self.done += 1
        self.failed += record.get("status") != "ok"
        self.bar.update(1)
        if self.failed:
            self.bar.set_postfix(failed=self.failed, refresh=False)
        last = self.done == self.todo
        if last:
            self.bar.close()
        if last or (self.bar.disable and self.done % self.every == 0):
            elapsed = time.perf_counter() - self.start
            left = elapsed / self.done * (self.todo - self.done)
            logger.info("study: %d/%d done (%d failed), %.0f s elapsed, ~%.0f s left", self.cached + self.done,
                        self.total, self.failed, elapsed, left)

    def close(self) -> None:
        self.bar.close()


def run_study(specs: Iterable[TrialSpec], *, cache_dir=None, n_jobs: int = 1, progress_every: int = 10,
              progress_stream=None, trial_function: Callable[[TrialSpec], dict] = run_trial):
    """Run (or load from the cache) every trial of ``specs``.

    Parameters
    ----------
    specs : iterable of TrialSpec
        Duplicates are run once.
    cache_dir : str or os.PathLike, optional
        Folder of the per-trial cache; without it nothing is cached.
    n_jobs : int
        Worker processes (``-1``: all cores; with joblib's Dask backend active,
        the cluster's workers are used whatever this is, unless 1).
    progress_every : int
        A progress log line (INFO, logger ``kincal.study.engine``) every this
        many finished trials, when no progress bar is shown.
    progress_stream : file, optional
        Where the tqdm progress bar goes: default stderr when it is a
        terminal (else none); a given file always; ``False`` for none.
    trial_function : callable
        ``spec -> record``; :func:`~kincal.study.trial.run_trial` (tests count
        executions through it).

    Returns
    -------
    pandas.DataFrame
        One row per unique spec, in the order of ``specs`` (see
        :func:`records_to_frame`).
    """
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
    progress = _StudyProgress(len(unique), len(records), every=progress_every, stream=progress_stream)
    todo = by_campaign(todo)  # the trials of a campaign one after the other: its simulation is reused
    if todo:
        by_key = {spec.key(): spec for spec in todo}
        if n_jobs == 1:
            results = (trial_function(spec) for spec in todo)
        else:  # tasks of whole campaigns: each is simulated once, in one worker
            task = functools.partial(run_trial_batch, trial_function)
            backend, _ = get_active_backend()  # joblib's parallel_backend("dask"): run on its client's workers
            client = getattr(backend, "client", None) if type(backend).__name__ == "DaskDistributedBackend" else None
            workers = (os.cpu_count() if n_jobs == -1 else int(n_jobs)) if client is None else \
                max(1, sum(w["nthreads"] for w in client.scheduler_info()["workers"].values()))
            executor = None if client is None else client.get_executor(pure=False)
            results = _parallel(task, trial_batches(todo, workers), workers, executor)
        try:
            with report_progress(None):  # one bar for the study, none per trial (trials run here when n_jobs=1)
                for record in results:
                    if cache is not None:
                        cache.store(record, by_key[record["key"]])
                    records[record["key"]] = record
                    progress.update(record)
        finally:
            progress.close()
            results.close()  # stops the workers if we leave early
    progress.close()
    return records_to_frame([records[spec.key()] for spec in unique])


#: Most trials in a task of merged campaigns (about 1–2 s of work: the per-task cost of a Dask
#: cluster, milliseconds, is amortised, and an interrupted study loses little).
MAX_TRIALS_PER_TASK = 16

#: Tasks per worker at least, where the trial count allows: the last tasks of a study leave
#: workers idle, so smaller tasks at the end balance the load.
TASKS_PER_WORKER = 4


def by_campaign(specs: list) -> list:
    """``specs`` with the trials of each campaign (:func:`~kincal.study.spec.campaign_key`) together.

    Campaigns in the order of their first trial, trials of a campaign in their given
    order.  Only the run order changes (:func:`run_study` returns the table in the order
    of its input): each worker then simulates a campaign once for all its methods
    (:data:`kincal.study.trial.CAMPAIGN_CACHE_SIZE`).
    """
    return [spec for group in _campaigns(specs) for spec in group]


def _campaigns(specs) -> list[list]:
    """The trials of each campaign, campaigns in the order of their first trial."""
    groups: dict = {}
    for spec in specs:
        groups.setdefault(campaign_key(spec), []).append(spec)
    return list(groups.values())


def trial_batches(specs: list, workers: int) -> list[list]:
    """Split ``specs`` into the tasks of ``workers`` worker processes: whole campaigns, merged.

    The trials of one campaign (:func:`~kincal.study.spec.campaign_key`) stay in one task, so
    a worker simulates each campaign once (never split, even when it holds more than the
    batch size); consecutive campaigns are merged while the task holds at most
    ``len(specs) / (TASKS_PER_WORKER * workers)`` trials, between 1 and
    :data:`MAX_TRIALS_PER_TASK`.  Every spec is in exactly one task, in the given order.
    """
    specs = list(specs)
    size = max(1, min(MAX_TRIALS_PER_TASK, len(specs) // (TASKS_PER_WORKER * max(1, int(workers)))))
    batches: list[list] = []
    for members in _campaigns(specs):
        if batches and len(batches[-1]) + len(members) <= size:
            batches[-1].extend(members)
        else:
            batches.append(list(members))
    return batches


def run_trial_batch(function: Callable[[TrialSpec], dict], specs: list) -> list[dict]:
    """Run ``function`` on every spec of one task, in order: their records."""
    return [function(spec) for spec in specs]


def records_to_frame(records: list[dict]):
    """Trial records as a DataFrame (one row per trial; list fields kept as tuples)."""
    frame = pd.DataFrame([{k: tuple(v) if isinstance(v, list) else v for k, v in record.items()
                           if k not in ("code", "content_sha256")} for record in records])  # cache bookkeeping out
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
    return frame.drop(columns=[c for c in TIMING_FIELDS if c in frame.columns])

