"""Figures of identifiability and pose selection: singular-value spectra, pose-count curves, index spreads."""

from __future__ import annotations

import numpy as np
import pandas as pd

from kincal.analysis.identifiability import DEFAULT_RTOL
from kincal.plotting.style import axes


def plot_singular_values(spectra: dict, *, rtol: float = DEFAULT_RTOL, ax=None):
    """Normalised singular values ``σ_i / σ_1`` of scaled stacked Jacobians, one line per model.

    Parameters
    ----------
    spectra : dict of str to array_like (p,)
        Label and singular values (descending), e.g. ``Identifiability.singular_values``.
    rtol : float
        Rank tolerance drawn as a horizontal line.
    """
    fig, ax = axes(ax, 3.8 / 7.0)
    floor = np.finfo(float).eps * 1e-3
    for (label, s), marker in zip(spectra.items(), "osd^v<>"):
        s = np.asarray(s, dtype=float)
        ax.semilogy(np.arange(1, s.size + 1), np.maximum(s / s[0], floor), marker=marker, markersize=4,
                    linewidth=1.0, label=label)
    ax.axhline(rtol, color="k", linestyle=":", linewidth=1.0, label=f"rank tolerance {rtol:g}")
    ax.set(xlabel="singular value index i", ylabel=r"$\sigma_i / \sigma_1$ (column-scaled)")
    ax.grid(alpha=0.3, which="both")
    ax.legend()
    return fig


def plot_pose_count_curve(rows, *, noise_std: float | None = None, ax=None):
    """Validation RMS Δe (vs truth) against the number of poses, selected vs random.

    Parameters
    ----------
    rows : pandas.DataFrame or list of dict
        From :func:`kincal.experiments.pose_count.pose_count_curve`.
    noise_std : float, optional
        Measurement σ per axis [mm]; draws the per-point noise RMS ``σ√3``.
    """
    df = pd.DataFrame(rows)
    fig, ax = axes(ax, 4.2 / 7.0)
    colours = {"selected": "C0", "random": "C3"}
    styles = {"floor": ("-", "o"), "lm": ("--", "s"), "ekf": (":", "^")}
    for (design, estimator), group in df.groupby(["design", "estimator"], sort=False):
        g = group.replace([np.inf], np.nan).groupby("n_poses")["rms_vs_truth_mm"]
        med, lo, hi = g.median(), g.quantile(0.0), g.quantile(1.0)
        line, marker = styles.get(estimator, ("-.", "x"))
        label = f"{design}, {'linear-Gaussian floor' if estimator == 'floor' else estimator}"
        ax.plot(med.index.to_numpy(), 1000 * med.to_numpy(), linestyle=line, marker=marker,
                markersize=4, color=colours.get(design, "C7"), label=label)
        if estimator == "floor":
            ax.fill_between(med.index.to_numpy(), 1000 * lo.to_numpy(), 1000 * hi.to_numpy(),
                            color=colours.get(design, "C7"), alpha=0.12, linewidth=0)
    if noise_std is not None:
        ax.axhline(1000 * noise_std * np.sqrt(3), color="k", linewidth=0.8, linestyle=":",
                   label=r"tracker noise per point, $\sigma\sqrt{3}$")
    ax.axvline(8, color="grey", linewidth=0.8, linestyle="--")
    ax.text(8, 0.02, " 8 (memoir's bound)", color="grey", transform=ax.get_xaxis_transform(), va="bottom")
    ax.set(xscale="log", yscale="log", xlabel="number of identification poses N",
           ylabel="validation RMS Δe vs truth [µm]")
    ax.grid(alpha=0.3, which="both")
    ax.legend(ncol=2, loc="upper right")
    return fig


def plot_index_spread(rows, *, criteria=("O1", "O2", "O3", "O4", "O5", "A", "V"), ax=None):
    """Each index of random pose sets (box) and of sets selected by each criterion (markers).

    Values are divided by the median over the random sets, so 1 is "typical random".

    Parameters
    ----------
    rows : pandas.DataFrame or list of dict
        From :func:`kincal.analysis.observability.design_comparison`.
    criteria : sequence of str
    """
    df = pd.DataFrame(rows)
    fig, ax = axes(ax, 4.0 / 7.5)
    random = df[df.design == "random"]
    med = random[list(criteria)].median()
    positions = np.arange(len(criteria))
    ax.boxplot([random[c] / med[c] for c in criteria], positions=positions, widths=0.5, showfliers=True)
    selected = df[df.design != "random"]
    for k, (_, r) in enumerate(selected.iterrows()):
        ax.scatter(positions + (k - len(selected) / 2) * 0.06, [r[c] / med[c] for c in criteria], s=14,
                   marker="o", label=r["design"], zorder=3)
    ax.set_xticks(positions, criteria)
    ax.set(yscale="log", ylabel="index / median over random sets")
    ax.grid(alpha=0.3, which="both", axis="y")
    ax.legend(ncol=2)
    return fig
