"""Plotting helpers used by the chapter notebooks.

Conventions: every plotting function takes ``ax=None`` (or ``fig=None``) and
returns the figure; none calls ``plt.show()``; units appear in axis labels.
Figures are written to disk only through :func:`save_figure`.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path


def save_figure(fig, path, *, formats=("png", "svg"), dpi: int = 150) -> list[Path]:
    """Save ``fig`` as ``path`` with each suffix in ``formats``, atomically.

    Parameters
    ----------
    fig : matplotlib.figure.Figure
    path : str or os.PathLike
        Target path; its suffix, if any, is replaced by each format.
    formats : sequence of str
        File formats to write (``"png"``, ``"svg"``, ``"pdf"``).
    dpi : int
        Resolution of raster formats.

    Returns
    -------
    list of pathlib.Path
        The files written.

    Notes
    -----
    Files get the permissions of any file the process creates (``0o666`` less
    the umask), like the CSV and JSON files beside them.
    Raster output is deterministic for fixed inputs; SVG output has its
    random ids fixed (``svg.hashsalt``) and no date, so reruns are identical.
    """
    import matplotlib

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    written = []
    for fmt in formats:
        target = path.with_suffix(f".{fmt}")
        fd, tmp = tempfile.mkstemp(dir=target.parent, prefix=f".{target.name}.", suffix=f".{fmt}")
        os.close(fd)
        try:
            with matplotlib.rc_context({"svg.hashsalt": "kincal"}):
                fig.savefig(tmp, format=fmt, dpi=dpi, bbox_inches="tight", metadata=_metadata(fmt))
            os.chmod(tmp, _file_mode())  # mkstemp makes 0600; a figure is as readable as a CSV
            os.replace(tmp, target)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise
        written.append(target)
    return written


def _file_mode() -> int:
    """The mode ``open()`` gives a new file: ``0o666`` less the process umask."""
    umask = os.umask(0o022)
    os.umask(umask)
    return 0o666 & ~umask


def _metadata(fmt: str) -> dict:
    if fmt == "png":
        return {"Software": None}
    if fmt in ("svg", "pdf"):
        return {"Date": None, "Creator": None} if fmt == "svg" else {"CreationDate": None, "Creator": None, "Producer": None}
    return {}
