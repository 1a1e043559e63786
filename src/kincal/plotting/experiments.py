"""Figures of the memoir's RS10N experiments: Figure 23 (deviation histories) and Figure 24 (Δe), as the memoir has them."""

from __future__ import annotations

import numpy as np
from matplotlib.lines import Line2D

from kincal.experiments import MEMOIR_EKF, MEMOIR_EKF_PF
from kincal.plotting.style import figure

#: Panels of Figure 23: DH letter, title, unit.
PANELS = (("alpha", "Δα", "rad"), ("a", "Δa", "mm"), ("d", "Δd", "mm"), ("theta", "Δθ", "rad"))


def plot_deviation_histories(ekf, pf, truth, names, *, pf_axis: str = "measurements", fig=None):
    """Figure 23: the identified deviations over the measurements, EKF then EKF+PF.

    Panels Δα, Δa, Δd, Δθ (Table 3's columns), one colour per joint: the EKF's estimate after
    each measurement (solid), then the particle filter's steps (dashed; ``pf-memoir``: the
    measurements again, ``smc``: its tempering steps), the truth dotted.

    Parameters
    ----------
    ekf, pf : ndarray, shape (K1, p) and (K2, p)
        Estimate histories [rad, mm] (``CalibrationResult.history["estimate"]``).
    truth : ndarray, shape (p,)
        True deviations [rad, mm].
    names : sequence of str, length p
        Parameter names (``alpha0``, ``a0``, ``d1``, ``theta1``...).
    pf_axis : str
        What the particle filter's steps are ("measurements again" or "tempering steps").
    """
    ekf, pf, truth = np.asarray(ekf, float), np.asarray(pf, float), np.asarray(truth, float)
    names = list(names)
    if ekf.shape[1] != len(names) or pf.shape[1] != len(names) or truth.shape != (len(names),):
        raise ValueError(f"histories (K, {len(names)}) and truth ({len(names)},) expected, got "
                         f"{ekf.shape}, {pf.shape}, {truth.shape}")
    if fig is None:
        fig, _ = figure(0.95, nrows=0)
    axes = fig.subplots(2, 2, sharex=True).ravel()
    k1, k2 = ekf.shape[0], pf.shape[0]
    x_ekf = np.arange(1, k1 + 1)
    x_pf = k1 + np.arange(1, k2 + 1)
    n_joints = 0
    for ax, (letter, title, unit) in zip(axes, PANELS):
        columns = [j for j, n in enumerate(names) if n.rstrip("0123456789") == letter]
        n_joints = max(n_joints, len(columns))
        for c, j in enumerate(columns):
            colour = f"C{c}"
            ax.plot(x_ekf, ekf[:, j], color=colour, linewidth=1.2)
            ax.plot(np.r_[k1, x_pf], np.r_[ekf[-1, j], pf[:, j]], color=colour, linewidth=1.0, linestyle="--")
            ax.axhline(truth[j], color=colour, linewidth=0.9, linestyle=":")
        ax.axvline(k1 + 0.5, color="0.4", linewidth=0.8)
        ax.set_title(f"{title} [{unit}]")
    fig.supxlabel(f"step: EKF measurements 1–{k1}, then PF {pf_axis}")
    handles = [Line2D([], [], color=f"C{c}", linewidth=2.0, label=f"joint {c + 1}") for c in range(n_joints)]
    handles += [Line2D([], [], color="0.2", linestyle=style, label=label)
                for style, label in (("-", "EKF"), ("--", "PF"), (":", "truth"))]
    fig.legend(handles=handles, loc="outside upper center", ncol=5, frameon=False)
    return fig


def plot_position_errors(errors: dict, *, floor: float | None = None, xlabel: str = "measured position", fig=None):
    """Δe (III.24) at every pose, before and after each calibration (Figure 24; chapter 2's validation errors).

    Parameters
    ----------
    errors : dict
        ``{label: Δe (M,) [mm]}`` in plotting order ("before" or "nominal" first, drawn grey).
    floor : float, optional
        The noise floor's RMS [mm], drawn as a dashed horizontal line.
    xlabel : str
        What the positions are.
    """
    if fig is None:
        fig, ax = figure(0.62)
    else:
        ax = fig.subplots()
    markers = "osD^v<>"
    for i, (label, values) in enumerate(errors.items()):
        e = np.asarray(values, float)
        rms = float(np.sqrt(np.mean(e**2)))
        colour = "0.45" if label in ("before", "nominal") else f"C{i - 1}"
        ax.plot(np.arange(1, e.size + 1), e, linestyle="-", linewidth=0.6, marker=markers[i % len(markers)],
                markersize=3.0, color=colour, alpha=0.85, label=f"{label} (RMS {rms:.3g} mm)")
    if floor is not None and np.isfinite(floor):
        ax.axhline(floor, color="k", linestyle="--", linewidth=1, label=f"noise floor (RMS {floor:.3g} mm)")
    ax.set(yscale="log", xlabel=xlabel, ylabel="Δe [mm] (log scale)")
    ax.grid(alpha=0.3, which="both")
    fig.legend(loc="outside lower center", ncol=2, frameon=False)
    return fig


def figure23(result, *, fig=None):
    """Figure 23 of an :class:`~kincal.experiments.result.ExperimentResult`: EKF then EKF+PF histories."""
    ekf = result.results[MEMOIR_EKF].history["estimate"]
    pf = result.results[MEMOIR_EKF_PF].history["estimate"]
    axis = "measurements again" if result.config["particle_method"] == "pf-memoir" else "tempering steps"
    return plot_deviation_histories(ekf, pf, result.truth, result.names, pf_axis=axis, fig=fig)


def figure24(result, *, labels=None, reference: str = "measured", fig=None):
    """Figure 24 of an :class:`~kincal.experiments.result.ExperimentResult`: Δe at the identification
    poses before calibration, after the EKF and after EKF+PF, as in the memoir.

    Parameters
    ----------
    result : ExperimentResult
    labels : sequence of str, optional
        Methods to show after "before"; default the memoir's EKF and EKF+PF.
    reference : {"measured", "truth"}
        Δe against the measured (default, what a tracker shows) or noise-free positions.
    """
    labels = [MEMOIR_EKF, MEMOIR_EKF_PF] if labels is None else list(labels)
    source = result.delta_e if reference == "measured" else result.delta_e_truth
    errors = {k: source["identification"][k] for k in ["before", *labels]}
    key = "rms_vs_measured" if reference == "measured" else "rms_vs_truth"
    return plot_position_errors(errors, floor=result.floor[f"identification_{key}"],
                                xlabel=f"measured position (1–{len(errors['before'])})", fig=fig)
