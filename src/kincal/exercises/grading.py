"""Grading a folder of student notebooks: ``kincal exercises grade FOLDER --out grades.csv``.

One file per student (any name; the student is the file stem).  Each
submission is checked in its own process (:mod:`kincal.exercises.sandbox`):

* only the notebook's definitions are executed (imports, functions, classes,
  literal constants — :mod:`kincal.exercises.submission`), never its other
  cells;
* the process is forked from a fork server that has imported numpy, scipy,
  pandas, matplotlib and the checkers once (a check costs a fork, about
  0.1 s, not an interpreter start and two seconds of imports); it runs in a
  new session, in an empty temporary working folder, with its address space
  capped (``RLIMIT_AS``, ``memory_bytes``), files capped at 1 MB and one BLAS
  thread;
* each check has a wall-clock limit (``time_limit`` seconds, loading the
  definitions included); when it runs over, the whole process group is
  killed (``SIGKILL``) and the exercise is reported as ``timeout``;
* when the process dies during a check (a segmentation fault, ``os._exit``,
  an allocation the interpreter cannot survive) the exercise is reported as
  ``crash`` (or ``memory``), and a fresh process checks the remaining
  exercises of that student;
* up to ``jobs`` submissions are checked at once.

Which exercises: those of every chapter that at least one submission
attempts (defines one of its functions), or the chapters given.  Every
student gets one row per exercise; an exercise whose function a notebook
does not define is ``missing``; a file that is not a notebook is
``unreadable`` on every row.

:func:`grade_folder` returns the rows; :func:`summarise` the per-exercise
summary; :func:`write_csv` writes a table atomically (temporary file, then
``os.replace``).
"""

from __future__ import annotations

import csv
import json
import os
import signal
import tempfile
import sys
import threading
import time
import types
from collections import Counter, deque
from concurrent.futures import ThreadPoolExecutor, as_completed
from contextlib import contextmanager
from dataclasses import asdict, dataclass
from pathlib import Path

from kincal.exercises.registry import EXERCISES

__all__ = ["GRADE_COLUMNS", "SUMMARY_COLUMNS", "GradeRow", "GradingError", "find_submissions", "format_bytes",
           "grade_folder", "grade_submission", "parse_memory", "summarise", "write_csv"]

#: Columns of the grade sheet.
GRADE_COLUMNS = ("student", "exercise", "passed", "diagnosis", "seconds", "kind", "file", "details")
#: Columns of the per-exercise summary.
SUMMARY_COLUMNS = ("exercise", "chapter", "students", "passed", "failed", "pass_rate", "most_common_diagnosis",
                   "most_common_count")

#: Environment of the checking processes: one thread per BLAS library (jobs run in parallel).
_THREAD_ENV = {name: "1" for name in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS",
                                      "NUMEXPR_NUM_THREADS", "VECLIB_MAXIMUM_THREADS")}


class GradingError(RuntimeError):
    """The grader itself failed (not a student's submission): the checking process could not start."""


@dataclass
class GradeRow:
    """One row of the grade sheet: one student and one exercise."""

    student: str
    exercise: str
    passed: bool
    diagnosis: str
    seconds: float
    kind: str
    file: str
    details: str = ""


def parse_memory(text: str) -> int:
    """``"1GiB"``, ``"512MiB"``, ``"2G"``, ``"1500MB"`` or bytes → bytes.

    Raises
    ------
    ValueError
        Unknown unit, or a non-positive size.
    """
    units = {"": 1, "b": 1, "k": 1024, "kib": 1024, "kb": 1000, "m": 1024**2, "mib": 1024**2, "mb": 1000**2,
             "g": 1024**3, "gib": 1024**3, "gb": 1000**3, "t": 1024**4, "tib": 1024**4, "tb": 1000**4}
    s = str(text).strip().lower().replace(" ", "")
    number = s.rstrip("kmgtib")
    unit = s[len(number):]
    try:
        value = float(number)
    except ValueError:
        value = float("nan")
    if unit not in units or not value > 0:
        raise ValueError(f"memory limit {text!r}: expected a size such as 1GiB, 512MiB or 2G")
    return int(value * units[unit])


