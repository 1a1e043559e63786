"""The process that runs one student's definitions, out of reach of the checker.

:func:`child_main` holds only the student's definitions and answers the grading process's
``call`` requests (:mod:`kincal.exercises.grader`) with the output and the inputs after the call,
encoded by :func:`encode` as plain JSON; :func:`decode` accepts numbers, strings, tuples, lists,
dicts and numeric arrays only, so no object of the student's is ever unpickled by the teacher.
Before it reads the student's code it starts a session of its own in a throw-away folder, discards
stdin, stdout and ``sys.stderr``, caps its address space and each file it writes, refuses imports
of ``kincal.exercises`` and ``multiprocessing`` processes, and restricts its file access with
Landlock (:func:`restrict_files`), else with a read-only namespace (:func:`restrict_files_namespace`).
The guarantees are those of the teachers' page (``book/teachers.md``, *Grading a class*).
"""

from __future__ import annotations

import ast
import base64
import ctypes
import faulthandler
import inspect
import json
import linecache
import multiprocessing.process
import multiprocessing.synchronize
import os
import pickle
import resource
import signal
import sys
import threading

import numpy as np

import kincal

__all__ = ["MAX_ANSWER_BYTES", "MAX_FILE_BYTES", "ProtocolError", "Unsupported", "child_main", "decode", "encode",
           "execute_definitions", "file_isolation", "restrict_files", "restrict_files_namespace"]

#: Largest file the student process may write (``RLIMIT_FSIZE``) [bytes].
MAX_FILE_BYTES = 1 << 20
#: Largest answer (output and inputs after the call, encoded) the student process may send [bytes].
MAX_ANSWER_BYTES = 64 << 20
#: Deepest nesting of tuples, lists and dicts an answer may have.
MAX_DEPTH = 20

#: What ``multiprocessing`` says inside a graded function.
MULTIPROCESSING_REFUSED = ("kincal exercises grade runs each submission in one process: multiprocessing (and "
                           "ProcessPoolExecutor) cannot start processes there; use numpy's vectorised operations "
                           "(or threads) instead")
#: What an import of the reference solutions or the checkers says.
REFERENCE_REFUSED = ("the reference solutions and the checkers (kincal.exercises) cannot be imported by a graded "
                     "submission; the attempt is reported in the grade sheet")


# --------------------------------------------------------------------------- the answer format


class ProtocolError(ValueError):
    """An answer of the student process that is not in the format :func:`encode` writes."""


class Unsupported:
    """A value of a type the grader does not receive (stands for the student's object in the comparison)."""

    def __init__(self, type_name: str):
        self.type_name = type_name

    def __repr__(self) -> str:
        return f"<{self.type_name} object>"


def _encode(value, depth: int):
    if depth > MAX_DEPTH:
        return ["x", "a structure nested too deeply"]
    if value is None:
        return ["n"]
    if type(value) in (bool, int, float, str):
        return ["v", value]
    if isinstance(value, Unsupported):
        return ["x", value.type_name]
    if isinstance(value, (np.ndarray, np.generic)):
        arr = np.asarray(value)
        if arr.dtype.kind not in "biufc" or arr.dtype.fields is not None or arr.dtype.subdtype is not None:
            return ["x", f"numpy array of dtype {arr.dtype}"]
        return ["a", arr.dtype.str, list(arr.shape), base64.b64encode(arr.tobytes(order="C")).decode("ascii"),
                isinstance(value, np.generic)]
    if type(value) in (tuple, list) or isinstance(value, tuple):
        return ["t" if isinstance(value, tuple) else "l", [_encode(v, depth + 1) for v in value]]
    if type(value) is dict:
        return ["d", [[_encode(k, depth + 1), _encode(v, depth + 1)] for k, v in value.items()]]
    return ["x", type(value).__name__[:80]]  # a set, a student's object …: its type name only


def encode(value) -> bytes:
    """``value`` as JSON bytes: numbers, strings, None, tuples, lists, dicts and numeric numpy arrays.

    Anything else (and numpy arrays of objects or records) is encoded as its
    type name only, which :func:`decode` turns into :class:`Unsupported`.
    Subclasses of tuple (named tuples) become tuples; of ndarray, arrays.
    """
    return json.dumps(_encode(value, 0), separators=(",", ":")).encode("ascii")


