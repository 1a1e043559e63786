"""Figures of the particle-filter chapter: importance weights, resampling (Figure 18), ESS, collapse, posteriors."""

from __future__ import annotations

import numpy as np

from kincal.particles.resampling import RESAMPLERS
from kincal.plotting import style

__all__ = [
    "plot_credible_intervals",
    "plot_degeneracy",
    "plot_importance_sampling",
    "plot_resampling",
    "plot_tempering",
]

_SCHEME_COLOURS = {"multinomial": "C0", "stratified": "C1", "systematic": "C2", "residual": "C3"}


def plot_importance_sampling(particles, log_weights, density_grid, densities: dict, *, ax=None):
    """Particles drawn from a proposal, their normalised importance weights as stems, and reference densities.

    Parameters
    ----------
    particles : ndarray (N,)
    log_weights : ndarray (N,)
    density_grid : ndarray (G,)
    densities : dict label -> ndarray (G,)
        Curves to draw (e.g. proposal, exact posterior), in the x units.
    """
    fig, ax = style.axes(ax, 3.2 / 7)
    w = np.exp(log_weights - np.max(log_weights))
    w /= w.sum()
    scale = max(d.max() for d in densities.values()) / w.max()
    ax.vlines(particles, 0, w * scale, color="0.4", lw=0.8, label="importance weight (scaled)")
    for i, (label, d) in enumerate(densities.items()):
        ax.plot(density_grid, d, color=f"C{i}", lw=2, label=label)
    ax.set(xlabel="x", ylabel="density")
    ax.legend(frameon=False)
    return fig


def plot_resampling(weights, rng: np.random.Generator, *, schemes=("multinomial", "stratified", "systematic", "residual"),
                    axes=None):
    """The resampling step of the memoir's Figure 18, for each scheme.

    Top: the N weighted particles (stem height = weight).  Below, one row per
    scheme: the cumulative-weight strip [0, 1) cut into the particles' weights,
    the uniform points the scheme draws (multinomial: N independent; stratified:
    one per stratum; systematic: one offset shared by all strata) and the
    number of copies each particle receives, against the expected N w.
    """
    w = np.asarray(weights, dtype=float)
    n = w.size
    fig, axes = style.axes(axes, (1.25 * (len(schemes) + 1) + 0.6) / 7.5, nrows=len(schemes) + 1, sharex=False)
    top = axes[0]
    top.bar(np.arange(n), w, color="0.6", width=0.6)
    top.plot(np.arange(n), np.full(n, 1 / n), "k:", lw=1, label="1/N")
    top.set(ylabel="weight", xticks=np.arange(n), title="weighted particles before resampling")
    top.legend(frameon=False)
    edges = np.r_[0.0, np.cumsum(w)]
    for ax, scheme in zip(axes[1:], schemes):
        colour = _SCHEME_COLOURS.get(scheme, "C4")
        for i in range(n):
            ax.barh(0, w[i], left=edges[i], height=0.5, color=f"C{i % 10}", alpha=0.35, edgecolor="k", lw=0.5)
        seed = rng.integers(2**63)  # the points drawn below are the ones the scheme draws from this seed
        counts = np.bincount(RESAMPLERS[scheme](w, np.random.default_rng(seed)), minlength=n)
        draw = np.random.default_rng(seed)
        u = {"multinomial": lambda: np.sort(draw.random(n)), "stratified": lambda: (np.arange(n) + draw.random(n)) / n,
             "systematic": lambda: (np.arange(n) + draw.random()) / n}.get(scheme, lambda: None)()
        if u is not None:
            ax.plot(u, np.zeros(n), "v", color=colour, ms=6)
            if scheme != "multinomial":
                ax.vlines(np.arange(n + 1) / n, -0.3, 0.3, color="k", lw=0.4, linestyles=":")
        for i in range(n):
            ax.text(0.5 * (edges[i] + edges[i + 1]), 0.42, str(counts[i]), ha="center", va="bottom")
        ax.set(xlim=(0, 1), ylim=(-0.4, 0.75), yticks=[])
        label = scheme if u is not None else "residual: floor(N w) copies + draws on the rest"
        ax.set_ylabel(scheme[:5] + ".", rotation=0, ha="right", va="center")
        ax.set_title(label, loc="left")
    axes[-1].set_xlabel("cumulative weight (numbers: copies of each particle)")
    return fig


