"""Figures of an arm: its DH frames (the memoir's Figure 21), workspace samples, and the growth of
the linearisation error of the error model (III.5)–(III.7).  Lengths in mm.  Artists carry a
``gid`` for tests and readers: ``"link-i"``, ``"frame-i-x|y|z"``, ``"tool"``, ``"smr"``.
"""

from __future__ import annotations

import numpy as np

from kincal.formats.robots import load_robot
from kincal.model.kinematics import (
    check_deviations,
    check_joints,
    forward_kinematics,
    joint_frames,
    smr_positions,
)
from kincal.plotting.style import axes

__all__ = ["plot_arm", "plot_linearisation_error", "plot_workspace"]

AXIS_COLOURS = ("tab:red", "tab:green", "tab:blue")


def _equal_3d(ax, points: np.ndarray, margin: float = 0.08) -> None:
    lo, hi = points.min(axis=0), points.max(axis=0)
    centre, half = (lo + hi) / 2, max(float((hi - lo).max()) / 2, 1.0) * (1 + margin)
    ax.set_xlim(centre[0] - half, centre[0] + half)
    ax.set_ylim(centre[1] - half, centre[1] + half)
    ax.set_zlim(centre[2] - half, centre[2] + half)
    ax.set_box_aspect((1, 1, 1))


def plot_arm(
    robot,
    q,
    deviations=None,
    *,
    ax=None,
    frames: bool = True,
    frame_scale: float = 120.0,
    labels: bool = True,
    smr: bool = True,
    color: str = "0.25",
    label: str | None = None,
    title: str | None = None,
):
    """Draw the DH skeleton of an arm at one configuration, with its frames.

    Each link runs along its DH segments (modified ``o_{i-1} → o_{i-1} + a_{i-1} x_{i-1} → o_i``,
    standard ``o_{i-1} → o_{i-1} + d_i z_{i-1} → o_i``); frames get x, y, z triads (red, green,
    blue); the SMR is drawn at its offset ``Ae`` (III.23) from the flange.

    Parameters
    ----------
    robot : Robot or str
    q : array_like, shape (n,) or (1, n)
        One configuration [rad, mm].
    deviations : array_like, shape (4 n,), optional
        DH deviations [rad, mm].
    ax : mpl_toolkits.mplot3d.Axes3D, optional
    frames : bool
        Draw the n + 1 DH frames (base frame 0 to frame n).
    frame_scale : float
        Length of the drawn frame axes [mm].
    labels : bool
        Write the frame numbers next to the origins.
    smr : bool
        Draw the flange-to-SMR offset and the SMR.
    color, label, title : str, optional
        Skeleton colour, legend label, axes title.
    """
    robot = load_robot(robot)
    q = check_joints(robot, q)
    if q.shape[0] != 1:
        raise ValueError(f"plot_arm draws one configuration; q has {q.shape[0]}")
    x = check_deviations(robot, deviations)
    if x.ndim != 1:
        raise ValueError(f"plot_arm draws one parameter set; deviations has shape {x.shape}")
    if ax is not None and getattr(ax, "name", "") != "3d":
        raise ValueError("ax must be a 3D axes (projection='3d')")
    fig, ax = axes(ax, 5.6 / 6.4, subplot_kw={"projection": "3d"})
    n = robot.n_joints
    world = joint_frames(robot, q, x)[0]  # (n+1, 4, 4), frames 0..n
    params = (robot.nominal_parameters + x).reshape(4, n)  # rows alpha, a, d, theta
    lengths_a, lengths_d = params[1].copy(), params[2].copy()
    prismatic = np.array([t == "P" for t in robot.joint_types])
    lengths_d[prismatic] += q[0, prismatic]
    points = [world[:, :3, 3]]
    for i in range(1, n + 1):
        before, after = world[i - 1], world[i]
        if robot.convention == "modified":
            corner = before[:3, 3] + lengths_a[i - 1] * before[:3, 0]
        else:
            corner = before[:3, 3] + lengths_d[i - 1] * before[:3, 2]
        path = np.stack([before[:3, 3], corner, after[:3, 3]])
        ax.plot(*path.T, color=color, lw=3, solid_capstyle="round", gid=f"link-{i}",
                label=label if i == 1 else None)
        points.append(path)
    ax.scatter(*world[:, :3, 3].T, color=color, s=18, depthshade=False, gid="origins")
    if frames:
        for k in range(n + 1):
            origin = world[k, :3, 3]
            for j, (name, colour) in enumerate(zip("xyz", AXIS_COLOURS)):
                tip = origin + frame_scale * world[k, :3, j]
                ax.plot(*np.stack([origin, tip]).T, color=colour, lw=1.4, gid=f"frame-{k}-{name}")
            if labels:
                ax.text(*(origin + 0.25 * frame_scale * (world[k, :3, 0] + world[k, :3, 1])), f"{k}", color="0.1", gid=f"frame-{k}-label")
    if smr:
        flange = forward_kinematics(robot, q, x)[0]
        tip = smr_positions(robot, q, x)[0]
        path = np.stack([world[n, :3, 3], flange[:3, 3], tip])
        ax.plot(*path.T, color="tab:orange", lw=1.5, ls="--", gid="tool")
        ax.scatter(*tip, color="tab:orange", s=40, marker="o", depthshade=False, gid="smr")
        points.append(path)
    _equal_3d(ax, np.concatenate(points))
    ax.set(xlabel="x [mm]", ylabel="y [mm]", zlabel="z [mm]")
    if title:
        ax.set_title(title)
    return fig


