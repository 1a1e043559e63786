"""Grading a folder of student notebooks: ``kincal exercises grade FOLDER --out grades.csv``.

One file per student (any name ending in ``.ipynb``, in any case; the student
is the file stem); every other entry of the folder gets a row saying why it
is not graded (:func:`survey_folder`).  Each notebook is copied first
(:func:`snapshot`: no link followed, no FIFO opened), then checked in two
processes:

* the **grading process** (this one) runs the checkers, the reference
  solutions and the comparison.  The student's function is a proxy
  (:func:`_proxy`): each call sends the inputs to the student process and
  receives the output as plain JSON (:func:`kincal.exercises.sandbox.decode`
  accepts numbers, strings, numeric arrays, tuples, lists and dicts only);
* a **student process** per exercise (:mod:`kincal.exercises.sandbox`),
  forked from a fork server that has imported numpy, scipy, pandas and
  matplotlib — never the checkers — executes only the notebook's definitions
  (imports, functions, classes, constants: :mod:`kincal.exercises.submission`)
  in a throw-away folder holding the private copy, in a new session, with its
  address space capped (``RLIMIT_AS``, ``memory_bytes``), files capped at
  1 MiB, one BLAS thread, ``kincal.exercises`` refused and, where the kernel
  offers Landlock, no file access outside the Python installation and that
  folder.

Imports of the reference solutions are found on the syntax tree and by the
student process's import hook; the exercise is then ``reference``
("imports the reference solutions").  Each exercise is checked at ``seeds``
seeds; the student's code for one exercise has ``time_limit`` seconds, all
seeds together (loading the definitions has as long); when it runs over, the
process group is killed and the exercise is ``timeout``.  When the process
dies (a segmentation fault, ``os._exit``, an allocation it cannot survive)
the exercise is ``crash`` (or ``memory``).  Up to ``jobs`` submissions are
checked at once.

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

import builtins
import errno
import inspect
import json
import os
import pickle
import re
import shutil
import signal
import stat
import sys
import tempfile
import threading
import time
import types
from collections import Counter, deque
from concurrent.futures import ThreadPoolExecutor, as_completed
from contextlib import contextmanager
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from kincal.exercises import load_exercises
from kincal.exercises.analysis import explicit_inverses, reference_uses
from kincal.exercises.checking import KIND_NAMES
from kincal.io import csv as io_csv

__all__ = ["GRADE_COLUMNS", "SUMMARY_COLUMNS", "GradeRow", "GradingError", "find_submissions", "format_bytes",
           "grade_folder", "grade_submission", "summarise", "write_csv"]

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


def format_bytes(n: int) -> str:
    """``1073741824`` → ``"1 GiB"``."""
    for unit, size in (("GiB", 1024**3), ("MiB", 1024**2), ("KiB", 1024)):
        if n >= size:
            value = n / size
            return f"{value:.3g} {unit}"
    return f"{n} B"


#: Entry of the folder Jupyter keeps for itself, never a submission.
_JUPYTER_FOLDERS = (".ipynb_checkpoints",)
#: Largest notebook the grader reads [bytes].
MAX_NOTEBOOK_BYTES = 32 << 20


def survey_folder(folder) -> list[tuple[Path, str | None]]:
    """Every entry of ``folder`` (``.ipynb_checkpoints`` excepted), sorted by name, with why it is refused.

    Returns
    -------
    list of (Path, str or None)
        ``None`` for a notebook to grade (a regular file whose name ends in
        ``.ipynb``, in any case: ``Eve.IPYNB``); otherwise the reason it is not
        graded: a symbolic link (never followed), a folder, a special file
        (FIFO, socket, device), or a file that is not a notebook.
    """
    folder = Path(folder)
    out = []
    for name in sorted(os.listdir(folder)):
        if name in _JUPYTER_FOLDERS:
            continue
        path = folder / name
        try:
            mode = os.lstat(path).st_mode
        except OSError as exc:
            out.append((path, f"unreadable ({exc.strerror})"))
            continue
        if stat.S_ISLNK(mode):
            out.append((path, "a symbolic link: not followed (hand in the notebook itself)"))
        elif stat.S_ISDIR(mode):
            out.append((path, "a folder, not a notebook"))
        elif not stat.S_ISREG(mode):
            what = ("a FIFO (named pipe)" if stat.S_ISFIFO(mode) else "a socket" if stat.S_ISSOCK(mode)
                    else "a device" if stat.S_ISCHR(mode) or stat.S_ISBLK(mode) else "not a regular file")
            out.append((path, f"a special file: {what}"))
        elif not name.lower().endswith(".ipynb"):
            out.append((path, "not a notebook (only *.ipynb files are graded)"))
        else:
            out.append((path, None))
    return out


def find_submissions(folder) -> list[Path]:
    """The notebooks :func:`survey_folder` accepts, sorted by name."""
    return [path for path, refused in survey_folder(folder) if refused is None]


def snapshot(path, destination) -> Path:
    """Copy the notebook ``path`` to ``destination`` without following a link or blocking on a FIFO.

    Raises
    ------
    SubmissionError
        The file cannot be read, is not a regular file, or is larger than :data:`MAX_NOTEBOOK_BYTES`.
    """
    from kincal.exercises.submission import SubmissionError

    path = Path(path)
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NOFOLLOW | os.O_NONBLOCK | os.O_CLOEXEC)
    except OSError as exc:
        raise SubmissionError(f"{path.name}: cannot be read ({exc.strerror})", "cannot be read") from None
    try:
        info = os.fstat(fd)
        if not stat.S_ISREG(info.st_mode):
            raise SubmissionError(f"{path.name}: not a regular file", "not a regular file")
        if info.st_size > MAX_NOTEBOOK_BYTES:
            raise SubmissionError(f"{path.name}: {format_bytes(info.st_size)}, more than the "
                                  f"{format_bytes(MAX_NOTEBOOK_BYTES)} a notebook may have", "too large")
        with os.fdopen(fd, "rb", closefd=False) as handle:
            data = handle.read(MAX_NOTEBOOK_BYTES + 1)
    except OSError as exc:
        raise SubmissionError(f"{path.name}: cannot be read ({exc.strerror})", "cannot be read") from None
    finally:
        os.close(fd)
    destination = Path(destination)
    destination.write_bytes(data)
    return destination


# --------------------------------------------------------------------------- one submission


def _signal_name(returncode: int | None) -> str:
    if returncode is None:
        return "still running"
    if returncode < 0:
        try:
            name = signal.Signals(-returncode).name
        except ValueError:
            name = f"signal {-returncode}"
        meaning = {"SIGSEGV": "segmentation fault", "SIGABRT": "abort", "SIGKILL": "killed", "SIGBUS": "bus error",
                   "SIGFPE": "arithmetic error", "SIGILL": "illegal instruction"}.get(name)
        return f"killed by {name}" + (f" ({meaning})" if meaning else "")
    return f"exited with code {returncode}"


#: Modules the fork server imports once, so that no student process pays for them: what student notebooks
#: import at top level.  Never the checkers nor the reference solutions: the student processes are forked
#: from this server, and must not find them in their memory.
PRELOAD = ("kincal.exercises.sandbox", "scipy.linalg", "scipy.stats", "scipy.optimize", "kincal.arm.workflow",
           "kincal.formats.dataset", "pandas", "matplotlib.pyplot")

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
    """The ``forkserver`` multiprocessing context, its server started once with :data:`PRELOAD` imported."""
    global _CONTEXT
    with _FORKSERVER_LOCK:
        if _CONTEXT is None:
            import multiprocessing
            import multiprocessing.forkserver

            context = multiprocessing.get_context("forkserver")
            context.set_forkserver_preload(list(PRELOAD))
            # one malloc arena per thread would reserve 64 MiB of address space each (RLIMIT_AS)
            server_env = {**_THREAD_ENV, "MPLBACKEND": "Agg", "MALLOC_ARENA_MAX": "2"}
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


class _Lost(BaseException):
    """The student process stopped answering (time limit, crash, memory, a malformed answer).

    A ``BaseException``: it passes through the checkers' ``except Exception``.
    """

    def __init__(self, kind: str, text: str):
        super().__init__(text)
        self.kind, self.text = kind, text


_EXCEPTION_TYPES: dict[str, type] = {}


def _student_exception(kind: str, type_name: str, message: str) -> BaseException:
    """An exception of the grading process standing for the one the student's code raised."""
    if kind == "not-implemented":
        return NotImplementedError(message)
    if kind == "memory":
        return MemoryError(message)
    name = type_name if type_name.isidentifier() else "Exception"
    builtin = getattr(builtins, name, None)
    if isinstance(builtin, type) and issubclass(builtin, Exception):
        try:
            return builtin(message)  # NameError, ValueError …: the checkers' diagnoses know them
        except TypeError:  # UnicodeDecodeError and the like need more arguments
            pass
    cls = _EXCEPTION_TYPES.setdefault(name, type(name, (Exception,), {"__module__": "submission"}))
    return cls(message)


