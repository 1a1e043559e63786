"""Figures of the Kalman-filter chapter (notebook 02); lengths in mm, angles in mrad where noted."""

from __future__ import annotations

import numpy as np
from matplotlib.patches import Ellipse

from kincal.plotting import style
from kincal.units import DEG


def covariance_ellipse(mean, cov, ax, *, n_std: float = 2.0, **kwargs):
    """Draw the ``n_std``-sigma ellipse of a 2-D Gaussian on ``ax``."""
    values, vectors = np.linalg.eigh(cov)
    angle = np.arctan2(vectors[1, -1], vectors[0, -1]) / DEG  # matplotlib takes degrees
    width, height = 2 * n_std * np.sqrt(values[::-1])
    ellipse = Ellipse(mean, width, height, angle=angle, fill=False, **kwargs)
    ax.add_patch(ellipse)
    return ellipse


def plot_constant_velocity(demo: dict, ax=None):
    """KF on the constant-velocity example: truth, measurements, estimate ± 2σ."""
    fig, ax = style.axes(ax, 3.5 / 7)
    t = demo["time"]
    ax.plot(t, demo["z"], ".", color="0.6", label="measurements $z_k$")
    ax.plot(t, demo["truth"][:, 0], "k-", lw=1, label="true position")
    est, std = demo["estimate"][:, 0], demo["std"][:, 0]
    ax.plot(t, est, "C0-", label=r"estimate $\hat x_k$")
    ax.fill_between(t, est - 2 * std, est + 2 * std, color="C0", alpha=0.2, label=r"$\pm 2\sigma$")
    ax.set(xlabel="time step k", ylabel="position [m]")
    ax.legend(loc="upper left")
    return fig


def plot_unscented_transform(demo: dict, axes=None):
    """Sigma points before and after the nonlinear map, with EKF, UT and Monte Carlo ellipses."""
    fig, (left, right) = style.axes(axes, 4 / 10, ncols=2)
    pts = demo["points"]
    w = demo["weights"].mean
    left.scatter(pts[:, 1], pts[:, 0], c="C3", zorder=3, label="sigma points")
    covariance_ellipse(demo["prior_mean"][::-1], demo["prior_cov"][::-1, ::-1], left, color="k", label="prior 2σ")
    for p, weight in zip(pts, w):
        left.annotate(f"{weight:.2f}", (p[1], p[0]), textcoords="offset points", xytext=(4, 4))
    left.set(xlabel="bearing [rad]", ylabel="range [m]", title="(range, bearing) with weights $W^{(m)}$")
    left.autoscale_view()
    s = demo["samples"]
    right.plot(s[:, 0], s[:, 1], ",", color="0.7")
    right.scatter(demo["transformed"][:, 0], demo["transformed"][:, 1], c="C3", zorder=3, label="transformed sigma points")
    for key, color, label in (("mc", "k", "Monte Carlo"), ("ukf", "C3", "unscented"), ("ekf", "C0", "linearised (EKF)")):
        covariance_ellipse(demo[f"{key}_mean"], demo[f"{key}_cov"], right, color=color, label=f"{label} 2σ")
        right.plot(*demo[f"{key}_mean"], "+", color=color, ms=12)
    right.set(xlabel="x [m]", ylabel="y [m]")
    right.set_aspect("equal", adjustable="datalim")
    right.legend(loc="lower center")
    right.set_title("after the map")
    return fig


def plot_convergence(results: dict, names, *, truth=None, fig=None):
    """Estimate (± 2σ) of some parameters after each measurement, for several methods.

    Parameters
    ----------
    results : dict of str to CalibrationResult
        Filters with a per-measurement history.
    names : sequence of str
        Parameters to show (one panel each); mm shown in mm, rad in mrad.
    truth : dict of str to float, optional
        True deviations (drawn as a dashed line).
    """
    names = list(names)
    rows = (len(names) + 1) // 2
    fig, panels = style.axes(None, 2.6 * rows / 10, fig=fig, nrows=rows, ncols=2, squeeze=False, sharex=True)
    panels = panels.ravel()
    for ax, name in zip(panels, names):
        for i, (label, res) in enumerate(results.items()):
            j = res.names.index(name)
            factor = 1e3 if res.units[j] == "rad" else 1.0
            est = res.history["estimate"][:, j] * factor
            std = np.sqrt(res.history["variance"][:, j]) * factor
            k = np.arange(1, est.size + 1)
            ax.plot(k, est, color=f"C{i}", label=label)
            ax.fill_between(k, est - 2 * std, est + 2 * std, color=f"C{i}", alpha=0.15)
        unit = "mrad" if results[next(iter(results))].units[j] == "rad" else "mm"
        if truth is not None and name in truth:
            ax.axhline(truth[name] * (1e3 if unit == "mrad" else 1.0), color="k", ls="--", lw=1, label="truth")
        ax.set(title=name, ylabel=f"deviation [{unit}]")
    for ax in panels[len(names):]:
        ax.set_visible(False)
    fig.supxlabel("measurement k")  # the panels share the axis: one label under them
    panels[0].legend()
    return fig


def plot_std_history(results: dict, name: str, ax=None):
    """Posterior standard deviation of one parameter after each measurement (log scale)."""
    fig, ax = style.axes(ax, 3.5 / 6)
    for i, (label, res) in enumerate(results.items()):
        j = res.names.index(name)
        factor = 1e3 if res.units[j] == "rad" else 1.0
        std = np.sqrt(res.history["variance"][:, j]) * factor
        ax.plot(np.arange(1, std.size + 1), std, color=f"C{i}", label=label)
    unit = "mrad" if res.units[j] == "rad" else "mm"
    ax.set(yscale="log", xlabel="measurement k", ylabel=f"posterior σ of {name} [{unit}]")
    ax.legend()
    return fig
