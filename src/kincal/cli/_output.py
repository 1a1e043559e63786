"""The one output-folder policy of every command that writes a folder.

Every command that writes a folder (``calibrate``, ``simulate``, ``study``,
``reproduce``, ``run-notebook``) goes through this module:

- :func:`check_output_folder` refuses, before any computation (exit 2), an output that
  is a file, exists without ``--force``, is the current folder or one of its parents,
  contains or is inside one of the command's inputs, or contains or is inside the
  repository's sources (``notebooks/``, ``src/``, ``book/``, ``data/``, ``tests/``... of
  the checkout, when kincal runs from one).  Relative paths are taken from the current
  folder, symbolic links are followed.
- :func:`staged_folder` yields a temporary folder next to the target; when the
  block ends normally the temporary folder is renamed to the target (an existing
  target is replaced only then, and only with ``force``); when it raises — including
  ``KeyboardInterrupt`` and SIGTERM — the temporary folder is removed and the target
  is untouched.
- :func:`replace_folder` is the replacement itself: the old target is moved aside to a
  hidden ``.NAME.old.*`` folder, the new one renamed in, the old one deleted.  SIGINT and
  SIGTERM are held back between the two renames, and if the second rename fails the old
  target is moved back, so the previous result is never lost.  A process killed outright
  (SIGKILL) between the renames leaves the previous result in ``.NAME.old.*``: the next
  command writing to the same target puts it back (:func:`recover_folder`).

A process killed outright cannot clean up its staging folder either: its hidden
``.NAME.partial.*`` folder records the process id and is removed by the next run writing
to the same target once that process is gone.
"""

from __future__ import annotations

import logging
import os
import shutil
import signal
import tempfile
import threading
from contextlib import contextmanager
from pathlib import Path

from kincal.cli import EXIT_USAGE, CommandError

logger = logging.getLogger(__name__)

_PID_FILE = ".kincal-pid"

#: Folders of a kincal checkout that no command may write into, replace or contain.
SOURCE_FOLDERS = ("notebooks", "src", "book", "data", "tests", "tools", "benchmarks", "exercises", ".git", ".ci")

#: The renaming function (tests replace it to inject faults between the two renames).
_rename = os.replace


def repository_root() -> Path | None:
    """The root of the kincal checkout this package runs from, or None (an installed copy)."""
    root = Path(__file__).resolve().parents[3]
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


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _owner_pid(folder: Path) -> int | None:
    try:
        return int((folder / _PID_FILE).read_text().strip())
    except (OSError, ValueError):
        return None