def _decode(node, depth: int):
    if depth > MAX_DEPTH + 1 or not isinstance(node, list) or not node or not isinstance(node[0], str):
        raise ProtocolError("malformed answer")
    tag = node[0]
    if tag == "n" and len(node) == 1:
        return None
    if tag == "v" and len(node) == 2 and type(node[1]) in (bool, int, float, str):
        return node[1]
    if tag == "a" and len(node) == 5:
        _, dtype, shape, data, scalar = node
        if not (isinstance(dtype, str) and len(dtype) <= 8 and isinstance(shape, list) and len(shape) <= 32
                and all(type(n) is int and n >= 0 for n in shape) and isinstance(data, str)
                and isinstance(scalar, bool)):
            raise ProtocolError("malformed array")
        try:
            dt = np.dtype(dtype)
        except (TypeError, ValueError):
            raise ProtocolError(f"unknown dtype {dtype!r}") from None
        if dt.kind not in "biufc" or dt.fields is not None or dt.subdtype is not None:
            raise ProtocolError(f"dtype {dtype!r} refused")
        raw = base64.b64decode(data.encode("ascii"), validate=True)
        if len(raw) != dt.itemsize * int(np.prod(shape, dtype=np.int64)):
            raise ProtocolError("array size does not match its shape")
        arr = np.frombuffer(raw, dtype=dt).reshape(shape).copy()
        return arr[()] if scalar else arr
    if tag in ("t", "l") and len(node) == 2 and isinstance(node[1], list):
        items = [_decode(v, depth + 1) for v in node[1]]
        return tuple(items) if tag == "t" else items
    if tag == "d" and len(node) == 2 and isinstance(node[1], list):
        out = {}
        for pair in node[1]:
            if not (isinstance(pair, list) and len(pair) == 2):
                raise ProtocolError("malformed dict")
            key = _decode(pair[0], depth + 1)
            if not isinstance(key, (str, int, float, bool, tuple)):
                raise ProtocolError("dict key refused")
            out[key] = _decode(pair[1], depth + 1)
        return out
    if tag == "x" and len(node) == 2 and isinstance(node[1], str):
        return Unsupported(node[1][:80])
    raise ProtocolError(f"unknown tag {tag!r}")


def decode(data: bytes):
    """The value :func:`encode` wrote; raises :class:`ProtocolError` on anything else (the grader's side)."""
    try:
        node = json.loads(data)
    except (ValueError, RecursionError):
        raise ProtocolError("answer is not JSON") from None
    try:
        return _decode(node, 0)
    except RecursionError:
        raise ProtocolError("answer nested too deeply") from None
    except (ValueError, TypeError) as exc:
        if isinstance(exc, ProtocolError):
            raise
        raise ProtocolError(f"malformed answer ({exc})") from None


# --------------------------------------------------------------------------- Landlock


_SYS_CREATE_RULESET, _SYS_ADD_RULE, _SYS_RESTRICT_SELF = 444, 445, 446  # the same on x86-64 and arm64
_PR_SET_NO_NEW_PRIVS = 38
_FS = {name: 1 << bit for bit, name in enumerate((
    "execute", "write_file", "read_file", "read_dir", "remove_dir", "remove_file", "make_char", "make_dir", "make_reg",
    "make_sock", "make_fifo", "make_block", "make_sym", "refer", "truncate", "ioctl_dev"))}
#: Landlock ABI that introduced each right not in ABI 1.
_FS_ABI = {"refer": 2, "truncate": 3, "ioctl_dev": 5}
_READ = _FS["execute"] | _FS["read_file"] | _FS["read_dir"]
_FILE_RIGHTS = _FS["execute"] | _FS["read_file"] | _FS["write_file"] | _FS["truncate"] | _FS["ioctl_dev"]


class _RulesetAttr(ctypes.Structure):
    _fields_ = [("handled_access_fs", ctypes.c_uint64), ("handled_access_net", ctypes.c_uint64),
                ("scoped", ctypes.c_uint64)]


