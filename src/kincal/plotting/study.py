"""Figures of the Monte Carlo study: floor ratios, run times, pose counts."""

from __future__ import annotations

import numpy as np

from kincal.plotting.style import axes
from kincal.study.summary import in_order, noise_name


def _ok(frame, value):
    ok = frame[frame["status"] == "ok"]
    return ok[np.isfinite(ok[value].astype(float))]


def _boxes(ax, data, labels, value, **options) -> None:
    """One box of ``value`` per method of ``labels`` that has values, at its index in ``labels``."""
    values = [data.loc[data["label"] == label, value].to_numpy(float) for label in labels]
    positions = [k for k, v in enumerate(values) if v.size]
    if positions:
        ax.boxplot([values[k] for k in positions], positions=positions, widths=0.6, flierprops={"markersize": 2},
                   **options)


def plot_floor_ratios(frame, *, value: str = "ratio_vs_truth", fig=None):
    """Box plots of Δe / floor per method, one panel per (truth preset, noise model), log scale.

    Parameters
    ----------
    frame : pandas.DataFrame
        Study table (``main`` sub-study).
    value : str
        Metric (default: validation RMS of Δe against the truth over its floor).
    """
    data = _ok(frame, value).copy()
    data["noise_model"] = data["noise"].map(noise_name)
    truths, noises = in_order(frame["truth"]), in_order(frame["noise"].map(noise_name))
    labels = in_order(frame["label"])
    fig, panels = axes(None, (2.9 * len(truths) + 0.8) / (2.6 * len(noises) + 1.0), fig=fig, nrows=len(truths),
                       ncols=len(noises), sharex=True, sharey=True, squeeze=False)
    for i, truth in enumerate(truths):
        for j, noise in enumerate(noises):
            ax = panels[i, j]
            cell = data[(data["truth"] == truth) & (data["noise_model"] == noise)]
            _boxes(ax, cell, labels, value, showfliers=True)
            ax.axhline(1.0, color="tab:green", lw=1.0, ls="--")
            ax.set(yscale="log", title=f"{truth} truth, {noise}")
            ax.set_xticks(range(len(labels)))
            ax.set_xticklabels(labels, rotation=70)
            if j == 0:
                ax.set_ylabel("validation Δe RMS / floor")
    fig.suptitle("Δe against the truth over the noise floor (dashed: the floor)")
    return fig


def plot_run_times(frame, *, ax=None):
    """Box plots of the calibration run time per method [s], log scale."""
    fig, ax = axes(ax, 3.2 / 7.0)
    data = _ok(frame, "run_time_s")
    labels = in_order(frame["label"])
    _boxes(ax, data, labels, "run_time_s")
    ax.set(yscale="log", xticks=range(len(labels)))
    ax.set_xticklabels(labels, rotation=45)
    ax.set(ylabel="run time [s]", title="Calibration run time per trial (100 poses)")
    return fig


def plot_pose_counts(frame, *, value: str = "val_rms_vs_truth_mm", fig=None, ylabel="validation Δe RMS vs truth [mm]"):
    """Median and interquartile band of ``value`` against n_identification, per method; one panel per truth."""
    data = _ok(frame, value)
    truths = in_order(frame["truth"])
    fig, panels = axes(None, 0.62, fig=fig, ncols=len(truths), sharey=True, squeeze=False)
    for ax, truth in zip(panels[0], truths):
        cell = data[data["truth"] == truth]
        for label in in_order(frame["label"]):
            sel = cell[cell["label"] == label].groupby("n_identification")[value]
            if not len(sel):
                continue
            q = sel.quantile([0.25, 0.5, 0.75]).unstack()
            line, = ax.plot(q.index, q[0.5], marker="o", ms=3, label=label)
            ax.fill_between(q.index, q[0.25], q[0.75], color=line.get_color(), alpha=0.15)
        ax.axvline(8, color="0.4", lw=0.8, ls=":")
        ax.set(xscale="log", yscale="log", xlabel="identification poses n", title=f"{truth} truth (dotted: n = 8)")
    panels[0, 0].set_ylabel(ylabel)
    panels[0, -1].legend(loc="upper right")
    return fig
