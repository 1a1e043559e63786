"""Reading an input file once (:func:`read_input`) and writing an output file atomically (:func:`atomic_open`).

Everything kincal parses from an input (the hash, the rows, the sidecar) comes from the one read of
its bytes, so it describes the same content even if the file is rewritten meanwhile.  A file is
written under a hidden name beside its target, ``fsync``-ed and renamed over it: a reader sees the
old file or the complete new one.  New files get mode ``0o666`` less the umask, as any program's.
"""

from __future__ import annotations

import os
import secrets
import stat
from contextlib import contextmanager, suppress
from pathlib import Path

from kincal.errors import InputError, MissingFileError

__all__ = ["MAX_INPUT_BYTES", "MAX_CONFIG_BYTES", "InputFileError", "atomic_open", "atomic_symlink",
           "atomic_write", "beside", "file_kind", "read_input", "read_text"]

#: Default limit of an input file [bytes] (a measurement campaign of about 6 million rows).
MAX_INPUT_BYTES = 1_000_000_000

#: Limit of a configuration file (robot file, sidecar, mapping, targets, TOML/JSON) [bytes].
MAX_CONFIG_BYTES = 64_000_000

_CHUNK = 1 << 20


class InputFileError(InputError):
    """An input file cannot be read as one: missing parent, special file, too big, unreadable, bad encoding."""


def file_kind(mode: int) -> str:
    """A name for the file type in ``st_mode`` ("regular file", "FIFO (named pipe)", "directory", ...)."""
    for test, name in ((stat.S_ISREG, "regular file"), (stat.S_ISDIR, "directory"),
                       (stat.S_ISFIFO, "FIFO (named pipe)"), (stat.S_ISCHR, "character device"),
                       (stat.S_ISBLK, "block device"), (stat.S_ISSOCK, "socket"), (stat.S_ISLNK, "symbolic link")):
        if test(mode):
            return name
    return "special file"  # pragma: no cover - no other type on POSIX


def read_input(path, what: str = "input file", *, limit: int = MAX_INPUT_BYTES,
               limit_name: str = "kincal.io.files.MAX_INPUT_BYTES") -> bytes:
    """The bytes of a regular file, read through one open descriptor.

    ``fstat`` on the open descriptor checks that it is a regular file (the open does not block on
    a FIFO); the bytes are counted while reading (``st_size`` is never trusted), so ``/dev/zero``
    or a growing file cannot fill the memory.

    Parameters
    ----------
    path : str or os.PathLike
        The file (symbolic links followed).
    what : str
        What the file is, for messages ("dataset file", "robot file", ...).
    limit : int
        Most bytes read; one more is refused (counted while reading, not from ``st_size``).
    limit_name : str
        The setting holding ``limit``, named in the message.

    Returns
    -------
    bytes
        The whole content.

    Raises
    ------
    FileNotFoundError
        ``path`` does not exist (or is a dangling symbolic link).
    InputFileError
        ``path`` is a folder, a FIFO, a device or a socket (refused before any read), cannot be
        opened or read (permissions, a symbolic link loop), or is longer than ``limit``.
    """
    where = os.fspath(path)
    try:
        fd = os.open(where, os.O_RDONLY | os.O_NONBLOCK | os.O_CLOEXEC | getattr(os, "O_NOCTTY", 0))
    except FileNotFoundError:
        dangling = " (a symbolic link to a missing file)" if os.path.islink(where) else ""
        raise MissingFileError(f"{what} {where} does not exist{dangling}") from None
    except IsADirectoryError:
        raise InputFileError(f"{where}: is a directory, not a {what}") from None
    except OSError as exc:  # permissions, symbolic link loops, a socket (ENXIO), ...
        try:
            kind = file_kind(os.stat(where).st_mode)
        except OSError:
            kind = "regular file"
        if kind != "regular file":
            raise InputFileError(f"{where}: is a {kind}, not a {what} (kincal reads regular files only)") from None
        raise InputFileError(f"{where}: cannot open {what} ({exc.strerror or exc})") from None
    try:
        info = os.fstat(fd)
        if not stat.S_ISREG(info.st_mode):
            raise InputFileError(f"{where}: is a {file_kind(info.st_mode)}, not a {what} (kincal reads regular files "
                                 "only)")
        os.set_blocking(fd, True)
        chunks, total = [], 0
        while True:
            chunk = os.read(fd, min(_CHUNK, limit + 1 - total))
            if not chunk:
                break
            total += len(chunk)
            if total > limit:
                raise InputFileError(f"{where}: longer than the {_size(limit)} limit of a {what} ({limit_name})")
            chunks.append(chunk)
        return b"".join(chunks)
    except OSError as exc:
        raise InputFileError(f"{where}: cannot read {what} ({exc.strerror or exc})") from None
    finally:
        os.close(fd)


