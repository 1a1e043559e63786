"""Grading one submission: its definitions in a student process, the checkers in this one.

The student's function is a proxy (:func:`_proxy`): each call sends the inputs to a student
process (:mod:`kincal.exercises.sandbox`, forked from a fork server that has imported
:data:`PRELOAD`, never the checkers) and receives the output as plain JSON. A fresh process per
exercise, checked at ``seeds`` seeds within ``time_limit`` seconds; the guarantees and their limits
are those of the teachers' page (``book/teachers.md``, *Grading a class*).
"""

from __future__ import annotations

import builtins
import errno
import inspect
import json
import multiprocessing
import multiprocessing.forkserver
import os
import pickle
import re
import shutil
import signal
import sys
import tempfile
import threading
import time
import types
from collections import deque
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from kincal.exercises import load_exercises
from kincal.exercises.analysis import explicit_inverses, reference_uses
from kincal.exercises.checking import KIND_NAMES
from kincal.exercises.sandbox import MAX_ANSWER_BYTES, MAX_FILE_BYTES, ProtocolError, child_main, decode
from kincal.exercises.submission import SubmissionError, extract_definitions, format_bytes, snapshot

__all__ = ["DEFAULT_SEEDS", "PRELOAD", "GradingError", "grade_submission", "unreadable_outcome"]

#: Seeds of the test inputs checked by default: ``seed, seed + 1, …`` (a seed-lucky answer fails).
DEFAULT_SEEDS = 3
#: Modules the fork server imports once, so that no student process pays for them: what student notebooks
#: import at top level. Never the checkers nor the reference solutions: the student processes are forked
#: from this server, and must not find them in their memory.
PRELOAD = ("kincal.exercises.sandbox", "scipy.linalg", "scipy.stats", "scipy.optimize", "kincal.arm.workflow",
           "kincal.formats.dataset", "pandas", "matplotlib.pyplot")
#: Environment of the fork server: one BLAS thread per check (jobs run in parallel), and two malloc arenas
#: (one per thread would reserve 64 MiB of address space each, against ``RLIMIT_AS``).
_SERVER_ENV = {**{name: "1" for name in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS",
                                         "NUMEXPR_NUM_THREADS", "VECLIB_MAXIMUM_THREADS")},
               "MPLBACKEND": "Agg", "MALLOC_ARENA_MAX": "2"}
_SIGNAL_MEANINGS = {"SIGSEGV": "segmentation fault", "SIGABRT": "abort", "SIGKILL": "killed", "SIGBUS": "bus error",
                    "SIGFPE": "arithmetic error", "SIGILL": "illegal instruction"}


class GradingError(RuntimeError):
    """The grader itself failed (not a student's submission): the checking process could not start."""


def _signal_name(returncode: int | None) -> str:
    if returncode is None:
        return "still running"
    if returncode >= 0:
        return f"exited with code {returncode}"
    try:
        name = signal.Signals(-returncode).name
    except ValueError:
        name = f"signal {-returncode}"
    meaning = _SIGNAL_MEANINGS.get(name)
    return f"killed by {name}" + (f" ({meaning})" if meaning else "")


# --------------------------------------------------------------------------- the student process

_FORKSERVER_LOCK = threading.Lock()
_CONTEXT = None


