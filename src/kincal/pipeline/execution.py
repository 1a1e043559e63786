"""Execute notebooks with papermill, one after the other or several at once (``--jobs N``).

Each notebook runs with its own kernel, on local sockets (:func:`kernel_config`), importing this
kincal.  With ``jobs > 1`` each runs in a fresh worker process that calls :func:`execute_notebook`
exactly as a one-at-a-time run does, so the results are the same.  A notebook that fails does not
stop the others; an interruption (Ctrl-C, SIGTERM) stops every worker, each shutting its kernel
down (:data:`STOP_SECONDS`), before it propagates, and a worker whose parent dies stops itself.
"""

from __future__ import annotations

import logging
import multiprocessing
import os
import shutil
import signal
import sys
import tempfile
import time
from contextlib import contextmanager
from dataclasses import dataclass
from multiprocessing.connection import wait
from pathlib import Path

import papermill
from traitlets.config import Config

from kincal.errors import check_integer, raise_terminated
from kincal.pipeline.parameters import notebook_parameters
from kincal.pipeline.plan import NotebookRun, PipelineError
from kincal.workers import watch_parent

logger = logging.getLogger(__name__)

#: The signals that stop a run (Ctrl-C, ``kill``).
STOP_SIGNALS = {signal.SIGINT, signal.SIGTERM}

#: Thread counts set to 1 in the kernels of notebooks running side by side: two kernels' OpenBLAS
#: threads on two cores otherwise fight (measured: the real-arm chapter 16 s alone, 64-114 s beside chapter 6).
THREAD_VARIABLES = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")

#: Seconds a worker is given to shut its kernel down after SIGTERM before it is killed.
STOP_SECONDS = 10.0


@dataclass(frozen=True)
class Outcome:
    """How one notebook's execution ended: wall time [s], and the failure's message or None."""

    seconds: float
    error: str | None = None


def default_jobs() -> int:
    """Notebooks executed at once by default: ``min(2, cores)`` (more only adds contention on two cores)."""
    try:
        cores = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        cores = os.cpu_count() or 1
    return max(1, min(2, cores))


def check_jobs(jobs) -> int:
    """``jobs`` as a positive int; an :class:`~kincal.errors.InputError` naming it otherwise."""
    return check_integer("jobs", jobs, 1)


def kernel_config(folder) -> Config:
    """The kernels' transport: local sockets (IPC) in ``folder`` (mode 0700), not TCP on the loopback.

    A kernel on TCP is reachable by any local user, and ipykernel says so on every start.
    """
    return Config({"KernelManager": {"transport": "ipc", "ip": str(Path(folder) / "kernel")}})


@contextmanager
def _silenced_stderr(silence: bool):
    """Send this process's stderr (fd 2, which the kernel inherits) to /dev/null while active."""
    if not silence:
        yield
        return
    sys.stderr.flush()
    saved, devnull = os.dup(2), os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, 2)
    try:
        yield
    finally:
        os.dup2(saved, 2)
        os.close(saved)
        os.close(devnull)


@contextmanager
def _kincal_first_on_pythonpath():
    """The kernel imports this kincal, whatever its working folder: its source folder first on PYTHONPATH."""
    previous = os.environ.get("PYTHONPATH")
    entries = [str(Path(__file__).resolve().parents[2])]
    entries += [str(Path(p).resolve()) for p in (previous or "").split(os.pathsep) if p]
    os.environ["PYTHONPATH"] = os.pathsep.join(entries)
    try:
        yield
    finally:
        if previous is None:
            os.environ.pop("PYTHONPATH", None)
        else:
            os.environ["PYTHONPATH"] = previous