def format_bytes(n: int) -> str:
    """``1073741824`` → ``"1 GiB"``."""
    for unit, size in (("GiB", 1024**3), ("MiB", 1024**2), ("KiB", 1024)):
        if n >= size:
            value = n / size
            return f"{value:.3g} {unit}"
    return f"{n} B"


def find_submissions(folder) -> list[Path]:
    """The notebooks (``*.ipynb``) directly in ``folder``, sorted by name; hidden files and checkpoints excluded."""
    folder = Path(folder)
    return sorted(p for p in folder.iterdir()
                  if p.suffix == ".ipynb" and p.is_file() and not p.name.startswith("."))


# --------------------------------------------------------------------------- one submission


def _signal_name(returncode: int) -> str:
    if returncode < 0:
        try:
            name = signal.Signals(-returncode).name
        except ValueError:
            name = f"signal {-returncode}"
        meaning = {"SIGSEGV": "segmentation fault", "SIGABRT": "abort", "SIGKILL": "killed", "SIGBUS": "bus error",
                   "SIGFPE": "arithmetic error", "SIGILL": "illegal instruction"}.get(name)
        return f"killed by {name}" + (f" ({meaning})" if meaning else "")
    return f"exited with code {returncode}"


#: Modules the fork server imports once, so that no check pays for them: the checkers, and what student
#: notebooks import at top level (a notebook's imports are executed; those of an open part too).
PRELOAD = ("kincal.exercises.sandbox", "scipy.stats", "scipy.optimize", "kincal.calibration.workflow", "kincal.dataset",
           "kincal.simulation", "pandas", "matplotlib.pyplot")

_FORKSERVER_LOCK = threading.Lock()
_CONTEXT = None


@contextmanager
def _main_module_hidden():
    """Hide the caller's ``__main__`` from :mod:`multiprocessing` while a process starts.

    Otherwise every checking process would re-run the main script of the
    program that grades (multiprocessing's "main module fix-up"): a teacher's
    grading script without an ``if __name__ == "__main__":`` guard would run
    again in each child.  The checking processes need nothing from it.  Call
    with ``_FORKSERVER_LOCK`` held.
    """
    main = sys.modules.get("__main__")
    sys.modules["__main__"] = types.ModuleType("__main__")  # no __file__, no __spec__: nothing to fix up
    try:
        yield
    finally:
        if main is not None:
            sys.modules["__main__"] = main


def _context():
    """The ``forkserver`` multiprocessing context, its server started once with the checkers preloaded."""
    global _CONTEXT
    with _FORKSERVER_LOCK:
        if _CONTEXT is None:
            import multiprocessing
            import multiprocessing.forkserver

            context = multiprocessing.get_context("forkserver")
            context.set_forkserver_preload(list(PRELOAD))
            server_env = {**_THREAD_ENV, "MPLBACKEND": "Agg"}
            saved = {name: os.environ.get(name) for name in server_env}
            os.environ.update(server_env)  # the server imports numpy now: one BLAS thread per check
            try:
                with _main_module_hidden():
                    multiprocessing.forkserver.ensure_running()
            except Exception as exc:  # pragma: no cover - an installation problem
                raise GradingError(f"cannot start the fork server of the checking processes: {exc}") from exc
            finally:
                for name, value in saved.items():
                    if value is None:
                        os.environ.pop(name, None)
                    else:
                        os.environ[name] = value
            _CONTEXT = context
    return _CONTEXT