@contextmanager
def _main_module_hidden():
    """Hide the caller's ``__main__`` from :mod:`multiprocessing` while a process starts (lock held).

    Otherwise every checking process would re-run the main script of the program that grades
    (multiprocessing's "main module fix-up"), a teacher's script without a ``__main__`` guard included.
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
            context = multiprocessing.get_context("forkserver")
            context.set_forkserver_preload(list(PRELOAD))
            saved = {name: os.environ.get(name) for name in _SERVER_ENV}
            os.environ.update(_SERVER_ENV)  # the server imports numpy now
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

    def __init__(self, kind: str, text: str = ""):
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
    lists, dicts = isinstance(original, list) and isinstance(after, list), isinstance(original, dict) and isinstance(after, dict)
    if isinstance(original, np.ndarray):
        if isinstance(after, np.ndarray) and after.shape == original.shape and original.flags.writeable:
            try:
                original[...] = after
            except (TypeError, ValueError):
                pass
    elif lists and len(original) != len(after):
        original[:] = after
    elif lists or dicts:
        for key in range(len(original)) if lists else [k for k in original if k in after]:
            if isinstance(original[key], (np.ndarray, list, dict)):
                _write_back(original[key], after[key])
            else:
                original[key] = after[key]
    elif isinstance(original, tuple) and isinstance(after, tuple) and len(original) == len(after):
        for o, a in zip(original, after):
            _write_back(o, a)


class _Worker:
    """One student process (forked by the fork server), its throw-away folder and its pipe."""

    def __init__(self, request: dict, workdir: str):
        context = _context()
        self.stderr_path = os.path.join(workdir, ".stderr")
        self.connection, child_end = context.Pipe(duplex=True)
        self.process = context.Process(target=child_main, daemon=True,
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
        start = time.monotonic()
        try:
            self.connection.send_bytes(pickle.dumps({"op": "call", "name": name, "args": args, "kwargs": kwargs}))
            head, payload = self.receive(start + budget["left"])
        except TimeoutError:
            raise _Lost("timeout") from None
        except (EOFError, OSError):
            raise _Lost("crash") from None
        except ProtocolError as exc:
            raise _Lost("protocol", str(exc)) from None
        finally:
            budget["left"] -= time.monotonic() - start
        if head["answer"] == "raised":
            message = head.get("message") if isinstance(head.get("message"), str) else ""
            if head.get("errno") == errno.EFBIG:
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

    def close(self, *, kill: bool = False) -> None:
        """Stop the process (and whatever it left in its group), read its exit code and error output."""
        if self.process is None:
            return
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

    def death(self, filename: str, memory_text: str, during: str = "") -> tuple[str, str, str]:
        """``(kind, diagnosis, how it ended)`` of a process that died: ``memory`` or ``crash``."""
        tail = [line for line in self.stderr_tail if line.strip()]
        memory = any("MemoryError" in line or "bad_alloc" in line or "Cannot allocate memory" in line for line in tail)
        text = _signal_name(self.returncode)
        shown = [line for line in tail if "Fatal Python error" in line or f"<{filename}" in line][:8] or tail[-8:]
        if shown:
            text += "; error output:\n  " + "\n  ".join(line.strip() for line in shown)
        if memory:
            return "memory", f"memory limit exceeded ({memory_text}){during}", text
        return "crash", f"crashed ({_signal_name(self.returncode)}){during}", text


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


# --------------------------------------------------------------------------- one submission, in stages


class _Submission:
    """One submission being graded: its definitions, its limits and its current student process."""

    def __init__(self, path: Path, definitions, request: dict, workdir: str, *, time_limit: float,
                 memory_bytes: int | None, require_isolation: bool):
        self.path, self.definitions, self.request, self.workdir = path, definitions, request, workdir
        self.time_limit, self.require_isolation = time_limit, require_isolation
        self.limit_text, self.memory_bytes = f"{time_limit:g} s", memory_bytes
        self.memory_text = format_bytes(memory_bytes) if memory_bytes else "no limit"
        self.box: list = [None]  # the student process of the current exercise, shared with its proxy

    def start(self):
        """A fresh student process with the definitions loaded: ``("loaded", head)``, or ``(kind, None)``."""
        worker = self.box[0] = _Worker(self.request, self.workdir)
        try:
            head, _ = worker.receive(time.monotonic() + max(self.time_limit, 60.0))
            if head["answer"] != "ready":
                raise EOFError
            isolation = str(head.get("isolation", ""))
            if self.require_isolation and not isolation.startswith("Landlock"):
                worker.close(kill=True)
                raise GradingError(f"the student process for {self.path.name} could not restrict its file access "
                                   f"({isolation or 'no answer'}), and isolation is required: nothing of the "
                                   "submission was run")
            head, _ = worker.receive(time.monotonic() + self.time_limit)
            if head["answer"] != "loaded" or not isinstance(head.get("found"), dict):
                raise EOFError
        except GradingError:
            raise
        except Exception as exc:  # TimeoutError; EOFError, ProtocolError: died while loading
            worker.close(kill=True)
            return "timeout" if isinstance(exc, TimeoutError) else "crash", None
        return "loaded", head

    def load_failure(self, state: str) -> dict:
        """The ``unreadable`` and ``load_failure`` entries of an outcome whose definitions did not load."""
        if state == "timeout":
            return {"unreadable": f"loading the notebook's definitions took longer than the time limit "
                                  f"({self.limit_text}); a decorator or a default argument value that runs forever?",
                    "load_failure": ("timeout", f"time limit exceeded ({self.limit_text}) while loading")}
        kind, diagnosis, text = self.box[0].death(self.path.name, self.memory_text, " while loading")
        return {"unreadable": f"the process {'ran out of memory' if kind == 'memory' else 'crashed'} while loading "
                              f"the notebook's definitions: {text}",
                "load_failure": (kind, diagnosis)}

    def verdict(self, exercise, parameters: list[str], *, at_load: bool, seed: int, seeds: int) -> tuple:
        """``(passed, kind, diagnosis, seconds, details)`` of one exercise, in a fresh process if need be."""
        if self.box[0] is None:
            state, _ = self.start()
            if state != "loaded":
                self.box[0] = None
                return False, state, f"{state} while reloading the definitions", 0.0, ""
        refusal = self.reference_refusal(exercise.function, at_load)
        if refusal:
            return False, "reference", KIND_NAMES["reference"], 0.0, refusal
        return self.check(exercise, parameters, seed=seed, seeds=seeds)

    def reference_refusal(self, name: str, at_load: bool) -> str:
        """Why ``name`` is refused for using ``kincal.exercises`` (on the syntax tree, or while loading); or ''."""
        definitions = self.definitions
        uses = ([f"`{name}` is imported from kincal.exercises"] if name in definitions.reference_names
                else []) + reference_uses(name, definitions.nodes, definitions.reference_names)
        if at_load:
            uses.append("an import of kincal.exercises was attempted while the notebook's definitions "
                        "were loaded (in a decorator or a default argument value)")
        return ("Refused: the submission uses the reference solutions or the checkers (kincal.exercises): "
                + "; ".join(uses[:4])) if uses else ""

    def check(self, exercise, parameters: list[str], *, seed: int, seeds: int) -> tuple:
        """Run the checker of ``exercise`` at each seed: ``(passed, kind, diagnosis, seconds, details)``."""
        name = exercise.function
        begin = time.monotonic()
        function = _proxy(self.box, name, parameters, {"left": float(self.time_limit)}, self.definitions,
                          explicit_inverses(name, self.definitions.nodes))
        before = self.box[0].reference_imports
        try:
            result, at_seed = None, seed
            for at_seed in range(seed, seed + seeds):
                result = exercise.checker(function, seed=at_seed)
                if not result.passed:
                    break
        except _Lost as lost:
            return self._lost(name, lost, time.monotonic() - begin)
        seconds = time.monotonic() - begin
        # A fresh process for the next exercise: whatever this one left behind (a forked child, a
        # thread, a patched module, memory) cannot touch it.
        attempted = self.box[0].reference_imports > before
        self.close()
        if attempted:
            return (False, "reference", KIND_NAMES["reference"], seconds, "Refused: the function tried to import "
                    "kincal.exercises (the reference solutions or the checkers) while it was checked.")
        diagnosis = result.diagnosis
        if result.kind == "memory" and self.memory_bytes:
            diagnosis = f"memory limit exceeded ({self.memory_text})"
        span = f"seeds {seed}–{seed + seeds - 1}" if seeds > 1 else f"seed {seed}"
        details = f"{result} ({span})" if result.passed else f"At seed {at_seed}: {result}"
        return bool(result.passed), result.kind, diagnosis, seconds, details

    def _lost(self, name: str, lost: _Lost, seconds: float) -> tuple:
        worker = self.box[0]
        self.close(kill=True)
        if lost.kind == "timeout":
            return (False, "timeout", f"time limit exceeded ({self.limit_text})", seconds,
                    f"The check of `{name}` did not finish within {self.limit_text} (the time its code may take, all "
                    "seeds together) and was stopped: an infinite loop, or code far slower than needed (a Python "
                    "loop over poses or particles?).")
        if lost.kind == "protocol":
            return (False, "crash", "crashed (a malformed answer)", seconds,
                    f"The process checking `{name}` sent an answer the grader does not accept ({lost.text}).")
        kind, diagnosis, text = worker.death(self.path.name, self.memory_text)
        return False, kind, diagnosis, seconds, f"The process checking `{name}` died: {text}"

    def close(self, *, kill: bool = False) -> None:
        if self.box[0] is not None:
            self.box[0].close(kill=kill)
            self.box[0] = None


def unreadable_outcome(exc: SubmissionError) -> dict:
    """The ``unreadable`` and ``load_failure`` entries of the outcome of a notebook that cannot be read."""
    return {"unreadable": str(exc), "load_failure": ("unreadable", f"unreadable notebook: {exc.reason}")}


def _found_functions(loaded: dict, definitions, at_load: bool, exercises_by_name: dict) -> dict[str, list[str]]:
    """``{exercise function: parameter names}`` the notebook defines, or imports from ``kincal.exercises``."""
    found = {name: [str(p) for p in params if isinstance(p, str)] for name, params in loaded["found"].items()
             if name in exercises_by_name and isinstance(params, list)}
    imported = {name for name in definitions.reference_names if name in exercises_by_name}
    if at_load:  # an attempt while loading: the functions defined are all suspect
        imported |= {name for name in definitions.defined_names if name in exercises_by_name}
    for name in imported:  # `from kincal.exercises.monte_carlo import sign_test`: graded as such
        found.setdefault(name, [])
    return found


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
    exercises_by_name = load_exercises()
    path = Path(path).absolute()
    seeds = max(1, int(seeds))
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
            return {**out, **unreadable_outcome(exc)}
        except (MemoryError, RecursionError):
            return {**out, "unreadable": f"{path.name}: too large or too deeply nested to read",
                    "load_failure": ("unreadable", "unreadable notebook: too large")}
        wanted = list(exercises_by_name) if exercises is None else [n for n in exercises if n in exercises_by_name]
        request = {"cells": definitions.kept,
                   "notebook": path.name, "memory_bytes": memory_bytes, "wanted": wanted,
                   "hidden": [str(path.parent), *map(str, hidden)]}
        out["warnings"] = list(definitions.warnings)
        if definitions.reference_imports:
            out["warnings"].append("imports of kincal.exercises not executed: " + "; ".join(definitions.reference_imports))
        submission = _Submission(path, definitions, request, workdir, time_limit=time_limit,
                                 memory_bytes=memory_bytes, require_isolation=require_isolation)
        state, loaded = submission.start()
        if state != "loaded":
            return {**out, **submission.load_failure(state)}
        at_load = submission.box[0].reference_imports > 0
        found = _found_functions(loaded, definitions, at_load, exercises_by_name)
        out["found"] = [name for name in exercises_by_name if name in found]
        out["isolation"] = str(loaded.get("isolation", ""))[:200]
        out["warnings"] += [str(e)[:400] for e in loaded.get("errors", []) if isinstance(e, str)][:20]
        try:
            for name in [n for n in wanted if n in found]:  # out["found"] when exercises is None
                passed, kind, diagnosis, seconds, details = submission.verdict(
                    exercises_by_name[name], found[name], at_load=at_load, seed=seed, seeds=seeds)
                out["results"][name] = {"exercise": name, "passed": passed, "kind": kind, "diagnosis": diagnosis,
                                        "seconds": round(float(seconds), 3), "details": details}
        finally:
            submission.close()
    return out
