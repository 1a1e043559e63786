"""Worker processes that leave once their parent is gone.

The main job's notebook workers (:mod:`kincal.pipeline.execution`) and the Monte Carlo study's loky
workers (:mod:`kincal.study.engine`) are child processes; a parent killed with ``SIGKILL`` cannot
stop them, so each watches its parent itself.
"""

from __future__ import annotations

import os
import threading
import time
from typing import Callable

__all__ = ["watch_parent"]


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