class _Worker:
    """One checking process (forked by the fork server) and its event stream."""

    def __init__(self, request: dict):
        # here: sandbox imports this module, and loads numpy and scipy for the fork server
        from kincal.exercises import sandbox

        context = _context()
        self.workdir = tempfile.TemporaryDirectory(prefix="kincal-grade-")
        self.stderr_path = os.path.join(self.workdir.name, ".stderr")
        self.receiver, sender = context.Pipe(duplex=False)
        self.process = context.Process(target=sandbox.child_main, daemon=True,
                                       args=(request, sender, os.path.join(self.workdir.name, "work"),
                                             self.stderr_path))
        os.mkdir(os.path.join(self.workdir.name, "work"))
        try:
            with _FORKSERVER_LOCK, _main_module_hidden():
                self.process.start()
        except OSError as exc:
            self.workdir.cleanup()
            raise GradingError(f"cannot start the checking process: {exc}") from exc
        finally:
            sender.close()
        self.stderr_tail: list[str] = []

    def next_event(self, deadline: float) -> dict | None:
        """The next event, ``None`` if the process ended first; raises ``TimeoutError`` at ``deadline``."""
        remaining = deadline - time.monotonic()
        if remaining <= 0 or not self.receiver.poll(remaining):
            raise TimeoutError
        try:
            return json.loads(self.receiver.recv_bytes())
        except (EOFError, OSError):
            return None
        except (json.JSONDecodeError, UnicodeDecodeError):
            return None  # not one of ours: treat as the end of the stream

    def _killpg(self):
        pid = self.process.pid
        if pid is None:
            return
        for kill in (lambda: os.killpg(pid, signal.SIGKILL), lambda: os.kill(pid, signal.SIGKILL)):
            try:
                kill()
            except (ProcessLookupError, PermissionError):
                pass

    def kill(self):
        """Kill the whole process group and reap it."""
        self._killpg()
        self.close()

    def close(self) -> int:
        self.process.join(timeout=10)
        if self.process.exitcode is None:
            self._killpg()
            self.process.join()
        self._killpg()  # children the student's code may have left behind in its group
        returncode = self.process.exitcode
        self.receiver.close()
        try:
            with open(self.stderr_path, encoding="utf-8", errors="replace") as handle:
                self.stderr_tail = [line.rstrip()[:300] for line in deque(handle, maxlen=40)]
        except OSError:
            self.stderr_tail = []
        self.process.close()
        self.workdir.cleanup()
        return returncode

    def crash_text(self, returncode: int, filename: str = "") -> str:
        """How the process ended, with the lines of its error output that point at the student's code."""
        tail = [line for line in self.stderr_tail if line.strip()]
        text = _signal_name(returncode)
        relevant = [line for line in tail if "Fatal Python error" in line or (filename and f"<{filename}" in line)]
        shown = relevant[:8] or tail[-8:]
        if shown:
            text += "; error output:\n  " + "\n  ".join(line.strip() for line in shown)
        return text

    def ran_out_of_memory(self) -> bool:
        return any("MemoryError" in line or "bad_alloc" in line or "Cannot allocate memory" in line
                   for line in self.stderr_tail)


