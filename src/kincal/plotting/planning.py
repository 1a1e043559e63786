"""Figures of campaign planning (:mod:`kincal.arm.planning`)."""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from kincal.plotting.style import axes


def plot_plan_curve(curve, *, n_planned: int | None = None, ax=None):
    """Predicted validation error against the number of poses, planned and random.

    Parameters
    ----------
    curve : pandas.DataFrame or list of dict
        ``CampaignPlan.curve`` or ``curve.csv`` of ``kincal plan``: ``n_poses``,
        ``planned_mm``, ``random_median_mm``, ``random_p10_mm``, ``random_p90_mm``.
    n_planned : int, optional
        Marks the planned count.
    """
    frame = pd.DataFrame(curve)
    fig, ax = axes(ax, 3.6 / 6.5)
    n = frame["n_poses"].to_numpy()
    ax.fill_between(n, frame["random_p10_mm"] * 1e3, frame["random_p90_mm"] * 1e3, color="C1", alpha=0.25,
                    label="random poses, 10–90 %")
    ax.plot(n, frame["random_median_mm"] * 1e3, "o-", color="C1", markersize=3, label="random poses, median")
    ax.plot(n, frame["planned_mm"] * 1e3, "s-", color="C0", markersize=3, label="planned poses")
    if n_planned is not None:
        ax.axvline(n_planned, color="k", linestyle=":", linewidth=1.0, label=f"N = {n_planned}")
    ax.set(xscale="log", yscale="log", xlabel="number of measured poses N",
           ylabel="predicted validation RMS vs truth [µm]")
    ax.grid(alpha=0.3, which="both")
    ax.legend()
    ax.set_xticks(np.unique(n)[:: max(1, len(np.unique(n)) // 6)])
    ax.get_xaxis().set_major_formatter(plt.ScalarFormatter())
    return fig
