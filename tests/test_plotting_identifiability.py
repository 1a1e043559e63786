"""Identifiability figures (kincal.plotting.identifiability): they draw what they are given."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from kincal.plotting.identifiability import (  # noqa: E402
    plot_index_spread,
    plot_pose_count_curve,
    plot_singular_values,
)


def test_singular_value_figure_has_one_line_per_model_and_the_tolerance():
    fig = plot_singular_values({"a": [3.0, 1.0, 1e-17], "b": [2.0, 1.0, 0.5]}, rtol=1e-9)
    ax = fig.axes[0]
    assert len(ax.lines) == 3 and ax.get_yscale() == "log"
    np.testing.assert_allclose(ax.lines[1].get_ydata(), [1.0, 0.5, 0.25])
    plt.close(fig)


def test_pose_count_figure_plots_medians_in_micrometres():
    rows = [{"design": d, "estimator": e, "n_poses": n, "repeat": r, "floor_mm": 0.01,
             "rms_vs_truth_mm": (0.01 if d == "selected" else 0.02) * (1 + r) / n}
            for d in ("selected", "random") for e in ("floor", "lm") for n in (8, 16) for r in range(3)]
    fig = plot_pose_count_curve(rows, noise_std=0.01)
    ax = fig.axes[0]
    first = ax.lines[0]
    np.testing.assert_allclose(first.get_xdata(), [8, 16])
    np.testing.assert_allclose(first.get_ydata(), [1000 * 0.02 / 8, 1000 * 0.02 / 16])  # median of (1, 2, 3)
    plt.close(fig)


def test_index_spread_normalises_by_the_random_median():
    rows = [{"design": "random", "O1": v, "O2": 2 * v} for v in (1.0, 2.0, 3.0)]
    rows.append({"design": "selected by O1", "O1": 4.0, "O2": 4.0})
    fig = plot_index_spread(rows, criteria=("O1", "O2"))
    offsets = fig.axes[0].collections[0].get_offsets()
    np.testing.assert_allclose(offsets[:, 1], [2.0, 1.0])
    plt.close(fig)
