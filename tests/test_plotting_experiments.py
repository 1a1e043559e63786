"""Figure 23's axis says what the particle filter's steps are (``pf_axis``)."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from kincal.plotting.experiments import plot_deviation_histories  # noqa: E402


def test_the_step_axis_names_the_particle_filters_steps():
    names = ["alpha0", "a0", "d1", "theta1"]
    fig = plot_deviation_histories(np.zeros((5, 4)), np.zeros((3, 4)), np.zeros(4), names, pf_axis="tempering steps")
    try:
        assert fig.get_supxlabel() == "step: EKF measurements 1–5, then PF tempering steps"  # one label, shared
        assert [ax.get_xlabel() for ax in fig.axes] == [""] * 4
    finally:
        plt.close(fig)
