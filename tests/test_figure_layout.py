"""Every figure the book makes, drawn on small data in the book's style: no two texts overlap, none leaves the canvas.

Each figure is made as a chapter makes it (the plotting function of :mod:`kincal.plotting`, in the
style :func:`kincal.plotting.book_figures` sets) and finished as the book shows it
(:func:`kincal.plotting.style.finish`, then :func:`kincal.plotting.enlarge_text`).  The window
extent of every visible text (titles, labels, tick labels, legend entries, annotations) is compared
with every other's and with the canvas.
"""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
import pytest
from matplotlib.text import Text

from kincal.plotting import enlarge_text, style

RNG_SEED = 20240601


def overlapping_texts(fig, *, pad: float = 0.5) -> list[str]:
    """Every pair of visible texts of ``fig`` that overlap, and every text that leaves the canvas.

    Draws the figure and compares the window extents of its texts (titles, axis labels, tick
    labels, legend entries, annotations).  Two texts touching by less than ``pad`` pixels do not count.
    Tick labels and texts of 3-D axes are left out (mplot3d places them only while drawing).

    Returns
    -------
    list of str
        One line per problem, empty when the figure is clean.
    """
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    canvas = fig.bbox
    tick_texts, drawn = set(), set()
    for ax in fig.axes:
        for name in ("xaxis", "yaxis", "zaxis"):
            axis = getattr(ax, name, None)
            if axis is None:
                continue
            for tick in list(axis.majorTicks) + list(axis.minorTicks):
                tick_texts.update((id(tick.label1), id(tick.label2)))
            if not axis.get_visible() or ax.name == "3d":
                continue  # a twin's hidden axis; 3-D tick labels are placed by mplot3d while it draws
            for tick in axis._update_ticks():  # the ticks matplotlib draws: those inside the view
                drawn.update((id(tick.label1), id(tick.label2)))
    fig.canvas.draw()  # again: finding the drawn ticks moved their labels back to data positions (3-D axes)
    texts = []
    for text in fig.findobj(Text):
        if not text.get_visible() or not text.get_text().strip() or text.get_alpha() == 0:
            continue
        if type(text).__name__ == "Text3D":
            continue  # placed by mplot3d only while it draws: no extent to compare afterwards
        if id(text) in tick_texts and id(text) not in drawn:
            continue  # a spare tick of the axis, not drawn
        if text.axes is not None and not text.axes.get_visible():
            continue
        box = text.get_window_extent(renderer)
        if box.width <= 0 or box.height <= 0:
            continue
        texts.append((text, box))
    problems = []
    for text, box in texts:
        if box.x0 < canvas.x0 - pad or box.y0 < canvas.y0 - pad or box.x1 > canvas.x1 + pad or box.y1 > canvas.y1 + pad:
            problems.append(f"text {text.get_text()!r} leaves the canvas ({box.x0:.0f}, {box.y0:.0f}, "
                            f"{box.x1:.0f}, {box.y1:.0f} in 0, 0, {canvas.x1:.0f}, {canvas.y1:.0f})")
    for i, (a, box_a) in enumerate(texts):
        for b, box_b in texts[i + 1:]:
            width = min(box_a.x1, box_b.x1) - max(box_a.x0, box_b.x0)
            height = min(box_a.y1, box_b.y1) - max(box_a.y0, box_b.y0)
            if width > pad and height > pad:
                problems.append(f"texts {a.get_text()!r} and {b.get_text()!r} overlap")
    return problems


@pytest.fixture(scope="module")
def campaign():
    from kincal.formats.robots import rs10n
    from kincal.simulation import simulate_campaign

    robot = rs10n()
    ident, valid = simulate_campaign(robot, truth="memoir", n_identification=12, n_validation=10,
                                     noise="gaussian:0.01", rng=RNG_SEED)
    return robot, ident, valid


@pytest.fixture(scope="module")
def filters(campaign):
    from kincal.calibration import calibrate

    robot, ident, _ = campaign
    return {"ekf-memoir": calibrate(robot, ident, "ekf-memoir"), "ekf": calibrate(robot, ident, "ekf")}


def _study_frame(rng):
    rows = []
    for truth in ("memoir", "realistic"):
        for noise in ("gaussian:0.01", "student-t:0.01:3"):
            for label in ("ekf-memoir", "ekf", "lm", "ekf+pf"):
                for n in (8, 16, 32):
                    for _ in range(3):
                        value = float(np.exp(rng.normal(1.0, 0.5)))
                        rows.append({"truth": truth, "noise": noise, "label": label, "status": "ok",
                                     "n_identification": n, "ratio_vs_truth": value, "run_time_s": value / 10,
                                     "val_rms_vs_truth_mm": value / n})
    return pd.DataFrame(rows)