def grade_submission(path, exercises=None, *, seed: int = 0, time_limit: float = 60.0,
                     memory_bytes: int | None = 2 * 1024**3) -> dict:
    """Check one submission in sandboxed processes (see module notes).

    Parameters
    ----------
    path : str or Path
        The student's notebook.
    exercises : list of str, optional
        Exercise functions to check; default every exercise the file defines.
    seed : int
        Seed of the checkers' test inputs (the teacher's, not the notebook's).
    time_limit : float
        Wall-clock limit of each check [s]; also of loading the definitions.
    memory_bytes : int or None
        Address-space limit of the checking process [bytes].

    Returns
    -------
    dict
        ``found`` (exercise functions the file defines, or None if unreadable),
        ``unreadable`` (message or None), ``warnings`` (list of str) and
        ``results`` (``{exercise: GradeRow fields without student}``).

    Raises
    ------
    GradingError
        The checking process could not start (an installation problem, not the student's).
    """
    path = Path(path).absolute()
    limit_text = f"{time_limit:g} s"
    memory_text = format_bytes(memory_bytes) if memory_bytes else "no limit"
    out = {"found": None, "unreadable": None, "warnings": [], "results": {}}
    wanted = None if exercises is None else list(exercises)

    def record(name, passed, kind, diagnosis, seconds, details=""):
        out["results"][name] = {"exercise": name, "passed": passed, "kind": kind, "diagnosis": diagnosis,
                                "seconds": round(float(seconds), 3), "details": details}

    for _attempt in range(len(EXERCISES) + 2):
        request = {"path": str(path), "exercises": wanted, "seed": int(seed), "memory_bytes": memory_bytes,
                   "skip": sorted(out["results"])}
        worker = _Worker(request)
        last = time.monotonic()
        current, current_start = None, None
        phase = "starting"
        try:
            while True:
                if phase == "starting":
                    deadline = last + max(time_limit, 60.0)  # interpreter and imports: the grader's cost
                else:
                    deadline = (current_start if current else last) + time_limit
                event = worker.next_event(deadline)
                last = time.monotonic()
                if event is None:
                    break
                kind = event.get("event")
                if kind == "ready":
                    phase = "loading"
                elif kind == "unreadable":
                    out["unreadable"] = event["message"]
                    out["load_failure"] = ("unreadable", f"unreadable notebook: {event.get('reason', 'unknown')}")
                    phase = "done"
                elif kind == "loaded":
                    phase = "checking"
                    out["found"] = list(event["found"])
                    out["warnings"] = list(event["warnings"])
                    if wanted is None:
                        wanted = list(event["found"])
                elif kind == "start":
                    current, current_start = event["exercise"], time.monotonic()
                elif kind == "result":
                    record(event["exercise"], event["passed"], event["kind"], event["diagnosis"],
                           time.monotonic() - current_start, event["message"])
                    current = None
                elif kind == "done":
                    phase = "done"
        except TimeoutError:
            worker.kill()
            if phase == "starting":
                raise GradingError(f"the checking process did not start within 60 s for {path.name}") from None
            if current is None and phase == "checking":
                continue  # stalled between two checks (not the student's code): a fresh process
            if current is None:  # while loading the definitions: nothing of this file can be checked
                message = (f"loading the notebook's definitions took longer than the time limit ({limit_text}); "
                           "a decorator or a default argument value that runs forever?")
                out["unreadable"] = message
                out["load_failure"] = ("timeout", f"time limit exceeded ({limit_text}) while loading")
                break
            record(current, False, "timeout", f"time limit exceeded ({limit_text})", time.monotonic() - current_start,
                   f"The check of `{current}` did not finish within {limit_text} and was stopped: an infinite loop, "
                   "or code far slower than needed (a Python loop over poses or particles?).")
            continue  # a fresh process for the remaining exercises
        returncode = worker.close()
        if phase == "done":
            break
        if phase == "starting":
            raise GradingError(f"the checking process failed before reading {path.name}: "
                               f"{worker.crash_text(returncode, path.name)}")
        memory = worker.ran_out_of_memory()
        what = f"memory limit exceeded ({memory_text})" if memory else f"crashed ({_signal_name(returncode)})"
        if current is None:
            out["unreadable"] = f"the process {'ran out of memory' if memory else 'crashed'} while loading the " \
                                f"notebook's definitions: {worker.crash_text(returncode, path.name)}"
            out["load_failure"] = ("memory" if memory else "crash", what + " while loading")
            break
        record(current, False, "memory" if memory else "crash", what, time.monotonic() - current_start,
               f"The process checking `{current}` died: {worker.crash_text(returncode, path.name)}")
    return out


# --------------------------------------------------------------------------- a folder


