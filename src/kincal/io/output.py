"""The one output policy of every command that writes a folder or a file (and of ``study --cache``, ``cache_dir``).

- Every folder kincal writes carries :data:`MARKER` (``.kincal-output.json``); ``--force`` replaces
  only an empty folder or one with the marker: a folder kincal did not make is refused, never deleted.
- :func:`check_output_folder` applies the policy before any computation (:class:`OutputError`, exit 2);
  :func:`check_work_folder` is the same for a folder a command keeps and adds to (a cache), and
  :func:`check_output_file` for a command whose output is one file.
- :func:`staged_folder` builds the output in a hidden ``.NAME.partial.*`` folder beside it and
  renames it into place when complete (:func:`replace_folder`); an interruption removes it, leaving
  the target untouched.  What a process killed outright (SIGKILL) leaves behind is cleaned up, or
  put back, by the next command writing the same target (:func:`remove_stale_partials`,
  :func:`recover_folder`).
"""

from __future__ import annotations

import datetime as _dt
import json
import logging
import os
import shutil
import signal
import sys
import threading
from contextlib import contextmanager
from pathlib import Path

from kincal.errors import InputError
from kincal.io.files import beside, file_kind

__all__ = ["MARKER", "OutputError", "check_failed_folder", "check_output_file", "check_output_folder",
           "check_work_folder", "is_kincal_folder",
           "protected_paths", "recover_folder", "remove_stale_partials", "replace_folder", "repository_root",
           "staged_folder", "write_marker"]

logger = logging.getLogger(__name__)

_PID_FILE = ".kincal-pid"

#: The file in every folder kincal writes: ``{"schema", "made_by", "command", "created"}``.
MARKER = ".kincal-output.json"

_MARKER_SCHEMA = "kincal-output/1"


class OutputError(InputError):
    """An output path refused by the output policy (exit 2, before any computation); the message names it."""


#: Folders of a kincal checkout that no command may write into, replace or contain.
SOURCE_FOLDERS = ("notebooks", "src", "book", "data", "tests", "tools", "benchmarks", "exercises", ".git", ".ci")

#: The renaming function (tests replace it to inject faults between the two renames).
_rename = os.replace


def repository_root() -> Path | None:
    """The root of the kincal checkout this package runs from, or None (an installed copy)."""
    root = Path(__file__).resolve().parents[3]  # src/kincal/io/output.py -> the checkout
    if (root / "pyproject.toml").is_file() and (root / "src" / "kincal").is_dir():
        return root
    return None


def protected_paths() -> list[Path]:
    """The repository's source folders (and the checkout root itself), resolved."""
    root = repository_root()
    if root is None:
        return []
    return [root] + [(root / name).resolve() for name in SOURCE_FOLDERS if (root / name).exists()]


def _within(path: Path, folder: Path) -> bool:
    """``path`` is ``folder`` or below it (both resolved)."""
    return path == folder or folder in path.parents


def _claimed(folder: Path) -> Path:
    """``folder``, marked as this process's (a dead process's folders are cleaned up by the next run)."""
    (folder / _PID_FILE).write_text(f"{os.getpid()}\n")
    return folder


def _dead_owner(folder: Path) -> int | None:
    """The process that claimed ``folder`` if it has ended, else None (unclaimed, this process, or running)."""
    try:
        pid = int((folder / _PID_FILE).read_text().strip())
        if pid != os.getpid():
            os.kill(pid, 0)  # signal 0 only asks whether the process exists
    except ProcessLookupError:
        return pid
    except (OSError, ValueError):  # no pid file (not ours, or still being created), or another user's process
        pass
    return None