def _write_back(original, after) -> None:
    """Copy an input as the student's function left it into the grader's copy (to detect mutations)."""
    if isinstance(original, np.ndarray):
        if isinstance(after, np.ndarray) and after.shape == original.shape and original.flags.writeable:
            try:
                original[...] = after
            except (TypeError, ValueError):
                pass
    elif isinstance(original, list) and isinstance(after, list):
        if len(original) == len(after):
            for k, (o, a) in enumerate(zip(original, after)):
                if isinstance(o, (np.ndarray, list, dict)):
                    _write_back(o, a)
                else:
                    original[k] = a
        else:
            original[:] = after
    elif isinstance(original, tuple) and isinstance(after, tuple) and len(original) == len(after):
        for o, a in zip(original, after):
            _write_back(o, a)
    elif isinstance(original, dict) and isinstance(after, dict):
        for key in original:
            if key in after:
                if isinstance(original[key], (np.ndarray, list, dict)):
                    _write_back(original[key], after[key])
                else:
                    original[key] = after[key]


class _Worker:
    """One student process (forked by the fork server), its throw-away folder and its pipe."""

    def __init__(self, request: dict, workdir: str):
        from kincal.exercises import sandbox

        context = _context()
        self.workdir = workdir
        self.stderr_path = os.path.join(workdir, ".stderr")
        self.connection, child_end = context.Pipe(duplex=True)
        self.process = context.Process(target=sandbox.child_main, daemon=True,
                                       args=(request, child_end, os.path.join(workdir, "work"), self.stderr_path))
        try:
            with _FORKSERVER_LOCK, _main_module_hidden():
                self.process.start()
        except OSError as exc:
            raise GradingError(f"cannot start the checking process: {exc}") from exc
        finally:
            child_end.close()
        self.stderr_tail: list[str] = []
        self.returncode = None
        self.reference_imports = 0

    def receive(self, deadline: float):
        """The next message ``(head, payload)``; raises ``TimeoutError`` at ``deadline``, ``EOFError`` if gone."""
        from kincal.exercises.sandbox import MAX_ANSWER_BYTES, ProtocolError

        remaining = deadline - time.monotonic()
        if remaining <= 0 or not self.connection.poll(remaining):
            raise TimeoutError
        try:
            data = self.connection.recv_bytes(MAX_ANSWER_BYTES + (1 << 20))
        except OSError as exc:
            raise EOFError(str(exc)) from None
        try:
            size = int.from_bytes(data[:4], "big")
            head = json.loads(data[4:4 + size])
        except (ValueError, UnicodeDecodeError):
            raise ProtocolError("malformed message") from None
        if not isinstance(head, dict) or not isinstance(head.get("answer"), str):
            raise ProtocolError("malformed message")
        attempts = head.get("reference_imports", 0)
        if isinstance(attempts, int) and attempts > self.reference_imports:
            self.reference_imports = attempts
        return head, data[4 + size:]

    def call(self, name: str, args, kwargs, budget: dict):
        """Call the student's ``name`` in the student process; its output, or the exception it raised.

        ``budget["left"]`` is the time the exercise may still take [s]; spent here.
        """
        from kincal.exercises.sandbox import ProtocolError, decode

        start = time.monotonic()
        try:
            self.connection.send_bytes(pickle.dumps({"op": "call", "name": name, "args": args, "kwargs": kwargs}))
            head, payload = self.receive(start + budget["left"])
        except TimeoutError:
            budget["left"] -= time.monotonic() - start
            raise _Lost("timeout", "") from None
        except (EOFError, OSError, BrokenPipeError):
            raise _Lost("crash", "") from None
        except ProtocolError as exc:
            raise _Lost("protocol", str(exc)) from None
        finally:
            budget["left"] -= time.monotonic() - start
        if head["answer"] == "raised":
            message = head.get("message") if isinstance(head.get("message"), str) else ""
            number = head.get("errno")
            if number == errno.EFBIG:
                from kincal.exercises.sandbox import MAX_FILE_BYTES

                message += (f" — the grader caps every file a submission writes at {format_bytes(MAX_FILE_BYTES)} "
                            "(RLIMIT_FSIZE); write less, or return the values instead of saving them")
            raise _student_exception(str(head.get("kind")), str(head.get("type", "Exception"))[:80], message)
        if head["answer"] != "returned":
            raise _Lost("protocol", f"unexpected message {head['answer']!r}")
        try:
            value = decode(payload)
        except ProtocolError as exc:
            raise _Lost("protocol", str(exc)) from None
        if not (isinstance(value, tuple) and len(value) == 3 and isinstance(value[1], tuple)
                and isinstance(value[2], dict)):
            raise _Lost("protocol", "answer is not (output, args, kwargs)")
        got, args_after, kwargs_after = value
        if len(args_after) == len(args):
            for original, after in zip(args, args_after):
                _write_back(original, after)
        _write_back(kwargs, kwargs_after)
        return got

    def _killpg(self):
        pid = self.process.pid
        if pid is None:
            return
        for kill in (lambda: os.killpg(pid, signal.SIGKILL), lambda: os.kill(pid, signal.SIGKILL)):
            try:
                kill()
            except (ProcessLookupError, PermissionError):
                pass

    def close(self, *, kill: bool = False) -> int | None:
        """Stop the process (and whatever it left in its group), read its error output; its exit code."""
        if self.process is None:
            return self.returncode
        if not kill:
            try:
                self.connection.send_bytes(pickle.dumps({"op": "exit"}))
            except OSError:
                pass
            self.process.join(timeout=2)
        self._killpg()
        self.process.join(timeout=10)
        self.returncode = self.process.exitcode
        self._killpg()  # children the student's code may have left behind in its group
        self.connection.close()
        try:
            with open(self.stderr_path, encoding="utf-8", errors="replace") as handle:
                self.stderr_tail = [line.rstrip()[:300] for line in deque(handle, maxlen=40)]
        except OSError:
            self.stderr_tail = []
        self.process.close()
        self.process = None
        return self.returncode

    def crash_text(self, filename: str = "") -> str:
        """How the process ended, with the lines of its error output that point at the student's code."""
        tail = [line for line in self.stderr_tail if line.strip()]
        text = _signal_name(self.returncode)
        relevant = [line for line in tail if "Fatal Python error" in line or (filename and f"<{filename}" in line)]
        shown = relevant[:8] or tail[-8:]
        if shown:
            text += "; error output:\n  " + "\n  ".join(line.strip() for line in shown)
        return text

    def ran_out_of_memory(self) -> bool:
        return any("MemoryError" in line or "bad_alloc" in line or "Cannot allocate memory" in line
                   for line in self.stderr_tail)