def grade_folder(folder, *, chapters=None, seed: int = 0, time_limit: float = 60.0,
                 memory_bytes: int | None = 2 * 1024**3, jobs: int = 1, progress=None) -> list[GradeRow]:
    """Grade every notebook of ``folder``; one :class:`GradeRow` per student and exercise.

    Parameters
    ----------
    folder : str or Path
    chapters : iterable of int, optional
        Exercises of these chapters; default the chapters any submission attempts.
    seed, time_limit, memory_bytes
        As in :func:`grade_submission`.
    jobs : int
        Submissions checked at once.
    progress : callable ``(path, outcome) -> None``, optional
        Called as each submission is checked, in completion order, with the
        dict :func:`grade_submission` returns.

    Returns
    -------
    list of GradeRow
        Sorted by student, exercises in book order.
    """
    submissions = find_submissions(folder)
    if chapters:
        chapters = set(chapters)
        wanted = [name for name, e in EXERCISES.items() if e.chapter in chapters]
    else:
        wanted = None

    def one(path):
        return path, grade_submission(path, wanted, seed=seed, time_limit=time_limit, memory_bytes=memory_bytes)

    outcomes = {}
    with ThreadPoolExecutor(max_workers=max(1, int(jobs))) as pool:
        futures = [pool.submit(one, path) for path in submissions]
        for future in as_completed(futures):
            path, outcome = future.result()
            outcomes[path] = outcome
            if progress is not None:
                progress(path, outcome)
    if wanted is None:
        attempted = {EXERCISES[name].chapter for o in outcomes.values() for name in (o["found"] or ())}
        wanted = [name for name, e in EXERCISES.items() if e.chapter in attempted]
    rows = []
    for path in submissions:
        rows.extend(_rows_for(path, outcomes[path], wanted))
    return rows


def _rows_for(path: Path, outcome: dict, wanted: list[str]) -> list[GradeRow]:
    student = path.stem
    warnings = "; ".join(outcome["warnings"])
    if outcome["unreadable"]:
        kind, diagnosis = outcome.get("load_failure", ("unreadable", "unreadable notebook"))
        return [GradeRow(student, name, False, diagnosis, 0.0, kind, path.name, outcome["unreadable"])
                for name in (wanted or [""])]
    if not wanted:
        return [GradeRow(student, "", False, "no exercise functions found", 0.0, "missing", path.name, warnings)]
    rows = []
    for name in wanted:
        result = outcome["results"].get(name)
        if result is None:
            hint = f" ({warnings})" if warnings else ""
            rows.append(GradeRow(student, name, False, "function missing", 0.0, "missing", path.name,
                                 f"No function named `{name}` in {path.name}{hint}."))
            continue
        details = result["details"] + (f"\nNotes on the notebook: {warnings}" if warnings else "")
        rows.append(GradeRow(student, name, result["passed"], result["diagnosis"], result["seconds"], result["kind"],
                             path.name, details))
    return rows


def summarise(rows: list[GradeRow]) -> list[dict]:
    """Per exercise: students, passed, failed, pass rate and the most common diagnosis among the failures.

    Ties between diagnoses are broken alphabetically, so the summary does not depend on the order of the rows.
    """
    by_exercise: dict[str, list[GradeRow]] = {}
    for row in rows:
        by_exercise.setdefault(row.exercise, []).append(row)
    out = []
    for name, group in by_exercise.items():
        n_passed = sum(r.passed for r in group)
        failures = Counter(r.diagnosis for r in group if not r.passed)
        # most frequent first; among equally frequent diagnoses, the alphabetically first (deterministic)
        common, count = min(failures.items(), key=lambda kv: (-kv[1], kv[0])) if failures else ("", 0)
        exercise = EXERCISES.get(name)
        out.append({"exercise": name, "chapter": exercise.chapter if exercise else "", "students": len(group),
                    "passed": n_passed, "failed": len(group) - n_passed,
                    "pass_rate": round(n_passed / len(group), 3), "most_common_diagnosis": common,
                    "most_common_count": count})
    return out


def write_csv(path, rows, columns) -> Path:
    """Write ``rows`` (dicts or :class:`GradeRow`) as CSV, atomically: a temporary file beside ``path``, then ``os.replace``."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".partial", dir=path.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8", newline="") as handle:
            writer = csv.DictWriter(handle, fieldnames=list(columns))
            writer.writeheader()
            for row in rows:
                writer.writerow(asdict(row) if isinstance(row, GradeRow) else row)
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise
    return path