def write_marker(folder) -> Path:
    """Write :data:`MARKER` into ``folder``: kincal made it (version, command line, UTC time)."""
    from kincal import __version__

    path = Path(folder) / MARKER
    record = {"schema": _MARKER_SCHEMA, "made_by": f"kincal {__version__}",
              "command": " ".join(["kincal", *sys.argv[1:]]),
              "created": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")}
    path.write_text(json.dumps(record, indent=2) + "\n", encoding="utf-8")
    return path


def is_kincal_folder(folder) -> bool:
    """``folder`` is a folder kincal made (it carries :data:`MARKER`) or an empty folder."""
    folder = Path(folder)
    if not folder.is_dir():
        return False
    marker = folder / MARKER
    if marker.is_file() and not marker.is_symlink():
        try:
            return json.loads(marker.read_text(encoding="utf-8")).get("schema") == _MARKER_SCHEMA
        except (OSError, ValueError, AttributeError):
            return False
    return not any(folder.iterdir())


def _refuse_foreign(path: Path, label: str, advice: str) -> None:
    raise OutputError(f"{label} {path} exists and was not written by kincal (it has no {MARKER}); --force "
                      f"replaces only kincal's own outputs: {advice}")


def remove_stale_partials(out: Path) -> list[Path]:
    """Remove ``.NAME.partial.*`` folders left by dead processes; return those removed."""
    removed = []
    for candidate in Path(out).parent.glob(f".{Path(out).name}.partial.*"):
        pid = _dead_owner(candidate)
        if pid is not None:
            shutil.rmtree(candidate, ignore_errors=True)
            removed.append(candidate)
            logger.info("removed %s, the unfinished output of process %d (no longer running)", candidate, pid)
    return removed


def recover_folder(out) -> Path | None:
    """Put back a previous result a killed replacement left in ``.NAME.old.*``.

    If ``out`` is missing and a hidden ``.NAME.old.*`` folder of a dead process holds it,
    it is renamed back to ``out``; ``.NAME.old.*`` folders of dead processes whose
    replacement completed (``out`` exists) are deleted.  Returns the restored folder or None.
    """
    out = Path(out).absolute()
    restored = None
    for old in sorted(out.parent.glob(f".{out.name}.old.*")):
        pid = _dead_owner(old)
        if pid is None:
            continue
        kept = old / out.name
        if kept.is_dir() and not out.exists():
            _rename(kept, out)
            restored = out
            logger.warning("restored the previous %s from %s (process %d was killed while replacing it)",
                           out, old.name, pid)
        else:
            logger.debug("removed %s, left by process %d after it replaced %s", old, pid, out)
        shutil.rmtree(old, ignore_errors=True)
    return restored


def check_output_folder(out, *, force: bool, inputs=()) -> Path:
    """Apply the output-folder policy; return ``out`` as an absolute path.

    Parameters
    ----------
    out : str or os.PathLike
        The output folder the user asked for (relative to the current folder).
    force : bool
        An existing folder may be replaced.
    inputs : iterable of path
        The command's input files and folders (None entries are ignored).

    Raises
    ------
    OutputError
        Exit code 2, before any computation, naming the output and the path it collides with.
    """
    return _check_folder(out, "output folder", inputs, "remove it yourself or choose another --out", force=force)


def check_work_folder(folder, *, inputs=(), label: str = "folder") -> Path:
    """The output policy for a folder a command keeps and adds to (``study --cache``, ``cache_dir``).

    Refused (:class:`OutputError`): what :func:`check_output_folder` refuses, but an existing folder
    that is empty or carries :data:`MARKER` is kept and added to.  The folder is not created here;
    :func:`write_marker` marks it when it is.

    Returns
    -------
    pathlib.Path
        ``folder`` as an absolute path.
    """
    return _check_folder(folder, label, inputs, "give an empty or new folder, or one kincal made")


def _check_folder(out, label: str, inputs, advice: str, *, force: bool = True) -> Path:
    """The folder policy: refuse, in this order, a dangling link, the current folder or a parent of it, a
    non-folder, an existing folder without ``force``, an input or the sources inside or around it, and
    an existing folder kincal did not make."""
    given = str(out)
    out = Path(out).absolute()
    if out.is_symlink() and not out.exists():
        raise OutputError(f"{label} {given!r} is a symbolic link to a missing folder ({os.readlink(out)}); "
                          "remove the link or give another name")
    target = out.resolve()
    cwd = Path.cwd().resolve()
    if _within(cwd, target):
        what = "the current folder" if target == cwd else f"a parent of the current folder ({cwd})"
        raise OutputError(f"{label} {given!r} is {what}; give a new folder name, e.g. runs/NAME")
    if out.exists() and not out.is_dir():
        kind = file_kind(out.stat().st_mode)
        raise OutputError(f"{label} {given} is a {'file' if kind == 'regular file' else kind}, not a folder")
    if out.exists() and not force:
        raise OutputError(f"output folder {out} already exists (use --force to replace it)")
    choose = "choose another --out" if label == "output folder" else "choose another"
    for path in inputs:
        if path is None:
            continue
        resolved = Path(path).absolute().resolve()
        if _within(resolved, target):
            raise OutputError(f"{label} {out} contains the input {path}; {choose}")
        if resolved.is_dir() and _within(target, resolved):
            raise OutputError(f"{label} {out} is inside the input folder {path}; {choose}")
    protected = protected_paths()
    for source in protected:
        if _within(source, target):
            raise OutputError(f"{label} {out} contains the kincal sources ({source}); {choose}")
        if source != protected[0] and _within(target, source):
            raise OutputError(f"{label} {out} is inside the kincal sources ({source}); "
                              "choose a folder outside them, e.g. under runs/")
    if out.exists() and not is_kincal_folder(out):
        _refuse_foreign(out, label, advice)
    return out


def replace_folder(new: Path, out: Path) -> None:
    """Rename the complete folder ``new`` to ``out``, replacing an existing ``out``.

    The previous ``out`` is moved aside first and deleted only once ``new`` is in place;
    SIGINT and SIGTERM are held back between the two renames, and if the second rename
    fails the previous ``out`` is renamed back.  ``new`` and ``out`` must be on the same
    file system (siblings).
    """
    new, out = Path(new), Path(out)
    if not out.exists():
        _rename(new, out)
        return
    old = _claimed(beside(out, lambda path: path.mkdir(0o700), "old.{}")[0])
    pending: list[int] = []
    previous = {}
    if threading.current_thread() is threading.main_thread():
        # Python runs signal handlers in the main thread, whichever thread the OS signal hit:
        # swapping the handlers holds SIGINT/SIGTERM back for the two renames.
        for signum in (signal.SIGINT, signal.SIGTERM):
            previous[signum] = signal.signal(signum, lambda number, frame: pending.append(number))
    replaced = False
    try:
        _rename(out, old / out.name)
        try:
            _rename(new, out)
            replaced = True
        except BaseException:
            if not out.exists():
                _rename(old / out.name, out)
            raise
    except BaseException:
        if not (old / out.name).exists():  # the previous result is back in place (or never moved)
            shutil.rmtree(old, ignore_errors=True)
        raise
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler if handler is not None else signal.SIG_DFL)
        if pending:
            if replaced:
                shutil.rmtree(old, ignore_errors=True)
            signal.raise_signal(pending[0])  # delivered now, to the restored handler
    shutil.rmtree(old, ignore_errors=True)