def _proxy(worker_box: list, name: str, parameters: list[str], budget: dict, definitions, inverses: list[str]):
    """A function of the grading process standing for the student's ``name``: each call runs in the student process."""

    def student_function(*args, **kwargs):
        try:
            return worker_box[0].call(name, args, kwargs, budget)
        except NameError as exc:
            missing = re.match(r"name '(\w+)' is not defined", str(exc))
            where = definitions.dropped_names.get(missing.group(1)) if missing else None
            if where:
                raise type(exc)(f"{exc} — `{missing.group(1)}` is assigned at top level ({where}), but grade does "
                                "not run that statement: it runs only imports, def and class statements, and "
                                "constants computed from literals with numpy, math or scipy. Compute the value "
                                "inside your function, or as such a constant.") from None
            raise

    student_function.__name__ = student_function.__qualname__ = name
    try:
        student_function.__signature__ = inspect.Signature(
            [inspect.Parameter(p, inspect.Parameter.POSITIONAL_OR_KEYWORD) for p in parameters])
    except (ValueError, TypeError):
        pass
    student_function.explicit_inverses = inverses
    return student_function


#: Seeds of the test inputs checked by default: ``seed, seed + 1, …`` (a seed-lucky answer fails).
DEFAULT_SEEDS = 3


def grade_submission(path, exercises=None, *, seed: int = 0, seeds: int = DEFAULT_SEEDS, time_limit: float = 60.0,
                     memory_bytes: int | None = 2 * 1024**3, copy=None, require_isolation: bool = False,
                     hidden=(), parent=None) -> dict:
    """Check one submission: its definitions in student processes, the checkers here (see module notes).

    Parameters
    ----------
    path : str or Path
        The student's notebook.
    exercises : list of str, optional
        Exercise functions to check; default every exercise the file defines.
    seed : int
        First seed of the checkers' test inputs (the teacher's, not the notebook's).
    seeds : int
        Number of seeds: each exercise is checked at ``seed, seed + 1, …, seed + seeds - 1``.
    time_limit : float
        Wall-clock limit of the student's code for each exercise, all seeds together [s]; also of
        loading the definitions.
    memory_bytes : int or None
        Address-space limit of the student process [bytes].
    copy : str or Path, optional
        A private copy of the notebook already taken (:func:`snapshot`); default: taken now.
    require_isolation : bool
        Refuse to run anything of the submission unless the student process restricted its file
        access with Landlock (:class:`GradingError` otherwise).
    hidden : sequence of str, optional
        Folders covered in the student process where it falls back on a mount namespace (without
        Landlock); the notebook's own folder always is.
    parent : str, optional
        Folder in which the throw-away folder is made (default: the system's temporary folder).

    Returns
    -------
    dict
        ``found`` (exercise functions the file defines, or None if unreadable),
        ``unreadable`` (message or None), ``warnings`` (list of str),
        ``isolation`` (the file-system isolation used) and
        ``results`` (``{exercise: GradeRow fields without student}``).

    Raises
    ------
    GradingError
        The checking process could not start (an installation problem, not the student's), or
        ``require_isolation`` and no isolation.
    """
    from kincal.exercises.submission import SubmissionError, extract_definitions

    exercises_by_name = load_exercises()
    path = Path(path).absolute()
    limit_text = f"{time_limit:g} s"
    memory_text = format_bytes(memory_bytes) if memory_bytes else "no limit"
    out = {"found": None, "unreadable": None, "warnings": [], "results": {}, "isolation": ""}
    with tempfile.TemporaryDirectory(prefix="kincal-grade-", dir=parent) as workdir:
        os.mkdir(os.path.join(workdir, "work"))
        private = Path(workdir, "work", path.name)
        try:
            if copy is None:
                snapshot(path, private)
            else:
                shutil.copyfile(copy, private)
            definitions = extract_definitions(private)
        except SubmissionError as exc:
            out["unreadable"] = str(exc)
            out["load_failure"] = ("unreadable", f"unreadable notebook: {exc.reason}")
            return out
        except (MemoryError, RecursionError):
            out["unreadable"] = f"{path.name}: too large or too deeply nested to read"
            out["load_failure"] = ("unreadable", "unreadable notebook: too large")
            return out
        wanted = list(exercises_by_name) if exercises is None else [n for n in exercises if n in exercises_by_name]
        request = {"cells": [(label, source, indexes) for label, source, _, indexes in definitions.cells],
                   "notebook": path.name, "memory_bytes": memory_bytes, "wanted": wanted,
                   "hidden": [str(path.parent), *map(str, hidden)]}
        out["warnings"] = list(definitions.warnings)
        if definitions.reference_imports:
            out["warnings"].append("imports of kincal.exercises not executed: " + "; ".join(definitions.reference_imports))

        def start():
            worker = _Worker(request, workdir)
            try:
                head, _ = worker.receive(time.monotonic() + max(time_limit, 60.0))
                if head["answer"] != "ready":
                    raise EOFError
                isolation = str(head.get("isolation", ""))
                if require_isolation and not isolation.startswith("Landlock"):
                    worker.close(kill=True)
                    raise GradingError(f"the student process for {path.name} could not restrict its file access "
                                       f"({isolation or 'no answer'}), and isolation is required: nothing of the "
                                       "submission was run")
                head, _ = worker.receive(time.monotonic() + time_limit)
            except TimeoutError:
                worker.close(kill=True)
                return worker, ("timeout", None)
            except Exception:  # EOFError, ProtocolError: died while loading
                worker.close(kill=True)
                return worker, ("crash", None)
            if head["answer"] != "loaded" or not isinstance(head.get("found"), dict):
                worker.close(kill=True)
                return worker, ("crash", None)
            return worker, ("loaded", head)

        worker, (state, loaded) = start()
        if state != "loaded":
            if state == "timeout":
                out["unreadable"] = (f"loading the notebook's definitions took longer than the time limit ({limit_text});"
                                     " a decorator or a default argument value that runs forever?")
                out["load_failure"] = ("timeout", f"time limit exceeded ({limit_text}) while loading")
            else:
                memory = worker.ran_out_of_memory()
                out["unreadable"] = (f"the process {'ran out of memory' if memory else 'crashed'} while loading the "
                                     f"notebook's definitions: {worker.crash_text(path.name)}")
                out["load_failure"] = ("memory" if memory else "crash",
                                       (f"memory limit exceeded ({memory_text})" if memory else
                                        f"crashed ({_signal_name(worker.returncode)})") + " while loading")
            return out
        found = {name: [str(p) for p in params if isinstance(p, str)] for name, params in loaded["found"].items()
                 if name in exercises_by_name and isinstance(params, list)}
        imported = {name for name in definitions.reference_names if name in exercises_by_name}
        if worker.reference_imports:  # an attempt while loading: the functions defined are all suspect
            imported |= {name for name in definitions.defined_names if name in exercises_by_name}
        for name in imported:  # `from kincal.exercises.solutions import sign_test`: graded as such
            found.setdefault(name, [])
        out["found"] = [name for name in exercises_by_name if name in found]
        out["isolation"] = str(loaded.get("isolation", ""))[:200]
        out["warnings"] += [str(e)[:400] for e in loaded.get("errors", []) if isinstance(e, str)][:20]
        at_load = worker.reference_imports
        names = out["found"] if exercises is None else [n for n in wanted if n in found]
        box = [worker]

        def record(name, passed, kind, diagnosis, seconds, details=""):
            out["results"][name] = {"exercise": name, "passed": passed, "kind": kind, "diagnosis": diagnosis,
                                    "seconds": round(float(seconds), 3), "details": details}

        try:
            for name in names:
                if box[0] is None:
                    box[0], (state, _) = start()
                    if state != "loaded":
                        record(name, False, state, f"{state} while reloading the definitions", 0.0)
                        box[0] = None
                        continue
                begin = time.monotonic()
                uses = ([f"`{name}` is imported from kincal.exercises"] if name in definitions.reference_names
                        else []) + reference_uses(name, definitions.nodes, definitions.reference_names)
                if at_load:
                    uses.append("an import of kincal.exercises was attempted while the notebook's definitions "
                                "were loaded (in a decorator or a default argument value)")
                if uses:
                    record(name, False, "reference", KIND_NAMES["reference"], 0.0,
                           "Refused: the submission uses the reference solutions or the checkers "
                           "(kincal.exercises): " + "; ".join(uses[:4]))
                    continue
                budget = {"left": float(time_limit)}
                function = _proxy(box, name, found[name], budget, definitions,
                                  explicit_inverses(name, definitions.nodes))
                before = box[0].reference_imports
                try:
                    result, at_seed = None, seed
                    for at_seed in range(seed, seed + max(1, int(seeds))):
                        result = exercises_by_name[name].checker(function, seed=at_seed)
                        if not result.passed:
                            break
                except _Lost as lost:
                    worker = box[0]
                    worker.close(kill=True)
                    box[0] = None
                    seconds = time.monotonic() - begin
                    if lost.kind == "timeout":
                        record(name, False, "timeout", f"time limit exceeded ({limit_text})", seconds,
                               f"The check of `{name}` did not finish within {limit_text} (the time its code may "
                               "take, all seeds together) and was stopped: an infinite loop, or code far slower than "
                               "needed (a Python loop over poses or particles?).")
                    elif lost.kind == "protocol":
                        record(name, False, "crash", "crashed (a malformed answer)", seconds,
                               f"The process checking `{name}` sent an answer the grader does not accept "
                               f"({lost.text}).")
                    else:
                        memory = worker.ran_out_of_memory()
                        record(name, False, "memory" if memory else "crash",
                               f"memory limit exceeded ({memory_text})" if memory
                               else f"crashed ({_signal_name(worker.returncode)})", seconds,
                               f"The process checking `{name}` died: {worker.crash_text(path.name)}")
                    continue
                seconds = time.monotonic() - begin
                # A fresh process for the next exercise: whatever this one left behind (a forked child, a
                # thread, a patched module, memory) cannot touch it.
                attempted = box[0].reference_imports > before
                box[0].close()
                box[0] = None
                if attempted:
                    record(name, False, "reference", KIND_NAMES["reference"], seconds,
                           "Refused: the function tried to import kincal.exercises (the reference solutions or the "
                           "checkers) while it was checked.")
                    continue
                diagnosis = result.diagnosis
                if result.kind == "memory" and memory_bytes:
                    diagnosis = f"memory limit exceeded ({memory_text})"
                n_seeds = max(1, int(seeds))
                details = (f"{result} (seed{'s' if n_seeds > 1 else ''} {seed}"
                           f"{f'–{seed + n_seeds - 1}' if n_seeds > 1 else ''})" if result.passed
                           else f"At seed {at_seed}: {result}")
                record(name, bool(result.passed), result.kind, diagnosis, seconds, details)
        finally:
            if box[0] is not None:
                box[0].close()
    return out


