"""Execute several notebooks at once, each in its own worker process (``kincal reproduce --jobs N``).

The chapters of the main job are independent notebooks, and a large part of each one's
time is its kernel starting and importing the scientific stack: with two cores, two
notebooks executing side by side finish sooner than one after the other.  Each
notebook runs in a fresh worker process (``spawn``) that calls
:func:`kincal.pipeline.execute_notebook`, i.e. papermill with its own kernel, exactly as
a one-at-a-time run does: the executed notebooks and their results are the same.  Their
kernels run the numerical libraries on one thread each (:data:`_THREAD_VARIABLES`, unless the
user set them): two kernels each running a two-thread OpenBLAS on two cores slow each other
down several times over.

:func:`execute_all` starts the notebooks in the order it is given (the pipeline gives
the longest first, so that the longest does not start last) and at most ``jobs`` at a
time.  A notebook that fails does not stop the others: every notebook is executed and
each outcome is returned, with the failure's message (the chapter's name and the
failing cell).  An interruption (Ctrl-C, SIGTERM: :class:`KeyboardInterrupt`, which
:class:`kincal.errors.Terminated` is) stops every worker before it propagates: each
worker turns SIGTERM into an exception, so papermill shuts its kernel down, and a
worker still running after :data:`STOP_SECONDS` is killed.  A worker whose parent
disappears (even killed with SIGKILL) stops itself the same way within a second.

With ``jobs == 1`` (or a single notebook) the notebooks execute in this process, one
after the other, with papermill's progress bar; with several at once there is no
per-cell bar (bars of concurrent notebooks would overwrite each other), the log says
when each one starts and ends.
"""

from __future__ import annotations

import multiprocessing
import os
import signal
import threading
import time
from dataclasses import dataclass
from multiprocessing.connection import wait
from pathlib import Path

#: The signals that stop a run (Ctrl-C, ``kill``).
_STOP_SIGNALS = {signal.SIGINT, signal.SIGTERM}

#: Thread counts of the numerical libraries, set to 1 in the kernels of notebooks running side by
#: side: OpenBLAS's threads of two kernels on two cores otherwise fight over them (measured: the
#: real-arm chapter 16 s alone, 64–114 s beside chapter 6).
_THREAD_VARIABLES = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")

#: Seconds a worker is given to shut its kernel down after SIGTERM before it is killed.
STOP_SECONDS = 10.0


@dataclass(frozen=True)
class Outcome:
    """How one notebook's execution ended.

    Attributes
    ----------
    seconds : float
        Wall time of the execution [s].
    error : str or None
        The failure's message (names the notebook and the failing cell); None if it succeeded.
    """

    seconds: float
    error: str | None = None


