import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from kincal.plotting.calibration import plot_delta_e, plot_parameters  # noqa: E402


def test_plot_delta_e_draws_before_after_and_floor():
    rng = np.random.default_rng(0)
    fig = plot_delta_e({"nominal": 2000 + rng.random(10), "registered": 3 + rng.random(10),
                        "calibrated": 0.02 * rng.random(10)}, noise_floor_mm=0.019, title="validation")
    ax = fig.axes[0]
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert labels[0].startswith("nominal, registered base frame") and labels[1].startswith("calibrated")
    assert labels[2].startswith("noise floor") and ax.get_yscale() == "log"
    assert ax.get_ylabel() == "Δe [mm]"
    plt.close(fig)


def test_plot_parameters_splits_units_and_skips_fixed():
    rows = [
        {"name": "a1", "unit": "mm", "status": "identified", "estimate": 0.1, "std": 0.01},
        {"name": "theta2", "unit": "rad", "status": "identified", "estimate": 1e-3, "std": 1e-5},
        {"name": "d3", "unit": "mm", "status": "merged", "estimate": 0.0, "std": None},
    ]
    fig = plot_parameters(rows)
    left, right = fig.axes
    assert [t.get_text() for t in left.get_yticklabels()] == ["a1"]
    assert [t.get_text() for t in right.get_yticklabels()] == ["theta2"]
    assert "deg" in right.get_xlabel() and "mm" in left.get_xlabel()
    # angles are drawn in degrees
    x = right.lines[0].get_xdata()
    np.testing.assert_allclose(x, np.degrees(1e-3))
    plt.close(fig)