def plot_workspace(points, *, ax=None, values=None, value_label: str | None = None, s: float = 2.0,
                   title: str | None = None):
    """Scatter a workspace sample: top view (x, y) and radial section (r, z).

    Parameters
    ----------
    points : array_like, shape (M, 3)
        Positions in the robot base frame [mm], e.g. SMR positions.
    ax : sequence of two matplotlib Axes, optional
        Axes for the top view and the section; a new 1x2 figure otherwise.
    values : array_like, shape (M,), optional
        A value per point to colour by (e.g. an error in mm), with a colour bar.
    value_label : str, optional
        Colour-bar label (with its unit).
    s : float
        Marker size.
    """
    points = np.asarray(points, dtype=float)
    if points.ndim != 2 or points.shape[1] != 3:
        raise ValueError(f"points must have shape (M, 3), got {points.shape}")
    if ax is not None and len(list(ax)) != 2:
        raise ValueError("ax must be a pair of axes (top view, radial section)")
    fig, panels = axes(None if ax is None else list(ax), 4.4 / 10, ncols=2, width_ratios=(1.0, 0.62))
    radius = np.hypot(points[:, 0], points[:, 1])
    kw = dict(s=s, linewidths=0, rasterized=True)
    if values is not None:
        values = np.asarray(values, dtype=float)
        if values.shape != (points.shape[0],):
            raise ValueError(f"values must have shape ({points.shape[0]},), got {values.shape}")
        kw.update(c=values, cmap="viridis")
    else:
        kw.update(color="tab:blue", alpha=0.4)
    top = panels[0].scatter(points[:, 0], points[:, 1], gid="workspace-top", **kw)
    panels[1].scatter(radius, points[:, 2], gid="workspace-section", **kw)
    panels[0].plot([0], [0], "k+", ms=10)
    panels[1].axvline(0.0, color="k", lw=0.8)
    panels[0].set(xlabel="x [mm]", ylabel="y [mm]", title="top view", aspect="equal")
    panels[1].set(xlabel=r"$r = \sqrt{x^2 + y^2}$ [mm]", ylabel="z [mm]", title="radial section", aspect="equal")
    if values is not None:
        fig.colorbar(top, ax=panels, label=value_label or "")
    if title:
        fig.suptitle(title)
    return fig


def plot_linearisation_error(scales, errors, *, ax=None, labels=None, reference: float | None = 1.0,
                             reference_label: str = "Table 3", slope: float | None = 2.0,
                             noise: float | None = None):
    """Log-log plot of the neglected higher-order terms against the deviation size.

    Parameters
    ----------
    scales : array_like, shape (S,)
        Deviation scale factors s (the deviations are s times a direction vector).
    errors : array_like, shape (C, S) or (S,)
        Linearisation error per curve and scale [mm], e.g. the largest
        ``|K(X_N + sX) − K(X_N) − J sX|`` over the poses.
    labels : sequence of str, length C, optional
        Legend labels of the curves.
    reference : float, optional
        Scale to mark with a vertical line (1 = the deviations of the memoir's Table 3).
    reference_label : str
        Label of that line.
    slope : float, optional
        Draw a guide line of this log-log slope through the first curve (2 for
        a second-order remainder).
    noise : float, optional
        Measurement noise standard deviation to mark with a horizontal line [mm].
    """
    scales = np.asarray(scales, dtype=float)
    errors = np.atleast_2d(np.asarray(errors, dtype=float))
    if errors.shape[-1] != scales.shape[0]:
        raise ValueError(f"errors must have shape (C, {scales.shape[0]}), got {errors.shape}")
    if np.any(scales <= 0):
        raise ValueError("scales must be positive (log axis)")
    fig, ax = axes(ax, 4.4 / 6.4)
    labels = list(labels) if labels is not None else [None] * errors.shape[0]
    if len(labels) != errors.shape[0]:
        raise ValueError(f"labels must have {errors.shape[0]} entries, got {len(labels)}")
    for k, (curve, lab) in enumerate(zip(errors, labels)):
        ax.loglog(scales, curve, marker="o", ms=3, lw=1.5, label=lab, gid=f"curve-{k}")
    if slope is not None:
        mid = len(scales) // 2
        anchor = errors[0, mid]
        guide = anchor * (scales / scales[mid]) ** slope
        ax.loglog(scales, guide, color="0.5", ls=":", lw=1, label=f"slope {slope:g}", gid="slope")
    if reference is not None:
        ax.axvline(reference, color="k", lw=0.8, ls="--", gid="reference")
        ax.text(reference, 0.02, f" {reference_label}", transform=ax.get_xaxis_transform())
    if noise is not None:
        ax.axhline(noise, color="tab:red", lw=0.8, ls="--", label=f"noise σ = {noise:g} mm", gid="noise")
    ax.set(xlabel="deviation scale s", ylabel=r"$\max_k \|\Delta p_k - J_k\, s X\|$ [mm]")
    ax.grid(True, which="both", alpha=0.3)
    if any(lab is not None for lab in labels) or slope is not None or noise is not None:
        ax.legend()
    return fig