def available_cores() -> int:
    """Cores this process may run on (its CPU affinity where the system tells, else the CPU count)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)


def default_jobs() -> int:
    """Notebooks executed at once by default: ``min(2, available_cores())``.

    Two at a time hides most of a kernel's start-up behind the other notebook's work; more
    than two on two cores only adds contention (measured in the README's main-job section).
    """
    return min(2, available_cores())


def check_jobs(jobs) -> int:
    """``jobs`` as a positive int; an :class:`~kincal.errors.InputError` naming it otherwise."""
    from kincal.errors import check_integer

    return check_integer("jobs", jobs, 1)


def execute_all(items, run_dir: Path, *, execute, failure: type[Exception], jobs: int = 1, log=None,
                progress: bool = False, quiet: bool = False) -> dict:
    """Execute every ``(run, parameters)`` of ``items`` into ``run_dir``, at most ``jobs`` at once.

    Parameters
    ----------
    items : list of (kincal.pipeline.NotebookRun, dict)
        Runs and their checked parameters, in the order to start them.
    run_dir : pathlib.Path
        The run folder (``notebooks/`` and ``results/`` are written below it).
    execute : callable
        ``execute(run, parameters, run_dir, *, log, progress, quiet)`` executes one notebook
        (:func:`kincal.pipeline.execute_notebook`); a module-level function, since workers get it
        by reference.
    failure : type
        The exception ``execute`` raises when the notebook itself fails (the failure is recorded,
        the other notebooks go on); any other exception is reported with the chapter's name.
    jobs : int
        Notebooks executing at once (1: in this process, one after the other).
    log : callable, optional
        Takes the progress messages.
    progress : bool
        Papermill's per-cell bar (only with one notebook at a time).
    quiet : bool
        Silence the kernels' own messages on stderr.

    Returns
    -------
    dict of str to Outcome
        By run name, one per item.
    """
    jobs = check_jobs(jobs)
    log = log or (lambda *_: None)
    items = list(items)
    if jobs == 1 or len(items) <= 1:
        outcomes = {}
        for run, parameters in items:
            start = time.perf_counter()
            try:
                execute(run, parameters, run_dir, log=log, progress=progress, quiet=quiet)
                error = None
            except failure as exc:
                error = str(exc)
                log(f"[kincal]   {run.name} failed")
            outcomes[run.name] = Outcome(round(time.perf_counter() - start, 1), error)
        return outcomes
    return _execute_in_workers(items, Path(run_dir), execute=execute, failure=failure, jobs=jobs, log=log, quiet=quiet)


def _execute_in_workers(items, run_dir: Path, *, execute, failure, jobs: int, log, quiet: bool) -> dict:
    context = multiprocessing.get_context("spawn")
    todo = list(items)
    running: dict = {}  # connection -> (process, run, start)
    outcomes: dict = {}
    try:
        while todo or running:
            while todo and len(running) < jobs:
                run, parameters = todo.pop(0)
                receive, send = context.Pipe(duplex=False)
                process = context.Process(target=_worker, name=f"kincal-notebook-{run.name}",
                                          args=(execute, failure, run, parameters, str(run_dir), quiet, os.getpid(),
                                                send))
                log(f"[kincal] executing {run.notebook.name} as {run.name} ...")
                # The worker starts with SIGINT and SIGTERM blocked (the mask is inherited), so a
                # Ctrl-C while it imports waits until it can end quietly (see _worker); here they
                # arrive once the worker is registered for stopping.
                blocked = signal.pthread_sigmask(signal.SIG_BLOCK, _STOP_SIGNALS)
                try:
                    process.start()
                    running[receive] = (process, run, time.perf_counter())
                finally:
                    send.close()  # the worker holds the sending end: EOF here when it exits
                    signal.pthread_sigmask(signal.SIG_SETMASK, blocked)
            for receive in wait(list(running)):
                process, run, start = running.pop(receive)
                try:
                    error = receive.recv()
                except EOFError:  # the worker died without a word
                    process.join()
                    error = (f"notebook {run.notebook.name} (run {run.name}) failed: its worker process "
                             f"ended with exit code {process.exitcode}")
                receive.close()
                process.join()
                seconds = round(time.perf_counter() - start, 1)
                outcomes[run.name] = Outcome(seconds, error)
                log(f"[kincal]   {run.name} {'failed' if error else 'done'} in {seconds:.1f} s")
    finally:
        if running:
            _stop([process for process, _, _ in running.values()])
            for receive in running:
                receive.close()
    return outcomes


def _stop(processes) -> None:
    """SIGTERM every worker (each shuts its kernel down), then SIGKILL those still running."""
    for process in processes:
        if process.is_alive():
            process.terminate()
    deadline = time.monotonic() + STOP_SECONDS
    for process in processes:
        process.join(max(0.0, deadline - time.monotonic()))
        if process.is_alive():
            process.kill()
            process.join()


def _raise_terminated(signum, frame):
    from kincal.errors import Terminated

    raise Terminated


def _watch_parent(parent_pid: int) -> None:
    """Send this worker SIGTERM (so its kernel is shut down) once its parent is gone."""

    def watch():
        while True:
            time.sleep(0.5)
            if os.getppid() != parent_pid:
                os.kill(os.getpid(), signal.SIGTERM)
                return

    threading.Thread(target=watch, daemon=True, name="kincal-parent-watch").start()


def _worker(execute, failure, run, parameters, run_dir: str, quiet: bool, parent_pid: int, send) -> None:
    """Worker process: execute one notebook, send None or the failure's message."""
    signal.signal(signal.SIGTERM, _raise_terminated)
    signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        signal.pthread_sigmask(signal.SIG_UNBLOCK, _STOP_SIGNALS)  # a signal held back arrives here
        _watch_parent(parent_pid)
        for name in _THREAD_VARIABLES:  # the kernel inherits them; a user's own setting is kept
            os.environ.setdefault(name, "1")
        execute(run, parameters, Path(run_dir), log=lambda *_: None, progress=False, quiet=quiet)
        message = None
    except KeyboardInterrupt:  # stopped by the parent (or Ctrl-C): papermill has shut the kernel down
        os._exit(1)
    except Exception as exc:
        if isinstance(exc, failure):
            message = str(exc)  # the notebook failed: names it and the failing cell
        else:  # not the notebook's own failure, but still this chapter's
            message = f"notebook {run.notebook.name} (run {run.name}) failed: {type(exc).__name__}: {exc}"
    send.send(message)
    send.close()
