"""Figures of a calibration report: Δe per pose before/after, parameter estimates with error bars."""

from __future__ import annotations

import numpy as np

from kincal.plotting.style import axes
from kincal.units import ANGLE_TO_RAD

#: Labels of the models compared in the Δe figure.
MODEL_LABELS = {
    "nominal": "nominal, as given",
    "registered": "nominal, registered base frame",
    "calibrated": "calibrated",
}


def plot_delta_e(delta_e: dict, *, noise_floor_mm: float | None = None, title: str = "", ax=None):
    """Position error Δe (III.24) per pose, before and after calibration, log scale.

    Parameters
    ----------
    delta_e : dict of str to array_like, shape (M,)
        ``{model: Δe}`` [mm] for the models of :data:`MODEL_LABELS`; "before" is
        the registered nominal arm when present, else the nominal arm.
    noise_floor_mm : float, optional
        Drawn as a horizontal line (validation RMS an efficient estimator reaches).
    title : str
    """
    fig, ax = axes(ax, 3.2 / 7.0)
    before = "registered" if "registered" in delta_e else "nominal"
    for key, marker in ((before, "o"), ("calibrated", "s")):
        if key not in delta_e:
            continue
        values = np.asarray(delta_e[key], dtype=float)
        rms = float(np.sqrt(np.mean(values**2)))
        ax.semilogy(np.arange(1, values.size + 1), values, marker, ms=3.5, ls="-", lw=0.6,
                    label=f"{MODEL_LABELS[key]} (RMS {rms:.3g} mm)")
    if noise_floor_mm is not None:
        ax.axhline(noise_floor_mm, color="0.4", ls="--", lw=1.0, label=f"noise floor (RMS {noise_floor_mm:.3g} mm)")
    ax.set(xlabel="pose", ylabel="Δe [mm]")
    if title:
        ax.set_title(title)
    ax.legend(loc="best")
    ax.grid(True, which="both", alpha=0.3)
    return fig


def plot_parameters(rows, *, n_sigma: float = 2.0, fig=None):
    """Identified deviations with ± n_sigma error bars: lengths [mm] and angles [deg] side by side.

    Parameters
    ----------
    rows : sequence of dict
        :meth:`kincal.arm.workflow.ArmCalibration.parameter_rows`
        (``name``, ``unit`` "mm"/"rad", ``status``, ``estimate``, ``std``);
        only identified rows are drawn.
    n_sigma : float
        Half-width of the error bars in standard deviations.
    """
    shown = [r for r in rows if r["status"] == "identified"]
    lengths = [r for r in shown if r["unit"] == "mm"]
    angles = [r for r in shown if r["unit"] == "rad"]
    height = 0.9 + 0.22 * max(len(lengths), len(angles), 1)
    fig, panels = axes(None, height / 8.0, fig=fig, ncols=2)
    to_deg = 1.0 / ANGLE_TO_RAD["deg"]
    for ax, group, factor, unit in ((panels[0], lengths, 1.0, "mm"), (panels[1], angles, to_deg, "deg")):
        if not group:
            ax.set_axis_off()
            continue
        y = np.arange(len(group))[::-1]
        value = np.array([r["estimate"] for r in group]) * factor
        err = np.array([np.nan if r["std"] is None else r["std"] for r in group]) * factor * n_sigma
        ax.errorbar(value, y, xerr=np.nan_to_num(err), fmt="o", ms=3.5, capsize=2.5, lw=1.0)
        ax.axvline(0.0, color="0.5", lw=0.8)
        ax.set_yticks(y, [r["name"] for r in group])
        ax.set_xlabel(f"deviation [{unit}] (± {n_sigma:g} σ)")
        ax.grid(True, axis="x", alpha=0.3)
    fig.suptitle("Identified parameters (deviations from the start model)")
    return fig