def remove_stale_partials(out: Path) -> list[Path]:
    """Remove ``.NAME.partial.*`` folders left by dead processes; return those removed."""
    removed = []
    for candidate in Path(out).parent.glob(f".{Path(out).name}.partial.*"):
        pid = _owner_pid(candidate)
        if pid is None:
            continue  # not ours, or still being created: leave it
        if pid != os.getpid() and not _alive(pid):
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
        pid = _owner_pid(old)
        if pid is None or pid == os.getpid() or _alive(pid):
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
    CommandError
        Exit code 2, before any computation, naming the output and the path it collides with.
    """
    given = str(out)
    out = Path(out).absolute()
    target = out.resolve()
    cwd = Path.cwd().resolve()
    if _within(cwd, target):
        what = "the current folder" if target == cwd else f"a parent of the current folder ({cwd})"
        raise CommandError(f"output folder {given!r} is {what}; give a new folder name, e.g. --out runs/NAME",
                           EXIT_USAGE)
    if out.exists() and not out.is_dir():
        raise CommandError(f"output {out} exists and is not a folder", EXIT_USAGE)
    if out.exists() and not force:
        raise CommandError(f"output folder {out} already exists (use --force to replace it)", EXIT_USAGE)
    for path in inputs:
        if path is None:
            continue
        resolved = Path(path).absolute().resolve()
        if _within(resolved, target):
            raise CommandError(f"output folder {out} contains the input {path}; choose another --out", EXIT_USAGE)
        if resolved.is_dir() and _within(target, resolved):
            raise CommandError(f"output folder {out} is inside the input folder {path}; choose another --out",
                               EXIT_USAGE)
    protected = protected_paths()
    for source in protected:
        if _within(source, target):
            raise CommandError(f"output folder {out} contains the kincal sources ({source}); choose another --out",
                               EXIT_USAGE)
        if source != protected[0] and _within(target, source):
            raise CommandError(f"output folder {out} is inside the kincal sources ({source}); "
                               "choose a folder outside them, e.g. under runs/", EXIT_USAGE)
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
    old = Path(tempfile.mkdtemp(dir=out.parent, prefix=f".{out.name}.old."))
    (old / _PID_FILE).write_text(f"{os.getpid()}\n")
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

    Parameters
    ----------
    out : str or os.PathLike
        Target folder (relative to the current folder).
    force : bool
        Replace an existing ``out`` (only after the new one is complete).
    inputs : iterable of path
        The command's inputs (see :func:`check_output_folder`).
    keep_failed : path, optional
        If the block raises an ordinary exception (not an interruption), the temporary
        folder is renamed to this path for inspection (replacing an older one) instead
        of being deleted.
    """
    out = check_output_folder(out, force=force, inputs=inputs)
    parent = out.parent
    parent.mkdir(parents=True, exist_ok=True)
    remove_stale_partials(out)
    recover_folder(out)
    if out.exists() and not force:  # a previous result was just recovered
        raise CommandError(f"output folder {out} already exists (use --force to replace it)", EXIT_USAGE)
    tmp = Path(tempfile.mkdtemp(dir=parent, prefix=f".{out.name}.partial."))
    try:
        (tmp / _PID_FILE).write_text(f"{os.getpid()}\n")
        yield tmp
        (tmp / _PID_FILE).unlink()
        os.chmod(tmp, 0o755)  # mkdtemp creates 0700
        if out.exists() and not force:
            raise CommandError(f"output folder {out} appeared while running (use --force to replace it)")
        replace_folder(tmp, out)
    except BaseException as exc:
        if keep_failed is not None and isinstance(exc, Exception) and tmp.exists():
            failed = Path(keep_failed).absolute()
            if failed.exists():
                shutil.rmtree(failed)
            (tmp / _PID_FILE).unlink(missing_ok=True)
            os.chmod(tmp, 0o755)
            _rename(tmp, failed)
        else:
            shutil.rmtree(tmp, ignore_errors=True)
        raise


def check_output_file(out, *, force: bool, inputs=(), label: str = "output") -> Path:
    """The same policy for a command whose output is one file (``export``, ``exercises grade``).

    Refused (exit 2, naming the file): a folder; an existing file without ``force``; a file
    whose folder does not exist; one of the command's inputs (symbolic links followed); a
    file inside the repository's sources.  A file beside its inputs is allowed.

    Returns
    -------
    pathlib.Path
        ``out`` as an absolute path.
    """
    out = Path(out).absolute()
    target = out.resolve()
    if out.is_dir():
        raise CommandError(f"{label} {out} is a folder; give a file name", EXIT_USAGE)
    if not out.parent.is_dir():
        raise CommandError(f"{label} {out}: the folder {out.parent} does not exist", EXIT_USAGE)
    for path in inputs:
        if path is not None and Path(path).absolute().resolve() == target:
            raise CommandError(f"{label} {out} is the input {path}; choose another name", EXIT_USAGE)
    if out.exists() and not force:
        raise CommandError(f"{label} file {out} already exists (use --force to replace it)", EXIT_USAGE)
    for source in protected_paths()[1:]:
        if _within(target, source):
            raise CommandError(f"{label} {out} is inside the kincal sources ({source}); "
                               "write it elsewhere, e.g. under runs/", EXIT_USAGE)
    return out