class _PathBeneathAttr(ctypes.Structure):
    _pack_ = 1
    _fields_ = [("allowed_access", ctypes.c_uint64), ("parent_fd", ctypes.c_int32)]


def _libc():
    return ctypes.CDLL(None, use_errno=True)


def landlock_abi() -> int:
    """The Landlock ABI version the kernel offers (0: none, or not Linux)."""
    if not sys.platform.startswith("linux"):
        return 0
    try:
        libc = _libc()
        libc.syscall.restype = ctypes.c_long
        version = libc.syscall(ctypes.c_long(_SYS_CREATE_RULESET), None, ctypes.c_size_t(0), ctypes.c_uint32(1))
    except (OSError, AttributeError):
        return 0
    return max(int(version), 0)


def file_isolation() -> str:
    """Which mechanism keeps a submission's files apart, in one phrase (for the grader's output)."""
    abi = landlock_abi()
    if abi:
        return f"Landlock (ABI {abi})"
    return ("no Landlock on this kernel: a user and mount namespace makes the file system read-only where the kernel "
            "allows it (files stay readable with your permissions), else none")


def _read_only_paths() -> tuple[list[str], set[str]]:
    """Paths the student process may read, and paths it must not (the ``kincal.exercises`` sources).

    The Python installation (``sys.prefix``, ``sys.base_prefix``), the system libraries, the
    ``site-packages`` folders, and kincal's own package folder — not every ``sys.path`` entry: the
    folder of the script that grades (``sys.path[0]``), or a test folder, may hold the submissions.
    """
    hidden = {os.path.realpath(os.path.join(p, "exercises")) for p in kincal.__path__}
    prefixes = {os.path.realpath(p) for p in (sys.prefix, sys.base_prefix, sys.exec_prefix) if p}
    roots = set(prefixes) | {os.path.realpath(p) for p in kincal.__path__}
    for entry in sys.path:
        real = os.path.realpath(entry) if entry else ""
        if real and (any(real == p or real.startswith(p + os.sep) for p in prefixes)
                     or os.path.basename(real) in ("site-packages", "dist-packages")):
            roots.add(real)
    for entry in ("/usr", "/lib", "/lib64", "/bin", "/etc/ld.so.cache", "/etc/localtime", "/etc/ssl"):
        if os.path.exists(entry):
            roots.add(os.path.realpath(entry))
    return sorted(root for root in roots if os.path.exists(root)), hidden


def _allowed_under(root: str, hidden: set[str]) -> list[str]:
    """``root`` itself if it holds nothing hidden, else its entries, recursively, minus the hidden ones."""
    if root in hidden:
        return []
    if not any(h == root or h.startswith(root.rstrip("/") + "/") for h in hidden) or not os.path.isdir(root):
        return [root]
    out = []
    try:
        names = os.listdir(root)
    except OSError:
        return []
    for name in names:
        out.extend(_allowed_under(os.path.join(root, name), hidden))
    return out


_CLONE_NEWUSER, _CLONE_NEWNS = 0x10000000, 0x00020000
_MS = {"rdonly": 1, "nosuid": 2, "nodev": 4, "noexec": 8, "remount": 32, "noatime": 1024, "nodiratime": 2048,
       "bind": 4096, "rec": 16384, "private": 1 << 18, "relatime": 1 << 21}


def _mount(libc, source, target, fstype, flags, data=None) -> None:
    encode = (lambda text: None if text is None else text.encode())  # noqa: E731
    if libc.mount(encode(source), encode(target), encode(fstype), ctypes.c_ulong(flags), encode(data)) != 0:
        number = ctypes.get_errno()
        raise OSError(number, f"mount {target}: {os.strerror(number)}")


