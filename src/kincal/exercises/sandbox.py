"""The process that checks one submission, under a memory limit.

:mod:`kincal.exercises.grading` starts one such process per submission from a
*fork server* (:mod:`multiprocessing`, ``forkserver`` start method) that has
imported numpy, scipy and the checkers once, so a check costs a ``fork``, not
an interpreter start and a second of imports.  The fork server itself is
started with one BLAS thread.  The process (:func:`child_main`)

1. starts a new session (its own process group, which the grader kills as a
   whole on a timeout) and moves to an empty temporary folder;
2. sends stdin and stdout to ``/dev/null`` and stderr to a file capped at
   1 MB (``RLIMIT_FSIZE``), where :mod:`faulthandler` writes the traceback of
   a crash;
3. caps its address space with ``resource.setrlimit(RLIMIT_AS, memory_bytes)``
   (the limit therefore includes the interpreter, numpy and the checkers,
   about 0.3 GB) and disables core dumps;
4. extracts the submission's definitions (:mod:`kincal.exercises.submission`),
   executes them, and runs the checker of each exercise in turn.

The request is a dict ``{"path", "exercises" (list or None: every exercise the
file defines), "seed", "memory_bytes", "skip"}``.  Events go to the grader over
a pipe, one JSON object per message: ``ready``, then ``loaded`` (names found,
warnings) or ``unreadable`` (message, reason), then ``start``/``result`` for
each exercise, then ``done``.  A crash, a ``MemoryError`` the interpreter cannot
survive or an ``os._exit`` ends the stream early; the grader sees it and
reports the exercise that was running.
"""

from __future__ import annotations

import faulthandler
import json
import os
import resource
import signal
import sys
import time

# Imported here so that the fork server loads them once for every check.
import numpy  # noqa: F401
import scipy.linalg  # noqa: F401

from kincal.exercises import EXERCISES
from kincal.exercises.checking import CheckResult
from kincal.exercises.grading import format_bytes
from kincal.exercises.submission import SubmissionError, execute_definitions, extract_definitions

__all__ = ["child_main", "serve"]

#: Largest file the checking process may write (its error output included) [bytes].
MAX_FILE_BYTES = 1 << 20


class _Channel:
    """Writes events as JSON messages on a :class:`multiprocessing.connection.Connection`."""

    def __init__(self, connection):
        self.connection = connection

    def send(self, event: str, **fields) -> None:
        self.connection.send_bytes(json.dumps({"event": event, **fields}).encode())


def _format_bytes(n: int) -> str:
    return format_bytes(n)


def _result_fields(result, seconds: float, memory_bytes: int | None) -> dict:
    diagnosis = result.diagnosis
    if result.kind == "memory" and memory_bytes:
        diagnosis = f"memory limit exceeded ({_format_bytes(memory_bytes)})"
    return {"passed": bool(result.passed), "kind": result.kind, "diagnosis": diagnosis,
            "message": str(result), "seconds": seconds}


def serve(request: dict, channel) -> None:
    """Check one submission as the request says, reporting on ``channel`` (see module notes)."""
    channel.send("ready")
    seed = int(request.get("seed", 0))
    try:
        definitions = extract_definitions(request["path"])
        namespace, errors = execute_definitions(definitions)
    except SubmissionError as exc:
        channel.send("unreadable", message=str(exc), reason=exc.reason)
        return
    except MemoryError:
        channel.send("unreadable", message="reading the file exceeded the memory limit", reason="too large")
        return
    found = [name for name in EXERCISES if callable(namespace.get(name))]
    channel.send("loaded", found=found, warnings=definitions.warnings + errors, dropped=definitions.dropped)
    wanted = request.get("exercises")
    names = found if wanted is None else [name for name in wanted if name in EXERCISES]
    skip = set(request.get("skip", ()))
    for name in names:
        if name in skip:
            continue
        channel.send("start", exercise=name)
        start = time.perf_counter()
        function = namespace.get(name)
        if not callable(function):
            result = CheckResult(name, False, 0, 0, kind="missing",
                                 message=f"No function named `{name}` in {os.path.basename(request['path'])}: the "
                                         "function name is the contract — keep the name of the stub.")
        else:
            try:
                result = EXERCISES[name].checker(function, seed=seed)
            except MemoryError as exc:
                result = CheckResult(name, False, 0, 0, kind="memory", detail="MemoryError",
                                     message=f"Your function raised MemoryError: {exc}")
            except BaseException as exc:  # SystemExit, KeyboardInterrupt raised by the student's code
                result = CheckResult(name, False, 0, 0, kind="exception", detail=type(exc).__name__,
                                     message=f"Your function raised {type(exc).__name__}: {exc}")
        channel.send("result", exercise=name, **_result_fields(result, time.perf_counter() - start,
                                                                request.get("memory_bytes")))
    channel.send("done")


def child_main(request: dict, connection, workdir: str, stderr_path: str) -> None:
    """Entry point of the checking process (see module notes)."""
    os.setsid()
    os.chdir(workdir)
    os.environ["MPLBACKEND"] = "Agg"
    devnull = os.open(os.devnull, os.O_RDWR)
    os.dup2(devnull, 0)
    os.dup2(devnull, 1)
    err = os.open(stderr_path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    os.dup2(err, 2)
    sys.stderr = open(2, "w", encoding="utf-8", errors="replace", closefd=False, buffering=1)
    sys.stdout = open(1, "w", encoding="utf-8", errors="replace", closefd=False)
    faulthandler.enable(file=sys.stderr)
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # a write past the cap fails instead of killing the process
    resource.setrlimit(resource.RLIMIT_FSIZE, (MAX_FILE_BYTES, MAX_FILE_BYTES))
    resource.setrlimit(resource.RLIMIT_CORE, (0, 0))
    memory_bytes = request.get("memory_bytes")
    if memory_bytes:
        resource.setrlimit(resource.RLIMIT_AS, (int(memory_bytes), int(memory_bytes)))
    serve(request, _Channel(connection))
    connection.close()
