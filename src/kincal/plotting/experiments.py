"""Figures of the memoir's RS10N experiments: Figure 23 (deviation histories) and Figure 24 (Δe)."""

from __future__ import annotations

import numpy as np

from kincal.experiments import MEMOIR_EKF, MEMOIR_EKF_PF

#: Panels of Figure 23: DH letter, title, unit.
PANELS = (("alpha", "Δα", "rad"), ("a", "Δa", "mm"), ("d", "Δd", "mm"), ("theta", "Δθ", "rad"))


def _letter(name: str) -> str:
    return name.rstrip("0123456789")


def plot_deviation_histories(ekf, pf, truth, names, *, pf_axis: str = "measurements", fig=None):
    """Figure 23: the 24 identified deviations over the measurements, EKF then EKF+PF.

    The EKF's estimate after each of the M measurements (solid) is followed,
    on the same axis, by the particle filter's estimate after each step of
    its own run started from the EKF result (dashed) — for ``"pf-memoir"``
    the same M measurements a second time, for ``"smc"`` its tempering steps.
    The true deviations are the dotted lines.  One panel per quantity, one
    colour per joint.

    Parameters
    ----------
    ekf, pf : ndarray, shape (K1, p) and (K2, p)
        Estimate histories [rad, mm] (``CalibrationResult.history["estimate"]``).
    truth : ndarray, shape (p,)
        True deviations [rad, mm].
    names : sequence of str, length p
        Parameter names (``alpha0``, ``a0``, ``d1``, ``theta1``...).
    pf_axis : str
        What the particle filter's steps are ("measurements" or "tempering steps").
    fig : matplotlib.figure.Figure, optional

    Returns
    -------
    matplotlib.figure.Figure
    """
    import matplotlib.pyplot as plt

    ekf, pf, truth = np.asarray(ekf, float), np.asarray(pf, float), np.asarray(truth, float)
    names = list(names)
    if ekf.shape[1] != len(names) or pf.shape[1] != len(names) or truth.shape != (len(names),):
        raise ValueError(f"histories (K, {len(names)}) and truth ({len(names)},) expected, got "
                         f"{ekf.shape}, {pf.shape}, {truth.shape}")
    if fig is None:
        fig = plt.figure(figsize=(9.0, 7.5))
    axes = fig.subplots(2, 2, sharex=True).ravel()
    k1, k2 = ekf.shape[0], pf.shape[0]
    x_ekf = np.arange(1, k1 + 1)
    x_pf = k1 + np.arange(1, k2 + 1)
    for ax, (letter, title, unit) in zip(axes, PANELS):
        columns = [j for j, n in enumerate(names) if _letter(n) == letter]
        for c, j in enumerate(columns):
            colour = f"C{c}"
            ax.plot(x_ekf, ekf[:, j], color=colour, linewidth=1.2, label=names[j])
            ax.plot(np.r_[k1, x_pf], np.r_[ekf[-1, j], pf[:, j]], color=colour, linewidth=1.0, linestyle="--")
            ax.axhline(truth[j], color=colour, linewidth=0.9, linestyle=":")
        ax.axvline(k1 + 0.5, color="0.4", linewidth=0.8)
        ax.set_title(f"{title} [{unit}]")
        ax.set_ylabel(f"{title} [{unit}]")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, ncol=3, loc="best")
    for ax in axes[2:]:
        ax.set_xlabel(f"step (EKF measurements, then PF {pf_axis})")
    # Line styles (solid EKF, dashed PF, dotted truth) are explained in the caption: no suptitle to crowd the panels.
    fig.tight_layout()
    return fig


def plot_position_errors(errors: dict, *, floor: dict | None = None, fig=None):
    """Figure 24: Δe (III.24) at every pose, before and after calibration, both pose sets.

    Parameters
    ----------
    errors : dict
        ``{set: {label: Δe (M,) [mm]}}`` with ``set`` "identification" and/or
        "validation"; labels in plotting order ("before" first).
    floor : dict, optional
        ``{set: rms [mm]}``: the noise floor drawn as a horizontal line.
    fig : matplotlib.figure.Figure, optional

    Returns
    -------
    matplotlib.figure.Figure
    """
    import matplotlib.pyplot as plt

    if fig is None:
        fig = plt.figure(figsize=(9.0, 4.6))
    groups = list(errors)
    axes = np.atleast_1d(fig.subplots(1, len(groups), sharey=True))
    markers = "osD^v<>"
    for ax, group in zip(axes, groups):
        for i, (label, values) in enumerate(errors[group].items()):
            e = np.asarray(values, float)
            rms = float(np.sqrt(np.mean(e**2)))
            colour = "0.45" if label == "before" else f"C{i - 1}"
            ax.plot(np.arange(1, e.size + 1), e, linestyle="none", marker=markers[i % len(markers)], markersize=3.5,
                    color=colour, alpha=0.85, label=f"{label} (RMS {rms:.3g} mm)")
        if floor and group in floor and np.isfinite(floor[group]):
            ax.axhline(floor[group], color="k", linestyle="--", linewidth=1,
                       label=f"noise floor (RMS {floor[group]:.3g} mm)")
        ax.set_yscale("log")
        ax.set_xlabel(f"{group} pose")
        ax.set_title(f"{group} poses")
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=8, loc="best")
    axes[0].set_ylabel("Δe = ‖predicted − measured‖ [mm]")
    fig.tight_layout()
    return fig


def figure23(result, *, fig=None):
    """Figure 23 of an :class:`~kincal.experiments.result.ExperimentResult`: EKF then EKF+PF histories."""
    ekf = result.results[MEMOIR_EKF].history["estimate"]
    pf = result.results[MEMOIR_EKF_PF].history["estimate"]
    axis = "measurements again" if result.config["particle_method"] == "pf-memoir" else "tempering steps"
    return plot_deviation_histories(ekf, pf, result.truth, result.names, pf_axis=axis, fig=fig)


def figure24(result, *, labels=None, reference: str = "measured", fig=None):
    """Figure 24 of an :class:`~kincal.experiments.result.ExperimentResult`: Δe per pose.

    Parameters
    ----------
    result : ExperimentResult
    labels : sequence of str, optional
        Methods to show after "before"; default the memoir's EKF and EKF+PF
        and the best comparison method.
    reference : {"measured", "truth"}
        Δe against the measured (default, what a tracker shows) or noise-free positions.
    """
    if labels is None:
        labels = [MEMOIR_EKF, MEMOIR_EKF_PF]
        best = result.best_method()
        if best not in labels:
            labels.append(best)
    source = result.delta_e if reference == "measured" else result.delta_e_truth
    errors = {g: {k: source[g][k] for k in ["before", *labels]} for g in ("identification", "validation")}
    key = "rms_vs_measured" if reference == "measured" else "rms_vs_truth"
    floor = {g: result.floor[f"{g}_{key}"] for g in ("identification", "validation")}
    return plot_position_errors(errors, floor=floor, fig=fig)