def _figures(campaign, filters):
    """(name, function making the figure) of every figure a chapter shows."""
    from kincal.kalman.examples import constant_velocity, polar_to_cartesian
    from kincal.plotting import (
        arm,
        calibration,
        experiments,
        identifiability,
        kalman,
        particles,
        planning,
        real_arm,
        study,
    )
    from kincal.plotting import campaign as pcampaign
    from kincal.simulation import default_workcell, parse_noise

    robot, ident, valid = campaign
    rng = np.random.default_rng(RNG_SEED)
    names = list(filters["ekf"].names)
    q = np.array([0.2, -0.5, 0.3, 0.4, 0.7, 0.1])
    points = rng.normal(0.0, 600.0, (200, 3))
    scales = np.geomspace(0.01, 2.0, 8)
    ekf_history = rng.normal(0.0, 0.02, (12, 24)).cumsum(axis=0) / 10
    truth = rng.normal(0.0, 0.05, 24)
    delta = {label: np.abs(rng.normal(scale, scale / 3, 12)) for label, scale in
             (("before", 20.0), ("ekf-memoir", 3.0), ("ekf+pf", 2.5))}
    frame = _study_frame(rng)
    weights = rng.random(12)
    weights /= weights.sum()
    estimate = rng.normal(0, 1, 6)
    intervals = {m: (estimate + k, estimate + k - 1.5, estimate + k + 1.5) for k, m in enumerate(("pf", "smc"))}
    grid = np.linspace(-3, 3, 100)
    curve = [{"n_poses": n, "planned_mm": 0.1 / n**0.5, "random_median_mm": 0.2 / n**0.5,
              "random_p10_mm": 0.15 / n**0.5, "random_p90_mm": 0.3 / n**0.5} for n in (8, 12, 16, 24, 32, 48)]
    return {
        "arm": lambda: arm.plot_arm(robot, q, frame_scale=150.0, title="RS10N at q = (11, −29, 17, 23, 40, 6) deg"),
        "workspace": lambda: arm.plot_workspace(points, values=np.linalg.norm(points, axis=1),
                                                value_label="|Δp − J X| at Table 3 [mm]"),
        "linearisation_error": lambda: arm.plot_linearisation_error(
            scales, np.vstack([scales**2, 0.5 * scales**2, 2 * scales**2]),
            labels=["Table 3", "lengths only", "angles only"], noise=0.01),
        "delta_e": lambda: calibration.plot_delta_e({"nominal": 2000 + rng.random(10), "calibrated": 0.02 + rng.random(10) / 100},
                                                    noise_floor_mm=0.01),
        "parameters": lambda: calibration.plot_parameters(
            [{"name": n, "unit": u, "status": "identified", "estimate": e, "std": abs(e) / 10}
             for n, u, e in (("a1", "mm", 0.1), ("d4", "mm", -0.3), ("theta2", "rad", 1e-3), ("alpha3", "rad", -2e-3))]),
        "noise_models": lambda: pcampaign.plot_noise_models(
            {name: parse_noise(name) for name in ("gaussian:0.01", "student-t:0.01:3", "laplace:0.01")},
            np.random.default_rng(0), n=4000),
        "coverage": lambda: pcampaign.plot_coverage(robot, {"large": (ident, valid)}, default_workcell(robot)),
        "figure23": lambda: experiments.plot_deviation_histories(ekf_history, ekf_history[-1] + ekf_history / 5, truth,
                                                                 names, pf_axis="measurements again"),
        "figure24": lambda: experiments.plot_position_errors(delta, floor=0.01, xlabel="measured position (1–12)"),
        "singular_values": lambda: identifiability.plot_singular_values(
            {"plain": np.geomspace(1.0, 1e-17, 24), "SMR on the joint-6 axis": np.geomspace(1.0, 1e-9, 24)}),
        "pose_count_curve": lambda: identifiability.plot_pose_count_curve(
            [{"design": d, "estimator": e, "n_poses": n, "repeat": r, "floor_mm": 0.01,
              "rms_vs_truth_mm": (0.01 if d == "selected" else 0.02) * (1 + r) / n}
             for d in ("selected", "random") for e in ("floor", "lm") for n in (8, 16, 32, 64) for r in range(3)],
            noise_std=0.01),
        "index_spread": lambda: identifiability.plot_index_spread(
            [{"design": "random", **{c: float(v * (i + 1)) for i, c in enumerate(("O1", "O2", "O3", "O4", "O5", "A", "V"))}}
             for v in (1.0, 2.0, 3.0)]
            + [{"design": f"selected by {c}", **{k: 4.0 for k in ("O1", "O2", "O3", "O4", "O5", "A", "V")}}
               for c in ("O1", "O3")]),
        "constant_velocity": lambda: kalman.plot_constant_velocity(constant_velocity(np.random.default_rng(1), n_steps=30)),
        "unscented_transform": lambda: kalman.plot_unscented_transform(polar_to_cartesian(np.random.default_rng(1))),
        "convergence": lambda: kalman.plot_convergence(filters, ["a1", "d4", "alpha3", "theta5"],
                                                       truth=ident.truth["deviations"]),
        "position_errors": lambda: experiments.plot_position_errors(
            {"nominal": 20 + rng.random(10), "ekf-memoir": 3 + rng.random(10), "ekf": 0.01 + rng.random(10) / 100,
             "ukf": 0.01 + rng.random(10) / 100}, floor=0.008, xlabel="validation pose"),
        "std_history": lambda: kalman.plot_std_history({"Q = 0": filters["ekf"], "Q = P0": filters["ekf-memoir"]}, "theta2"),
        "importance_sampling": lambda: particles.plot_importance_sampling(
            rng.normal(0, 1, 50), rng.normal(0, 1, 50), grid,
            {"proposal": np.exp(-grid**2 / 2) / 2.5, "posterior": np.exp(-(grid - 1) ** 2) / 1.8}),
        "resampling": lambda: particles.plot_resampling(weights, np.random.default_rng(2)),
        "degeneracy": lambda: particles.plot_degeneracy(
            {label: {"ess": np.geomspace(1000, 1, 50), "n_distinct": np.geomspace(1000, 2, 50).astype(int)}
             for label in ("resample, U = 0", "resample, U = memoir")}, 1000),
        "tempering": lambda: particles.plot_tempering(np.r_[0.0, np.geomspace(1e-4, 1.0, 12)],
                                                      250 + 50 * rng.random(12), 500),
        "credible_intervals": lambda: particles.plot_credible_intervals(intervals, names[:6], scale=np.ones(6)),
        "plan_curve": lambda: planning.plot_plan_curve(curve, n_planned=16),
        "error_vs_poses": lambda: real_arm.plot_error_vs_poses(
            [{"poses": n, "data": d, "mean_mm": m / n**0.5} for d, m in (("positions only", 3.0), ("full pose", 1.0))
             for n in (10, 20, 40, 80)], reference_mm=0.5),
        "floor_ratios": lambda: study.plot_floor_ratios(frame),
        "run_times": lambda: study.plot_run_times(frame),
        "pose_counts": lambda: study.plot_pose_counts(frame),
    }