def execute_notebook(run: NotebookRun, parameters: dict, run_dir: Path, *, progress: bool = False,
                     quiet: bool = False) -> Path:
    """Execute one notebook into ``run_dir/notebooks/<name>.ipynb``; its results go to ``run_dir/results/<name>``.

    ``progress`` shows papermill's per-cell bar on stderr when it is a terminal; ``quiet`` silences
    the kernel's own messages too (a failing cell is still reported, by the :class:`PipelineError`).
    """
    run_dir = Path(run_dir).absolute()
    out_notebook = run_dir / "notebooks" / f"{run.name}.ipynb"
    out_notebook.parent.mkdir(parents=True, exist_ok=True)
    injected = {k: v for k, v in parameters.items() if k in run.parameters}
    if "output_dir" in notebook_parameters(run.notebook):
        results = run_dir / "results" / run.name
        results.mkdir(parents=True, exist_ok=True)
        injected["output_dir"] = str(results)
    logger.info("executing %s as %s ...", run.notebook.name, run.name)
    start = time.perf_counter()
    sockets = tempfile.mkdtemp(prefix="kincal-kernel-")
    try:
        with _kincal_first_on_pythonpath(), _silenced_stderr(quiet):
            papermill.execute_notebook(
                str(run.notebook), str(out_notebook), parameters=injected, kernel_name="python3",
                cwd=str(run.notebook.parent), log_output=False, config=kernel_config(sockets),
                # tqdm's disable=None: no bar when stderr is not a terminal (logs, CI)
                progress_bar={"disable": None, "desc": run.name} if progress else False)
    except Exception as exc:  # papermill wraps the cell error
        raise PipelineError(f"notebook {run.notebook.name} (run {run.name}) failed: {exc}") from exc
    finally:
        shutil.rmtree(sockets, ignore_errors=True)
    logger.info("  done in %.1f s", time.perf_counter() - start)
    return out_notebook


def execute_all(items, run_dir: Path, *, jobs: int = 1, progress: bool = False, quiet: bool = False) -> dict:
    """Execute every ``(run, parameters)`` of ``items`` into ``run_dir``, in that order, at most ``jobs`` at once.

    With ``jobs == 1`` (or one notebook) they execute in this process, with papermill's bar
    (``progress``); with several at once there is no per-cell bar, the log says when each ends.

    Returns
    -------
    dict of str to Outcome
        By run name, one per item; a notebook's failure is its outcome's ``error``.
    """
    jobs, items = check_jobs(jobs), list(items)
    if jobs > 1 and len(items) > 1:
        return _execute_in_workers(items, Path(run_dir), jobs=jobs, quiet=quiet)
    outcomes = {}
    for run, parameters in items:
        start, error = time.perf_counter(), None
        try:
            execute_notebook(run, parameters, run_dir, progress=progress, quiet=quiet)
        except PipelineError as exc:
            error = str(exc)
            logger.info("  %s failed", run.name)
        outcomes[run.name] = Outcome(round(time.perf_counter() - start, 1), error)
    return outcomes


def _execute_in_workers(items, run_dir: Path, *, jobs: int, quiet: bool) -> dict:
    context = multiprocessing.get_context("spawn")
    todo, running, outcomes = list(items), {}, {}  # running: connection -> (process, run, start)
    try:
        while todo or running:
            while todo and len(running) < jobs:
                run, parameters = todo.pop(0)
                receive, send = context.Pipe(duplex=False)
                process = context.Process(target=_worker, name=f"kincal-notebook-{run.name}",
                                          args=(run, parameters, str(run_dir), quiet, os.getpid(), send))
                logger.info("executing %s as %s ...", run.notebook.name, run.name)
                # The worker starts with SIGINT and SIGTERM blocked (the mask is inherited), so a Ctrl-C
                # while it imports waits until it can end quietly; here they arrive once it is registered.
                blocked = signal.pthread_sigmask(signal.SIG_BLOCK, STOP_SIGNALS)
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
                outcomes[run.name] = Outcome(round(time.perf_counter() - start, 1), error)
                logger.info("  %s %s in %.1f s", run.name, "failed" if error else "done", outcomes[run.name].seconds)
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


def _worker(run, parameters, run_dir: str, quiet: bool, parent_pid: int, send) -> None:
    """Worker process: execute one notebook, send None or the failure's message."""
    signal.signal(signal.SIGTERM, raise_terminated)
    signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        signal.pthread_sigmask(signal.SIG_UNBLOCK, STOP_SIGNALS)  # a signal held back arrives here
        # orphaned: SIGTERM to itself, so that papermill shuts the kernel down before the worker leaves
        watch_parent(parent_pid, lambda: os.kill(os.getpid(), signal.SIGTERM))
        for name in THREAD_VARIABLES:  # the kernel inherits them; a user's own setting is kept
            os.environ.setdefault(name, "1")
        execute_notebook(run, parameters, Path(run_dir), quiet=quiet)
        message = None
    except KeyboardInterrupt:  # stopped by the parent (or Ctrl-C): papermill has shut the kernel down
        os._exit(1)
    except PipelineError as exc:
        message = str(exc)  # the notebook failed: names it and the failing cell
    except Exception as exc:  # not the notebook's own failure, but still this chapter's
        message = f"notebook {run.notebook.name} (run {run.name}) failed: {type(exc).__name__}: {exc}"
    send.send(message)
    send.close()
