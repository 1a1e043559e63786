"""How kincal's work uses the machine: one BLAS thread for its small matrices, and worker processes
that leave once their parent is gone.

kincal's matrices are 3×3 to 24×24 and stacks of them, where a threaded BLAS only adds
synchronisation: :func:`one_blas_thread` runs :func:`kincal.calibration.calibrate` on one BLAS
thread whatever the process was started with (its own worker processes get one thread per core
from their environment).  The main job's notebook workers (:mod:`kincal.pipeline.execution`) and the
Monte Carlo study's loky workers (:mod:`kincal.study.engine`) are child processes; a parent killed
with ``SIGKILL`` cannot stop them, so each watches its parent itself.
"""

from __future__ import annotations

import contextlib
import functools
import os
import threading
import time
from typing import Callable

from threadpoolctl import ThreadpoolController

__all__ = ["one_blas_thread", "watch_parent"]


@functools.cache
def _blas_controller() -> ThreadpoolController:
    """The BLAS libraries loaded by now (numpy's and scipy's OpenBLAS, or MKL), found once."""
    return ThreadpoolController()


@contextlib.contextmanager
def one_blas_thread():
    """Run the block with one BLAS thread, then give the libraries back their thread counts.

    On two cores this takes ``smc`` on 100 RS10N measurements from 78 to 35 ms and ``pf-memoir``
    from 151 to 87 ms (a process started with OpenBLAS's default of one thread per core);
    entering and leaving costs about 20 µs.  BLAS libraries first loaded after the first call are
    not seen.
    """
    with _blas_controller().limit(limits=1, user_api="blas"):
        yield


def _exit_now() -> None:
    os._exit(1)


def watch_parent(parent_pid: int, on_orphaned: Callable[[], object] = _exit_now) -> threading.Thread:
    """Call ``on_orphaned()`` once this process's parent ``parent_pid`` is gone.

    A daemon thread checks :func:`os.getppid` every 0.5 s.  The default leaves at once
    (``os._exit(1)``, no clean-up); the notebook workers pass a function that sends themselves
    ``SIGTERM``, so that papermill shuts their kernel down first.  Usable as a process pool's
    ``initializer`` with ``initargs=(os.getpid(),)``.
    """
    def watch():
        while os.getppid() == parent_pid:
            time.sleep(0.5)
        on_orphaned()

    thread = threading.Thread(target=watch, daemon=True, name="kincal-parent-watch")
    thread.start()
    return thread