def restrict_files_namespace(workdir: str, hidden=()) -> str:
    """Without Landlock: a user and mount namespace where every mount is read-only but ``workdir``.

    ``hidden`` folders (and ``kincal/exercises``) are covered by an empty read-only tmpfs; a hidden
    folder that contains ``workdir`` keeps ``workdir`` visible at its place.  Files stay *readable*
    with the teacher's permissions (``/etc/passwd`` included): only writing is prevented.

    Raises
    ------
    OSError
        The kernel refuses unprivileged user namespaces (``unshare``), or a mount fails.
    """
    libc = _libc()
    uid, gid = os.getuid(), os.getgid()
    workdir = os.path.realpath(workdir)
    if libc.unshare(_CLONE_NEWUSER | _CLONE_NEWNS) != 0:
        number = ctypes.get_errno()
        raise OSError(number, f"unshare(CLONE_NEWUSER | CLONE_NEWNS): {os.strerror(number)}")
    for name, text in (("setgroups", "deny"), ("uid_map", f"{uid} {uid} 1"), ("gid_map", f"{gid} {gid} 1")):
        with open(f"/proc/self/{name}", "w", encoding="ascii") as handle:
            handle.write(text)
    _mount(libc, None, "/", None, _MS["rec"] | _MS["private"])
    covered = sorted({os.path.realpath(h) for h in hidden} | {os.path.realpath(os.path.join(p, "exercises"))
                                                            for p in kincal.__path__})
    # workdir as a mount of its own, parked outside the folders to cover, moved back afterwards
    parked = os.path.join("/tmp", f".kincal-parked-{os.getpid()}")  # not under a covered folder
    os.mkdir(parked, 0o700)
    _mount(libc, workdir, parked, None, _MS["bind"] | _MS["rec"])
    for folder in covered:
        if os.path.isdir(folder):
            _mount(libc, "tmpfs", folder, "tmpfs", _MS["nosuid"] | _MS["nodev"], "size=64k,mode=755")
    os.makedirs(workdir, exist_ok=True)  # inside a cover: an empty place for it
    _mount(libc, parked, workdir, None, 8192)  # MS_MOVE
    os.rmdir(parked)
    with open("/proc/self/mountinfo", encoding="utf-8") as handle:
        mounts = [(line.split()[4].encode().decode("unicode_escape"), line.split()[5].split(",")) for line in handle]
    for point, options in mounts:
        if point == workdir:
            continue
        flags = _MS["remount"] | _MS["bind"] | _MS["rdonly"]
        for option in ("nosuid", "nodev", "noexec", "noatime", "nodiratime", "relatime"):
            if option in options:
                flags |= _MS[option]
        try:
            _mount(libc, None, point, None, flags)
        except OSError:
            if point == "/":
                raise
    return "user and mount namespace (read-only file system; files stay readable)"


def restrict_files(workdir: str) -> str:
    """Restrict this process (and its children) with Landlock; returns the mechanism used, or why none.

    Read-only: the Python installation, the site-packages and kincal's package folder (``kincal/exercises``
    excepted, so the reference solutions cannot even be read) — :func:`_read_only_paths`; read-write: ``workdir``, ``/dev/null``; nothing else.  TCP bind and
    connect are refused (ABI ≥ 4), and so are signals and abstract Unix sockets towards processes outside
    the sandbox (ABI ≥ 6).
    """
    abi = landlock_abi()
    if not abi:
        return "none"
    libc = _libc()
    libc.syscall.restype = ctypes.c_long
    handled = sum(bit for name, bit in _FS.items() if abi >= _FS_ABI.get(name, 1))
    attr = _RulesetAttr(handled, 0b11 if abi >= 4 else 0, 0b11 if abi >= 6 else 0)
    size = 8 if abi < 4 else (16 if abi < 6 else 24)
    ruleset = libc.syscall(ctypes.c_long(_SYS_CREATE_RULESET), ctypes.byref(attr), ctypes.c_size_t(size),
                           ctypes.c_uint32(0))
    if ruleset < 0:
        raise OSError(ctypes.get_errno(), "landlock_create_ruleset failed")
    try:
        roots, hidden = _read_only_paths()
        rules = [(path, _READ) for root in roots for path in _allowed_under(root, hidden)]
        rules += [(workdir, handled), (os.devnull, _FS["read_file"] | _FS["write_file"]),
                  ("/dev/urandom", _FS["read_file"]), ("/dev/zero", _FS["read_file"])]
        for path, access in rules:
            try:
                fd = os.open(path, os.O_PATH | os.O_CLOEXEC)
            except OSError:
                continue
            try:
                if not os.path.isdir(path):
                    access &= _FILE_RIGHTS
                rule = _PathBeneathAttr(access & handled, fd)
                if libc.syscall(ctypes.c_long(_SYS_ADD_RULE), ctypes.c_int(ruleset), ctypes.c_int(1),
                                ctypes.byref(rule), ctypes.c_uint32(0)) < 0:
                    raise OSError(ctypes.get_errno(), f"landlock_add_rule failed for {path}")
            finally:
                os.close(fd)
        if libc.prctl(_PR_SET_NO_NEW_PRIVS, 1, 0, 0, 0) != 0:
            raise OSError(ctypes.get_errno(), "prctl(PR_SET_NO_NEW_PRIVS) failed")
        if libc.syscall(ctypes.c_long(_SYS_RESTRICT_SELF), ctypes.c_int(ruleset), ctypes.c_uint32(0)) < 0:
            raise OSError(ctypes.get_errno(), "landlock_restrict_self failed")
    finally:
        os.close(ruleset)
    return f"Landlock (ABI {abi})"