@contextmanager
def staged_folder(out, *, force: bool, inputs=(), keep_failed=None):
    """Yield a temporary folder that becomes ``out`` when the block completes.

    The folder gets :data:`MARKER` when it is created, so the result (and a kept failed
    run) is recognised as kincal's by the next ``--force``.

    Parameters
    ----------
    out : str or os.PathLike
        Target folder (relative to the current folder).
    force : bool
        Replace an existing ``out`` (only after the new one is complete, and only if
        kincal made it: see :func:`check_output_folder`).
    inputs : iterable of path
        The command's inputs (see :func:`check_output_folder`).
    keep_failed : path, optional
        If the block raises an ordinary exception (not an interruption), the temporary
        folder is renamed to this path for inspection (replacing an older one kincal
        made) instead of being deleted.  An existing ``keep_failed`` that kincal did not
        make is refused before the block runs, and never deleted.
    """
    out = check_output_folder(out, force=force, inputs=inputs)
    if keep_failed is not None:
        check_failed_folder(keep_failed)
    out.parent.mkdir(parents=True, exist_ok=True)
    remove_stale_partials(out)
    recover_folder(out)
    if out.exists() and not force:  # a previous result was just recovered
        raise OutputError(f"output folder {out} already exists (use --force to replace it)")
    tmp, _ = beside(out, lambda path: path.mkdir(0o777), "partial.{}")  # 0o777 less the umask, as any new folder
    try:
        write_marker(_claimed(tmp))
        yield tmp
        (tmp / _PID_FILE).unlink()
        if out.exists() and not force:
            raise OutputError(f"output folder {out} appeared while running (use --force to replace it)")
        if out.exists() and not is_kincal_folder(out):
            _refuse_foreign(out, "output folder", "it appeared while running; the new result is not kept")
        replace_folder(tmp, out)
    except BaseException as exc:
        failed = Path(keep_failed).absolute() if keep_failed is not None else None
        if failed is not None and isinstance(exc, Exception) and tmp.exists() and \
                (not (failed.exists() or failed.is_symlink()) or is_kincal_folder(failed)):
            if failed.exists():
                shutil.rmtree(failed)
            (tmp / _PID_FILE).unlink(missing_ok=True)
            _rename(tmp, failed)
        else:
            if failed is not None and tmp.exists() and isinstance(exc, Exception):
                logger.warning("%s appeared while running and was not written by kincal: the partial outputs "
                               "are not kept", failed)
            shutil.rmtree(tmp, ignore_errors=True)
        raise


