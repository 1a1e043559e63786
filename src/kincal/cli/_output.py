"""Output folders that appear complete or not at all.

:func:`staged_folder` yields a temporary folder next to the target; when the
block ends normally the temporary folder is renamed to the target (an
existing target is replaced only then, and only with ``force``); when it
raises — including ``KeyboardInterrupt`` — the temporary folder is removed and
the target is untouched.  A process killed outright (SIGKILL) cannot clean up:
its hidden ``.NAME.partial.*`` folder records the process id and is removed by
the next run writing to the same target once that process is gone.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from contextlib import contextmanager
from pathlib import Path

from kincal.cli import EXIT_USAGE, CommandError

_PID_FILE = ".kincal-pid"


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def remove_stale_partials(out: Path) -> list[Path]:
    """Remove ``.NAME.partial.*`` folders left by dead processes; return those removed."""
    removed = []
    for candidate in out.parent.glob(f".{out.name}.partial.*"):
        pid_file = candidate / _PID_FILE
        try:
            pid = int(pid_file.read_text().strip())
        except (OSError, ValueError):
            continue  # not ours, or still being created: leave it
        if pid != os.getpid() and not _alive(pid):
            shutil.rmtree(candidate, ignore_errors=True)
            removed.append(candidate)
    return removed


def check_output_folder(out, *, force: bool, inputs=()) -> Path:
    """Refuse an output folder that exists (without ``force``), is a file, or holds an input.

    Raises
    ------
    CommandError
        Exit code 2, before any computation.
    """
    out = Path(out).absolute()
    if out.exists() and not out.is_dir():
        raise CommandError(f"output {out} exists and is not a folder", EXIT_USAGE)
    if out.exists() and not force:
        raise CommandError(f"output folder {out} already exists (use --force to replace it)", EXIT_USAGE)
    for path in inputs:
        if path is None:
            continue
        resolved = Path(path).resolve()
        target = out.resolve()
        if resolved == target or target in resolved.parents:
            raise CommandError(f"output folder {out} contains the input {path}; choose another --out", EXIT_USAGE)
    return out


@contextmanager
def staged_folder(out, *, force: bool):
    """Yield a temporary folder that becomes ``out`` when the block completes.

    Parameters
    ----------
    out : str or os.PathLike
        Target folder.
    force : bool
        Replace an existing ``out`` (only after the new one is complete).
    """
    out = check_output_folder(out, force=force)
    parent = out.parent
    parent.mkdir(parents=True, exist_ok=True)
    remove_stale_partials(out)
    tmp = Path(tempfile.mkdtemp(dir=parent, prefix=f".{out.name}.partial."))
    try:
        (tmp / _PID_FILE).write_text(f"{os.getpid()}\n")
        yield tmp
        (tmp / _PID_FILE).unlink()
        os.chmod(tmp, 0o755)  # mkdtemp creates 0700
        if out.exists():
            if not force:
                raise CommandError(f"output folder {out} appeared while running (use --force to replace it)")
            old = Path(tempfile.mkdtemp(dir=parent, prefix=f".{out.name}.old."))
            os.replace(out, old / out.name)
            os.replace(tmp, out)
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.replace(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