def read_text(path, what: str = "input file") -> str:
    """:func:`read_input` (at most :data:`MAX_CONFIG_BYTES`) as UTF-8; a bad byte is an :class:`InputFileError`."""
    raw = read_input(path, what, limit=MAX_CONFIG_BYTES, limit_name="kincal.io.files.MAX_CONFIG_BYTES")
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise InputFileError(f"{os.fspath(path)}: {what} is not UTF-8 text ({exc})") from None


def _size(n: int) -> str:
    return f"{n / 1e6:g} MB" if n >= 1_000_000 else f"{n:,} bytes"


@contextmanager
def atomic_open(path, mode: str = "w", *, newline: str | None = None):
    """Open a hidden temporary file beside ``path`` that replaces ``path`` when the block ends.

    Parameters
    ----------
    path : str or os.PathLike
        The target; its folder must exist.
    mode : {"w", "wb"}
        Text or binary.
    newline
        As for :func:`open` (text mode only; the encoding is UTF-8).

    Yields
    ------
    file object
        Written, flushed and ``fsync``-ed, then renamed over ``path``.  If the block raises,
        the temporary file is removed and ``path`` is untouched.
    """
    if mode not in ("w", "wb"):
        raise ValueError(f"mode must be 'w' or 'wb', got {mode!r}")
    path = Path(path)
    flags = os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_CLOEXEC
    tmp, fd = beside(path, lambda tmp: os.open(tmp, flags, 0o666))  # the kernel applies the umask
    try:
        with os.fdopen(fd, mode, **({} if mode == "wb" else {"encoding": "utf-8", "newline": newline})) as handle:
            yield handle
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    _sync_folder(path.parent)


def atomic_write(path, data: bytes | str) -> Path:
    """Write ``data`` (text as UTF-8, ``\\n`` line ends kept) to ``path`` atomically; return ``path``."""
    path = Path(path)
    with atomic_open(path, "wb") as handle:
        handle.write(data.encode("utf-8") if isinstance(data, str) else data)
    return path


def atomic_symlink(target: str, link) -> Path:
    """Point the symbolic link ``link`` at ``target`` (replacing an older link) in one rename."""
    link = Path(link)
    tmp, _ = beside(link, lambda tmp: os.symlink(target, tmp))
    try:
        os.replace(tmp, link)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return link


def beside(path: Path, create, pattern: str = "{}.tmp"):
    """A new hidden name ``.NAME.<pattern>`` beside ``path`` (``{}`` a random token), and what ``create(name)``
    returned; a name ``create`` finds taken (:class:`FileExistsError`) is drawn again."""
    while True:
        tmp = path.with_name(f".{path.name}." + pattern.format(secrets.token_hex(4)))
        try:
            return tmp, create(tmp)
        except FileExistsError:  # pragma: no cover - 32 random bits taken
            continue


def _sync_folder(folder: Path) -> None:
    """``fsync`` a folder so a rename in it survives a crash (best effort: not every file system allows it)."""
    with suppress(OSError):
        fd = os.open(folder, os.O_RDONLY | os.O_DIRECTORY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