# --------------------------------------------------------------------------- inside the student process


class _RefuseReference:
    """A :data:`sys.meta_path` finder that refuses ``kincal.exercises`` and its submodules, and says so."""

    def __init__(self):
        self.attempts = 0

    def find_spec(self, fullname, path=None, target=None):
        if fullname == "kincal.exercises" or fullname.startswith("kincal.exercises."):
            self.attempts += 1
            raise ImportError(f"{fullname}: {REFERENCE_REFUSED}", name=fullname)


def _refuse_processes():
    """``multiprocessing`` processes, pools, queues and locks raise :data:`MULTIPROCESSING_REFUSED`."""
    def refuse(*args, **kwargs):
        raise RuntimeError(MULTIPROCESSING_REFUSED)

    multiprocessing.process.BaseProcess.start = refuse
    multiprocessing.synchronize.SemLock.__init__ = refuse  # Pool, Queue, Lock … (before any process starts)


def execute_definitions(cells, notebook: str) -> tuple[dict, list[str]]:
    """Execute the kept statements of each cell, one at a time, in one namespace.

    Parameters
    ----------
    cells : list of (label, source, kept statement indexes)
        :attr:`kincal.exercises.submission.Definitions.kept`.
    notebook : str
        File name, for the tracebacks (``<nb.ipynb cell 3>``) and :func:`inspect.getsource`.

    Returns
    -------
    namespace : dict
    errors : list of str
        ``"cell N, line L raised ImportError: …"`` for each statement that raised: the
        definitions after it still run.
    """
    namespace = {"__name__": "__submission__", "__builtins__": __builtins__}
    errors = []
    for label, source, kept in cells:
        filename = f"<{notebook} {label}>"
        linecache.cache[filename] = (len(source), None, source.splitlines(keepends=True), filename)
        tree = ast.parse(source, filename=filename)
        for index in kept:
            node = tree.body[index]
            try:
                exec(compile(ast.Module(body=[node], type_ignores=[]), filename, "exec"), namespace)
            except Exception as exc:
                errors.append(f"{label}, line {node.lineno} raised {type(exc).__name__}: {str(exc)[:300]}")
    return namespace, errors


def _parameters(function) -> list[str]:
    try:
        return [str(p.name) for p in inspect.signature(function).parameters.values()]
    except (TypeError, ValueError):
        return []


def _send(connection, message: dict, payload: bytes = b"") -> None:
    head = json.dumps(message).encode("ascii")
    connection.send_bytes(len(head).to_bytes(4, "big") + head + payload)


def _send_raised(connection, hook, exc: BaseException) -> None:
    kind = ("not-implemented" if isinstance(exc, NotImplementedError) else
            "memory" if isinstance(exc, MemoryError) else "exception")
    number = getattr(exc, "errno", None)
    _send(connection, {"answer": "raised", "kind": kind, "type": type(exc).__name__[:80], "message": str(exc)[:2000],
                       "errno": number if isinstance(number, int) else None, "reference_imports": hook.attempts})