def check_failed_folder(failed) -> Path:
    """Refuse a ``RUN.failed`` path a failed run could not use: a file, or a folder kincal did not make."""
    failed = Path(failed).absolute()
    if failed.is_symlink() or (failed.exists() and not failed.is_dir()):
        raise OutputError(f"{failed} exists and is not a folder kincal made; a failed run keeps its partial "
                          "outputs there: move it away first")
    if failed.exists() and not is_kincal_folder(failed):
        raise OutputError(f"{failed} exists and was not written by kincal (it has no {MARKER}); a failed run "
                          "keeps its partial outputs there and never deletes another folder: move it away first")
    return failed


def check_output_file(out, *, force: bool, inputs=(), label: str = "output") -> Path:
    """The policy of a command whose output is one file (``export --out``, ``exercises grade --out``).

    Refused (:class:`OutputError`, exit 2, naming the file): a folder; an existing path that
    is not a regular file (a FIFO, a device, a socket, a symbolic link), even with ``force``; a dangling
    symbolic link; an existing file without ``force``; a file whose folder does not exist;
    one of the command's inputs (symbolic links followed); a file inside the repository's
    sources.  A file beside its inputs is allowed.

    Returns
    -------
    pathlib.Path
        ``out`` as an absolute path.
    """
    out = Path(out).absolute()
    if out.is_symlink() and not out.exists():
        raise OutputError(f"{label} {out} is a symbolic link to a missing file ({os.readlink(out)}); "
                          "remove the link or give another name")
    target = out.resolve()
    if out.is_dir():
        raise OutputError(f"{label} {out} is a folder; give a file name")
    if out.exists():
        kind = file_kind(out.stat().st_mode)
        if kind != "regular file":
            raise OutputError(f"{label} {out} is a {kind}; kincal replaces only regular files, even with --force")
    if not out.parent.is_dir():
        raise OutputError(f"{label} {out}: the folder {out.parent} does not exist")
    for path in inputs:
        if path is not None and Path(path).absolute().resolve() == target:
            raise OutputError(f"{label} {out} is the input {path}; choose another name")
    if out.is_symlink():
        raise OutputError(f"{label} {out} is a symbolic link (to {os.readlink(out)}); kincal replaces only regular "
                          "files, even with --force: give the file's own name")
    if out.exists() and not force:
        raise OutputError(f"{label} file {out} already exists (use --force to replace it)")
    for source in protected_paths()[1:]:
        if _within(target, source):
            raise OutputError(f"{label} {out} is inside the kincal sources ({source}); "
                              "write it elsewhere, e.g. under runs/")
    return out