# --------------------------------------------------------------------------- a folder


def grade_folder(folder, *, chapters=None, seed: int = 0, seeds: int = DEFAULT_SEEDS, time_limit: float = 60.0,
                 memory_bytes: int | None = 2 * 1024**3, jobs: int = 1, progress=None,
                 require_isolation: bool = False) -> list[GradeRow]:
    """Grade every entry of ``folder``; one :class:`GradeRow` per student and exercise.

    Every notebook is first copied (:func:`snapshot`), so that no submission
    can change another before it is graded; every other entry gets one row
    saying why it is not graded (:func:`survey_folder`).

    Parameters
    ----------
    folder : str or Path
    chapters : iterable of int, optional
        Exercises of these chapters; default the chapters any submission attempts.
    seed, seeds, time_limit, memory_bytes, require_isolation
        As in :func:`grade_submission`.
    jobs : int
        Submissions checked at once.
    progress : callable ``(path, outcome) -> None``, optional
        Called as each submission is checked, in completion order, with the
        dict :func:`grade_submission` returns.

    Returns
    -------
    list of GradeRow
        Sorted by file name, exercises in book order.
    """
    from kincal.exercises.submission import SubmissionError

    exercises_by_name = load_exercises()
    entries = survey_folder(folder)
    if chapters:
        chapters = set(chapters)
        wanted = [name for name, e in exercises_by_name.items() if e.chapter in chapters]
    else:
        wanted = None
    outcomes = {}
    with tempfile.TemporaryDirectory(prefix="kincal-class-") as copies:
        copied = {}
        for k, (path, refused) in enumerate(entries):
            if refused is not None:
                continue
            target = Path(copies, f"{k:04d}.ipynb")
            try:
                copied[path] = snapshot(path, target)
            except SubmissionError as exc:
                outcomes[path] = {"found": None, "unreadable": str(exc), "warnings": [], "results": {},
                                  "load_failure": ("unreadable", f"unreadable notebook: {exc.reason}")}

        def one(path):
            return path, grade_submission(path, wanted, seed=seed, seeds=seeds, time_limit=time_limit,
                                          memory_bytes=memory_bytes, copy=copied[path],
                                          require_isolation=require_isolation, hidden=[copies], parent=copies)

        with ThreadPoolExecutor(max_workers=max(1, int(jobs))) as pool:
            futures = [pool.submit(one, path) for path in copied]
            for future in as_completed(futures):
                path, outcome = future.result()
                outcomes[path] = outcome
                if progress is not None:
                    progress(path, outcome)
    if wanted is None:
        attempted = {exercises_by_name[name].chapter for o in outcomes.values() for name in (o["found"] or ())}
        wanted = [name for name, e in exercises_by_name.items() if e.chapter in attempted]
    rows = []
    for path, refused in entries:
        if refused is not None:
            rows.append(GradeRow(path.stem if refused.startswith("not a notebook") else path.name, "", False,
                                 f"not graded: {refused}", 0.0, "refused", path.name,
                                 f"{path.name} is {refused}."))
        else:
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
        if row.exercise:  # entries refused as a whole (not a notebook, a link …) are no exercise's
            by_exercise.setdefault(row.exercise, []).append(row)
    out = []
    for name, group in by_exercise.items():
        n_passed = sum(r.passed for r in group)
        failures = Counter(r.diagnosis for r in group if not r.passed)
        # most frequent first; among equally frequent diagnoses, the alphabetically first (deterministic)
        common, count = min(failures.items(), key=lambda kv: (-kv[1], kv[0])) if failures else ("", 0)
        exercise = load_exercises().get(name)
        out.append({"exercise": name, "chapter": exercise.chapter if exercise else "", "students": len(group),
                    "passed": n_passed, "failed": len(group) - n_passed,
                    "pass_rate": round(n_passed / len(group), 3), "most_common_diagnosis": common,
                    "most_common_count": count})
    return out


def write_csv(path, rows, columns) -> Path:
    """Write ``rows`` (dicts or :class:`GradeRow`) as CSV with ``columns``, atomically (:mod:`kincal.io.csv`)."""
    columns = list(columns)
    table = (asdict(row) if isinstance(row, GradeRow) else row for row in rows)
    return Path(io_csv.write_csv(path, columns, ([row.get(c, "") for c in columns] for row in table)))
