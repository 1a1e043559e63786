"""Plotting helpers used by the chapter notebooks.

Conventions: every plotting function takes ``ax=None`` (or ``fig=None``) and
returns the figure; none calls ``plt.show()``; units appear in axis labels.
Figures are written to disk only through :func:`save_figure`.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib
import matplotlib.pyplot as plt
from matplotlib.figure import Figure
from matplotlib.text import Text

from kincal.io.files import atomic_open
from kincal.plotting import style
from kincal.plotting.style import BOOK_CAPTION_PX, BOOK_COLUMN_PX


def save_figure(fig, path, *, formats=("png", "svg"), dpi: int = 150) -> list[Path]:
    """Save ``fig`` as ``path`` with each suffix of ``formats`` (``"png"``, ``"svg"``, ``"pdf"``).

    Each file is written atomically (:func:`kincal.io.files.atomic_open`), raster at ``dpi``;
    SVG ids are fixed (``svg.hashsalt``) and no date is written, so reruns give identical files.
    Returns the paths written.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    written = []
    for fmt in formats:
        target = path.with_suffix(f".{fmt}")
        with atomic_open(target, "wb") as handle, matplotlib.rc_context({"svg.hashsalt": "kincal"}):
            fig.savefig(handle, format=fmt, dpi=dpi, bbox_inches="tight", metadata=_METADATA.get(fmt, {}))
        written.append(target)
    return written


#: Metadata left out of each format, so that reruns write identical files.
_METADATA = {"png": {"Software": None}, "svg": {"Date": None, "Creator": None},
             "pdf": {"CreationDate": None, "Creator": None, "Producer": None}}


def enlarge_text(fig, *, column_px: float = BOOK_COLUMN_PX, min_text_px: float = BOOK_CAPTION_PX) -> float:
    """Scale every text of ``fig`` so that none is under ``min_text_px`` CSS pixels once shown in a
    column of ``column_px``; returns the factor applied (1.0 if none was needed).

    A figure ``W`` inches wide is shown ``min(1, column_px / (W dpi))`` times its size, so text of
    ``s`` points appears ``s / 72 · min(dpi, column_px / W)`` pixels tall; every text is scaled by
    one factor (proportions kept), re-measured after each pass (at most three).
    """
    for text in fig.texts:  # figure-level texts (suptitles) wrap to the figure instead of widening it
        text.set_wrap(True)
    total = 1.0
    for _ in range(3):  # the shown width is the tight bounding box's, which grows with the text: iterate
        fig.canvas.draw()
        width_in = max(float(fig.get_size_inches()[0]), fig.get_tightbbox(fig.canvas.get_renderer()).width)
        px_per_pt = min(float(fig.dpi), column_px / width_in) / 72.0
        texts = [t for t in fig.findobj(Text) if t.get_visible() and t.get_text().strip()]
        ticks = [axis for ax in fig.axes for axis in (getattr(ax, n, None) for n in ("xaxis", "yaxis", "zaxis")) if axis]
        tick_labels = {id(lab) for axis in ticks for lab in axis.get_ticklabels()}
        sizes = [t.get_fontsize() for t in texts]
        if not sizes:
            return total
        factor = min_text_px / (min(sizes) * px_per_pt)
        if factor <= 1.0 + 1e-6:
            return total
        factor *= 1.02  # a little margin so that the next pass converges from above
        tick_sizes = [(axis, axis.get_ticklabels()[0].get_fontsize() if axis.get_ticklabels() else 10.0) for axis in ticks]
        for text in texts:
            if id(text) not in tick_labels:  # tick labels are resized through their axis, once
                text.set_fontsize(text.get_fontsize() * factor)
        for axis, size in tick_sizes:
            axis.set_tick_params(labelsize=size * factor)
        if fig.get_layout_engine() is None:
            fig.set_layout_engine("constrained")  # make room for the larger text
        total *= factor
    return total


def book_figures(*, column_px: float = BOOK_COLUMN_PX, min_text_px: float = BOOK_CAPTION_PX) -> None:
    """Draw every figure of a notebook in the book's style: the style as matplotlib's default and,
    in an IPython kernel, a PNG formatter applying :func:`~kincal.plotting.style.finish` and
    :func:`enlarge_text` (to displayed and glued figures alike)."""
    style.use()
    try:
        from IPython import get_ipython
    except ImportError:  # pragma: no cover - IPython comes with the book extras
        return
    shell = get_ipython()
    if shell is None:
        return
    from IPython.core.pylabtools import print_figure

    # The inline backend registers its own figure formatter when it is activated (matplotlib resolves
    # the backend lazily) and drops it when code switches backend (``matplotlib.use("Agg")``): activate
    # it now, register ours after it, and register ours again before every cell.
    plt.switch_backend(plt.get_backend())

    def png(fig):
        style.finish(fig)
        enlarge_text(fig, column_px=column_px, min_text_px=min_text_px)
        return print_figure(fig, "png", bbox_inches="tight")

    def register(*_):
        shell.display_formatter.formatters["image/png"].for_type(Figure, png)

    register()
    shell.events.register("pre_run_cell", register)
