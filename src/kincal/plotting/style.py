"""The book's one figure style: figures drawn at the width of the text column, text at caption size.

A figure of the book is shown at ``min(1, column / width)`` of its pixel width, so text drawn at
``s`` points on a figure ``COLUMN_IN`` inches wide at ``DPI`` appears ``s / 72 · DPI`` pixels tall:
with :data:`FONT_PT` every text is at least the book's caption size (14 px) *without* being scaled
afterwards, and the layout (constrained) is computed for the text the reader sees.

Every plotting function of :mod:`kincal.plotting` makes its figure with :func:`figure` (or accepts
an ``ax``/``fig`` from one), and never sets a font size of its own.  :func:`finish` is what the book
applies to every figure before showing it: log axes lose the minor tick labels that run into one
another (``3×10¹4×10¹``) and keep readable major ones.
"""

from __future__ import annotations

import matplotlib
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.ticker import LogLocator, NullFormatter

#: Width of the book's text column in CSS pixels (a wider figure is scaled down to it) and the size
#: of the book's captions: figure text is never smaller than a caption on the page.
BOOK_COLUMN_PX = 672
BOOK_CAPTION_PX = 14
#: Resolution figures are drawn and shown at (pixels per inch).
DPI = 100
#: Figure width: exactly the column.
COLUMN_IN = BOOK_COLUMN_PX / DPI
#: One text size for everything (titles, labels, ticks, legends): 10.5 pt at 100 dpi is 14.6 px.
FONT_PT = 10.5

#: Matplotlib settings of the style (applied by :func:`use`).
RC = {
    "figure.dpi": DPI,
    "figure.figsize": (COLUMN_IN, 0.6 * COLUMN_IN),
    "figure.constrained_layout.use": True,
    **dict.fromkeys(("font.size", "axes.titlesize", "axes.labelsize", "xtick.labelsize", "ytick.labelsize",
                     "legend.fontsize", "legend.title_fontsize", "figure.titlesize", "figure.labelsize"), FONT_PT),
    "legend.framealpha": 0.85,
    "legend.borderaxespad": 0.3,
    "legend.handlelength": 1.6,
    "legend.columnspacing": 1.0,
    "axes.grid": True,
    "grid.alpha": 0.3,
    "lines.markersize": 4.0,
}


def use() -> None:
    """Make the book's style matplotlib's default for this process (idempotent)."""
    matplotlib.rcParams.update(RC)


def column(height: float) -> tuple[float, float]:
    """A ``figsize`` of the column's width and ``height`` × that width (inches)."""
    return (COLUMN_IN, float(height) * COLUMN_IN)


def figure(height: float = 0.6, *, nrows: int = 1, ncols: int = 1, **subplots):
    """A figure of the column's width and ``height`` × that width, with constrained layout.

    Parameters
    ----------
    height : float
        Height as a fraction of the column width.
    nrows, ncols : int
        Panels; ``0`` for no axes (the caller adds its own, e.g. a 3-D axes).
    **subplots
        Passed to :meth:`matplotlib.figure.Figure.subplots` (``sharex``, ``width_ratios``...).

    Returns
    -------
    (Figure, Axes or ndarray of Axes or None)
    """
    use()  # figure.dpi is DPI from here on
    if nrows == 0 or ncols == 0:
        return plt.figure(figsize=column(height), layout="constrained"), None
    return axes(None, height, nrows=nrows, ncols=ncols, **subplots)


def axes(ax=None, height: float | None = None, *, fig=None, **subplots):
    """``(figure, axes)``: ``ax`` (an Axes or a sequence of them) and its figure, else the panels of
    :meth:`matplotlib.figure.Figure.subplots` (``nrows``, ``ncols``, ``sharex``...; one axes by
    default) on ``fig`` or on a new constrained-layout figure of the column's width and ``height`` ×
    that width high (matplotlib's default size if None): how every plotting function gets its axes."""
    if ax is not None:
        return (ax.figure if hasattr(ax, "figure") else ax[0].figure), ax
    if fig is None:
        fig = plt.figure(figsize=None if height is None else column(height), layout="constrained")
    return fig, fig.subplots(**subplots)


def _plain(value, _pos=None) -> str:
    return f"{value:g}" if 1e-3 <= abs(value) < 1e5 else f"{value:.0e}".replace("e-0", "e-").replace("e+0", "e")


def tidy_log_axis(axis) -> None:
    """Label a log axis with readable, non-overlapping ticks.

    Minor ticks keep their marks but lose their labels.  When the view spans less than two
    decades, the major ticks are 1, 2 and 5 times the powers of ten, written plainly (``20``, ``50``),
    so a short axis still has labels.
    """
    if axis.get_scale() != "log":
        return
    low, high = sorted(axis.get_view_interval())
    if not (np.isfinite(low) and np.isfinite(high)) or low <= 0:
        return
    axis.set_minor_formatter(NullFormatter())
    if np.log10(high / low) < 2.0:
        axis.set_major_locator(LogLocator(base=10, subs=(1.0, 2.0, 5.0)))
        axis.set_major_formatter(_plain)


def finish(fig):
    """What the book does to every figure before showing it: tidy log axes.  Returns ``fig``."""
    for ax in fig.axes:
        for name in ("xaxis", "yaxis"):
            tidy_log_axis(getattr(ax, name))
    return fig
