"""Figures of the real-arm chapter (:mod:`kincal.experiments.real_arm`)."""

from __future__ import annotations

import numpy as np

from kincal.plotting.style import axes


def plot_error_vs_poses(rows, *, reference_mm=None, ax=None):
    """Validation mean position error [mm] against the number of identification poses.

    Parameters
    ----------
    rows : list of dict
        :func:`kincal.experiments.real_arm.error_vs_poses` rows (``poses``, ``data``, ``mean_mm``).
    reference_mm : float, optional
        A horizontal reference line (e.g. the dataset README's plain geometric figure).
    """
    _, ax = axes(ax, 3.4 / 6.0)
    for label, marker in (("positions only", "o"), ("full pose", "s")):
        sub = [r for r in rows if r["data"] == label]
        counts = sorted({r["poses"] for r in sub})
        values = [[r["mean_mm"] for r in sub if r["poses"] == n] for n in counts]
        mean = np.array([np.mean(v) for v in values])
        low = mean - np.array([np.min(v) for v in values])
        high = np.array([np.max(v) for v in values]) - mean
        ax.errorbar(counts, mean, yerr=[low, high], marker=marker, capsize=3, label=label)
    if reference_mm is not None:
        ax.axhline(reference_mm, color="0.5", ls="--", lw=1, label=f"dataset README, 200 poses ({reference_mm} mm)")
    ax.set(xscale="log", xlabel="identification poses (series C, random)", ylabel="validation mean position error [mm]")
    ax.legend()
    ax.grid(True, which="both", alpha=0.3)
    return ax.figure