FIGURES = ["arm", "workspace", "linearisation_error", "delta_e", "parameters", "noise_models", "coverage", "figure23",
           "figure24", "singular_values", "pose_count_curve", "index_spread", "constant_velocity",
           "unscented_transform", "convergence", "position_errors", "std_history", "importance_sampling",
           "resampling", "degeneracy", "tempering", "credible_intervals", "plan_curve", "error_vs_poses",
           "floor_ratios", "run_times", "pose_counts"]


def _as_shown(fig):
    style.finish(fig)
    enlarge_text(fig)
    return fig


@pytest.mark.parametrize("name", FIGURES)
def test_no_text_of_a_book_figure_overlaps_another_or_leaves_the_canvas(name, campaign, filters):
    style.use()
    figures = _figures(campaign, filters)
    fig = _as_shown(figures[name]())
    try:
        assert overlapping_texts(fig) == []
        # drawn for the column: no text smaller than a caption, the figure no wider than the column
        assert fig.get_size_inches()[0] <= style.COLUMN_IN + 1e-9
    finally:
        plt.close("all")


def test_the_list_covers_every_plotting_function_the_chapters_call(campaign, filters):
    assert sorted(_figures(campaign, filters)) == sorted(FIGURES)


def test_a_figure_with_overlapping_labels_is_caught():
    """The seeded defect: Figure 23 as it was (two long x-labels side by side, y-labels, a legend that sticks out)."""
    style.use()
    fig, axes = plt.subplots(2, 2, figsize=(6.72, 5.0), sharex=True)
    for ax in axes.ravel():
        ax.plot([1, 2, 3], [1, 2, 3], label="alpha0")
        ax.set_ylabel("Δα [rad] " * 3)
        ax.legend(loc="upper left", bbox_to_anchor=(0.8, 1.3))
    for ax in axes[1]:
        ax.set_xlabel("step (EKF measurements, then PF measurements again)")
    problems = overlapping_texts(fig)
    plt.close(fig)
    assert any("overlap" in p and "step (EKF" in p for p in problems)
    assert any("leaves the canvas" in p for p in problems)


def test_log_axes_show_no_crowded_minor_labels():
    """A short log axis (30 to 50 mm) gets plain major labels and no minor ones (was '3×10¹4×10¹')."""
    style.use()
    fig, ax = plt.subplots(figsize=(style.COLUMN_IN, 3.0), layout="constrained")
    ax.semilogy([1, 2, 3], [30.0, 40.0, 50.0])
    style.finish(fig)
    fig.canvas.draw()
    labels = [t.get_text() for t in ax.get_yticklabels() if t.get_text()]
    minor = [t.get_text() for t in ax.yaxis.get_minorticklabels() if t.get_text()]
    problems = overlapping_texts(fig)
    plt.close(fig)
    assert minor == [] and labels and all("×" not in label and "^" not in label for label in labels)
    assert problems == []