def _answer(connection, hook, pid, function, args, kwargs) -> None:
    try:
        value = function(*args, **kwargs)
    except BaseException as exc:  # SystemExit and KeyboardInterrupt raised by the student's code too
        if os.getpid() != pid:
            os._exit(0)
        _send_raised(connection, hook, exc)
        return
    if os.getpid() != pid:  # a copy forked by the student's function: only the original answers
        os._exit(0)
    try:
        payload = encode((value, args, kwargs))
    except (RecursionError, MemoryError, ValueError) as exc:
        payload = encode((Unsupported(f"value that cannot be encoded ({type(exc).__name__})"), args, kwargs))
    if len(payload) > MAX_ANSWER_BYTES:
        payload = encode((Unsupported(f"answer larger than {MAX_ANSWER_BYTES >> 20} MiB"), (), {}))
    _send(connection, {"answer": "returned", "reference_imports": hook.attempts}, payload)


def child_main(request: dict, connection, workdir: str, stderr_path: str) -> None:
    """Entry point of the student process (see module notes).

    ``request``: ``{"cells": [(label, source, kept statement indexes)], "notebook": file name,
    "memory_bytes": int or None}``.  Messages to the grader: ``loaded`` (functions found with their
    parameter names, load errors, reference-import attempts, the isolation used), then one answer per
    ``call`` request.
    """
    pid = os.getpid()
    os.setsid()
    os.chdir(workdir)
    for name in [m for m in sys.modules if m.startswith("kincal.exercises.") and m != "kincal.exercises.sandbox"]:
        del sys.modules[name]
    os.environ.update({"MPLBACKEND": "Agg", "TMPDIR": workdir, "HOME": workdir, "MPLCONFIGDIR": workdir})
    devnull = os.open(os.devnull, os.O_RDWR)
    os.dup2(devnull, 0)
    os.dup2(devnull, 1)
    err = os.open(stderr_path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    os.dup2(err, 2)
    os.close(err)
    faulthandler.enable(file=os.fdopen(os.dup(2), "w", closefd=True))
    sys.stdout = open(devnull, "w", encoding="utf-8", errors="replace", closefd=False)
    sys.stderr = open(devnull, "w", encoding="utf-8", errors="replace", closefd=False)
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # a write past the cap fails (EFBIG) instead of killing
    resource.setrlimit(resource.RLIMIT_FSIZE, (MAX_FILE_BYTES, MAX_FILE_BYTES))
    resource.setrlimit(resource.RLIMIT_CORE, (0, 0))
    threading.stack_size(4 << 20)  # threads a function leaves behind cost 4 MiB of address space each, not 8
    hook = _RefuseReference()
    sys.meta_path.insert(0, hook)
    _refuse_processes()
    try:
        isolation = restrict_files(workdir)
    except OSError as exc:
        isolation = f"none (Landlock failed: {exc})"
    if isolation.startswith("none"):
        try:
            isolation = restrict_files_namespace(workdir, request.get("hidden", ()))
        except OSError as exc:
            isolation += f"; no user namespace either ({exc})"
    memory_bytes = request.get("memory_bytes")
    if memory_bytes:
        resource.setrlimit(resource.RLIMIT_AS, (int(memory_bytes), int(memory_bytes)))
    _send(connection, {"answer": "ready", "isolation": isolation})  # before any of the student's code runs
    namespace, errors = execute_definitions(request["cells"], request["notebook"])
    found = {name: _parameters(value) for name, value in namespace.items()
             if isinstance(name, str) and callable(value) and name in request["wanted"]}
    _send(connection, {"answer": "loaded", "found": found, "errors": errors, "reference_imports": hook.attempts,
                       "isolation": isolation})
    while True:
        try:
            message = connection.recv_bytes()
        except (EOFError, OSError):
            break
        call = pickle.loads(message)
        if call.get("op") != "call":
            break
        function = namespace.get(call["name"])
        if not callable(function):
            _send_raised(connection, hook, NameError(f"name {call['name']!r} is not defined"))
            continue
        _answer(connection, hook, pid, function, call["args"], call["kwargs"])
    connection.close()
