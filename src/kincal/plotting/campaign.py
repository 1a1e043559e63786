"""Figures of a simulated laser-tracker campaign: noise models and workspace coverage."""

from __future__ import annotations

import math

import numpy as np
from matplotlib.patches import Circle, Rectangle

from kincal.formats.robots import load_robot
from kincal.plotting.style import axes
from kincal.simulation.configurations import link_segments
from kincal.units import DEG


def plot_noise_models(models: dict, rng: np.random.Generator, *, n: int = 200_000, span: float = 0.06, ax=None):
    """Error distribution of each noise model on one axis, log-density histogram.

    Parameters
    ----------
    models : dict of str to NoiseModel
        Label and model; the tracker model is sampled at 3 m from the tracker.
    rng : numpy.random.Generator
    n : int
        Samples per model.
    span : float
        Half-width of the plotted error range [mm].
    """
    fig, ax = axes(ax, 4.0 / 7.0)
    tracker = np.array([3000.0, 0.0, 0.0])
    points = np.zeros((n, 3))
    bins = np.linspace(-span, span, 121)
    for label, model in models.items():
        error = model.sample(rng, points, tracker)[:, 0] - points[:, 0]
        std = model.std(points[:1], tracker)[0, 0]
        std_text = f"std {1000 * std:.1f} µm" if math.isfinite(std) else "std ∞"
        ax.hist(error, bins=bins, density=True, histtype="step", linewidth=1.4, label=f"{label} ({std_text})")
    ax.set(yscale="log", xlabel="measurement error along x [mm]", ylabel="density [1/mm]")
    ax.set_xlim(-span, span)
    ax.legend(loc="lower center")
    ax.grid(alpha=0.3)
    return fig


def plot_coverage(robot, campaigns: dict, workcell, *, arm_q=None, fig=None):
    """Identification and validation SMR positions around the arm, top and side views.

    Parameters
    ----------
    robot : Robot or str
    campaigns : dict of str to (Dataset, Dataset)
        Label (e.g. ``"small"``, ``"large"``) to the identification and
        validation datasets; one row of the figure per campaign.
    workcell : Workcell
        For the tracker direction, floor and keep-out zone.
    arm_q : array_like, shape (n,), optional
        Configuration of the arm drawn for scale [rad]; default a reach
        toward the tracker.
    """
    robot = load_robot(robot)
    rows = len(campaigns)
    fig, panels = axes(None, 4.2 * rows / 10.0, fig=fig, nrows=rows, ncols=2, squeeze=False)
    if arm_q is None:
        arm_q = np.zeros(robot.n_joints)
        if robot.n_joints >= 3:
            arm_q[1], arm_q[2] = -20 * DEG, 20 * DEG
    starts, ends, _ = link_segments(robot, np.atleast_2d(arm_q))
    line = np.vstack([starts[0], ends[0, -1:]])
    tracker = workcell.tracker_position
    direction = tracker[:2] / max(np.linalg.norm(tracker[:2]), 1e-9)
    for row, (label, (ident, valid)) in enumerate(campaigns.items()):
        top, side = panels[row]
        for ax, (i, j) in ((top, (0, 1)), (side, (0, 2))):
            for data, name, marker in ((ident, "identification", "o"), (valid, "validation", "^")):
                p = data.true_positions if data.true_positions is not None else data.positions
                ax.scatter(p[:, i], p[:, j], s=10, marker=marker, alpha=0.7, label=f"{name} ({len(data)})")
            ax.plot(line[:, i], line[:, j], "-o", color="0.25", linewidth=3, markersize=4, label="arm (for scale)")
            ax.set_aspect("equal")
            ax.grid(alpha=0.3)
        top.add_patch(Circle((0, 0), workcell.keepout_radius, fill=False, hatch="//", color="0.5", label="keep-out"))
        top.annotate("to tracker", xy=(1200 * direction[0], 1200 * direction[1]), xytext=(0, 0),
                     arrowprops=dict(arrowstyle="->", color="C3"), color="C3")
        side.add_patch(Rectangle((-workcell.keepout_radius, workcell.floor_z), 2 * workcell.keepout_radius,
                                 workcell.keepout_top - workcell.floor_z, fill=False, hatch="//", color="0.5"))
        side.axhline(workcell.floor_z, color="0.3", linewidth=1)
        side.text(0.02, 0.02, "floor", transform=side.transAxes)
        top.set_title(f"{label} coverage — top view")
        side.set_title(f"{label} coverage — side view")
        top.set(xlabel="x [mm]", ylabel="y [mm]")
        side.set(xlabel="x [mm]", ylabel="z [mm]")
        top.legend(loc="upper left")
    return fig
