"""The process that checks one submission, under a memory limit: ``python -m kincal.exercises.sandbox FD``.

:mod:`kincal.exercises.grading` starts one such process per submission, in a
new session (its own process group) and an empty working folder, and kills
the whole group when a check overruns its wall-clock time limit.  The process

1. reads one JSON request from stdin: ``{"path", "exercises" (list or null:
   every exercise the file defines), "seed", "memory_bytes", "skip"}``;
2. imports the checkers, then caps its own address space with
   ``resource.setrlimit(RLIMIT_AS, memory_bytes)`` (the limit therefore
   includes the interpreter, numpy and the checkers, about 0.2–0.3 GB), and
   disables core dumps;
3. extracts the submission's definitions (:mod:`kincal.exercises.submission`)
   and executes them;
4. runs the checker of each exercise in turn.

It reports on the pipe ``FD`` (never on stdout, which the student's code may
print to), one JSON object per line: ``ready``, then ``loaded`` (names found,
warnings) or ``unreadable`` (message), then ``start``/``result`` for each
exercise, then ``done``.  A crash, a ``MemoryError`` the interpreter cannot
survive or an ``os._exit`` ends the stream early; the parent sees it and
reports the exercise that was running.
"""

from __future__ import annotations

import faulthandler
import json
import os
import resource
import sys
import time


def _send(stream, event: str, **fields) -> None:
    stream.write(json.dumps({"event": event, **fields}) + "\n")
    stream.flush()


def _limit_memory(memory_bytes: int | None) -> None:
    resource.setrlimit(resource.RLIMIT_CORE, (0, 0))
    if memory_bytes:
        resource.setrlimit(resource.RLIMIT_AS, (int(memory_bytes), int(memory_bytes)))


def _result_fields(result, seconds: float, memory_bytes: int | None) -> dict:
    diagnosis = result.diagnosis
    if result.kind == "memory" and memory_bytes:
        from kincal.exercises.grading import format_bytes

        diagnosis = f"memory limit exceeded ({format_bytes(memory_bytes)})"
    return {"passed": bool(result.passed), "kind": result.kind, "diagnosis": diagnosis,
            "message": str(result), "seconds": seconds}


def serve(request: dict, channel) -> None:
    """Check one submission as the request says, reporting on ``channel`` (see module notes)."""
    # Heavy imports before the memory limit, so they are paid once and never fail under it.
    import numpy  # noqa: F401
    import scipy.linalg  # noqa: F401

    from kincal.exercises import EXERCISES
    from kincal.exercises.checking import CheckResult
    from kincal.exercises.grading import format_bytes  # noqa: F401 - imported before the memory limit
    from kincal.exercises.submission import SubmissionError, execute_definitions, extract_definitions

    _limit_memory(request.get("memory_bytes"))
    _send(channel, "ready")
    seed = int(request.get("seed", 0))
    try:
        definitions = extract_definitions(request["path"])
        namespace, errors = execute_definitions(definitions)
    except SubmissionError as exc:
        _send(channel, "unreadable", message=str(exc), reason=exc.reason)
        return
    except MemoryError:
        _send(channel, "unreadable", message="reading the file exceeded the memory limit", reason="too large")
        return
    found = [name for name in EXERCISES if callable(namespace.get(name))]
    _send(channel, "loaded", found=found, warnings=definitions.warnings + errors, dropped=definitions.dropped)
    wanted = request.get("exercises")
    names = found if wanted is None else [name for name in wanted if name in EXERCISES]
    skip = set(request.get("skip", ()))
    for name in names:
        if name in skip:
            continue
        _send(channel, "start", exercise=name)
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
        _send(channel, "result", exercise=name, **_result_fields(result, time.perf_counter() - start, request.get("memory_bytes")))
    _send(channel, "done")


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    channel = os.fdopen(int(argv[0]), "w", encoding="utf-8", buffering=1)
    faulthandler.enable(file=sys.stderr)
    request = json.loads(sys.stdin.readline())
    serve(request, channel)
    channel.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