def plot_degeneracy(histories: dict, n_particles: int, *, what=("ess", "n_distinct"), axes=None):
    """ESS and distinct particles per measurement, one curve per run.

    Parameters
    ----------
    histories : dict label -> mapping with ``"ess"`` (K,) and ``"n_distinct"`` (K,)
    n_particles : int
    """
    fig, axes = style.axes(axes, 3.2 / (4.2 * len(what)), ncols=len(what), squeeze=False)
    axes = np.ravel(axes)
    titles = {"ess": "effective sample size", "n_distinct": "distinct particles after resampling"}
    for ax, key in zip(axes, what):
        for i, (label, h) in enumerate(histories.items()):
            values = np.asarray(h[key], dtype=float)
            ax.plot(np.arange(1, values.size + 1), values, color=f"C{i}", lw=1.5, label=label)
        ax.axhline(n_particles, color="k", lw=0.8, ls=":")
        ax.set(yscale="log", ylim=(0.8, 1.5 * n_particles))
        ax.set(xlabel="measurement k", title=titles.get(key, key))
    axes[0].legend(frameon=False)
    return fig


def plot_tempering(temperatures, ess, n_particles: int, *, ax=None):
    """The adaptive tempering schedule λ_t and the ESS kept at each step."""
    fig, ax = style.axes(ax, 3.2 / 5)
    t = np.arange(len(temperatures))
    ax.step(t, temperatures, where="post", color="C0", label="temperature λ")
    ax.set_xlabel("tempering step")
    ax.set_ylabel("λ", color="C0")
    ax.set_ylim(-0.02, 1.05)
    twin = ax.twinx()
    twin.plot(t[1:], np.asarray(ess) / n_particles, "o", color="C1", ms=4, label="ESS / N")
    twin.set_ylim(0, 1.05)
    twin.set_ylabel("ESS / N", color="C1")
    return fig


def plot_credible_intervals(results: dict, names, truth=None, *, scale=None, units=None, ax=None):
    """Estimates with their credible (or ±1.96σ) intervals, per parameter and method.

    Parameters
    ----------
    results : dict label -> (estimate (p,), lower (p,), upper (p,))
    names : sequence of str (p,)
    truth : ndarray (p,), optional
        Subtracted from everything (the plot shows errors) when given.
    scale : ndarray (p,), optional
        Divides the errors (e.g. the posterior standard deviation) for a common axis.
    """
    p = len(names)
    fig, ax = style.axes(ax, 3.6 / max(6, 0.45 * p + 2))
    ref = np.zeros(p) if truth is None else np.asarray(truth, dtype=float)
    s = np.ones(p) if scale is None else np.asarray(scale, dtype=float)
    k = len(results)
    for i, (label, (est, lo, hi)) in enumerate(results.items()):
        x = np.arange(p) + (i - (k - 1) / 2) * 0.8 / max(k, 1)
        e = (np.asarray(est) - ref) / s
        lower = (np.asarray(lo) - ref) / s
        upper = (np.asarray(hi) - ref) / s
        ax.errorbar(x, e, yerr=[e - lower, upper - e], fmt="o", ms=3, lw=1, capsize=2, color=f"C{i}", label=label)
    ax.axhline(0, color="k", lw=0.8)
    ax.set_xticks(np.arange(p))
    ax.set_xticklabels(names, rotation=60)
    ylabel = "estimate − truth" if truth is not None else "estimate"
    if scale is not None:
        ylabel += " (in posterior σ)"
    elif units:
        ylabel += f" [{units}]"
    ax.set_ylabel(ylabel)
    ax.legend(frameon=False)
    return fig
