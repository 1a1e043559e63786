"""Campaign figures (kincal.plotting.campaign): they draw what they are given."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from kincal.plotting.campaign import plot_coverage, plot_noise_models  # noqa: E402
from kincal.formats.robots import rs10n  # noqa: E402
from kincal.simulation import default_workcell, parse_noise, simulate_campaign  # noqa: E402


def test_noise_figure_has_one_histogram_per_model():
    models = {s: parse_noise(s) for s in ("gaussian:0.01", "student-t:0.01:1.5")}
    fig = plot_noise_models(models, np.random.default_rng(0), n=2000)
    ax = fig.axes[0]
    assert len(ax.patches) == 2 and ax.get_yscale() == "log"
    assert "std ∞" in ax.get_legend().get_texts()[1].get_text()
    plt.close(fig)


def test_coverage_figure_shows_every_pose():
    robot = rs10n()
    ident, valid = simulate_campaign(robot, n_identification=9, n_validation=7, rng=1)
    fig = plot_coverage(robot, {"large": (ident, valid)}, default_workcell(robot))
    top = fig.axes[0]
    offsets = [c.get_offsets() for c in top.collections if len(c.get_offsets())]
    assert sorted(len(o) for o in offsets) == [7, 9]
    assert np.allclose(sorted(map(tuple, offsets[0])), sorted(map(tuple, ident.true_positions[:, :2])))
    plt.close(fig)
