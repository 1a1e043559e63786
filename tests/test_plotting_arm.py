"""Figures of the arm, the workspace and the linearisation error."""

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from kincal.model.kinematics import joint_frames, smr_positions  # noqa: E402
from kincal.plotting.arm import plot_arm, plot_linearisation_error, plot_workspace  # noqa: E402
from kincal.formats.robots import rs10n  # noqa: E402


@pytest.fixture(autouse=True)
def _close_figures():
    yield
    plt.close("all")


def _gids(ax, prefix):
    return [a.get_gid() for a in list(ax.lines) + list(ax.collections) + list(ax.texts)
            if (a.get_gid() or "").startswith(prefix)]


def test_plot_arm_draws_every_link_and_frame():
    robot = rs10n()
    fig = plot_arm(robot, np.array([0.2, -0.5, 0.3, 0.4, 0.7, 0.1]))
    ax = fig.axes[0]
    assert isinstance(fig, matplotlib.figure.Figure)
    assert len(_gids(ax, "link-")) == robot.n_joints
    assert len([g for g in _gids(ax, "frame-") if not g.endswith("label")]) == 3 * (robot.n_joints + 1)
    assert len(_gids(ax, "frame-")) == 4 * (robot.n_joints + 1)
    assert _gids(ax, "smr") == ["smr"]
    assert "[mm]" in ax.get_xlabel()


def test_plot_arm_links_end_at_the_frame_origins_and_the_smr():
    robot = rs10n()
    q = np.array([0.3, -0.2, 0.5, -0.4, 0.6, 1.0])
    fig = plot_arm(robot, q, frames=False)
    ax = fig.axes[0]
    links = {line.get_gid(): np.array(line.get_data_3d()).T for line in ax.lines}
    origins = joint_frames(robot, q)[0, :, :3, 3]
    for i in range(1, 7):
        np.testing.assert_allclose(links[f"link-{i}"][0], origins[i - 1], atol=1e-9)
        np.testing.assert_allclose(links[f"link-{i}"][-1], origins[i], atol=1e-9)
    np.testing.assert_allclose(links["tool"][-1], smr_positions(robot, q)[0], atol=1e-9)
    assert _gids(ax, "frame-") == []


def test_plot_arm_uses_given_axes_and_rejects_bad_input():
    fig = plt.figure()
    ax = fig.add_subplot(projection="3d")
    assert plot_arm("rs10n", np.zeros(6), ax=ax) is fig
    with pytest.raises(ValueError, match="one configuration"):
        plot_arm("rs10n", np.zeros((2, 6)))
    with pytest.raises(ValueError, match="3D"):
        plot_arm("rs10n", np.zeros(6), ax=plt.figure().add_subplot())


def test_plot_workspace_scatters_every_point_in_two_views():
    rng = np.random.default_rng(5)
    points = rng.normal(0, 500, (300, 3))
    fig = plot_workspace(points)
    top, section = fig.axes[:2]
    assert top.collections[0].get_offsets().shape == (300, 2)
    np.testing.assert_allclose(section.collections[0].get_offsets()[:, 0], np.hypot(points[:, 0], points[:, 1]))
    fig = plot_workspace(points, values=np.linalg.norm(points, axis=1), value_label="|p| [mm]")
    assert len(fig.axes) == 3  # two views and a colour bar
    with pytest.raises(ValueError, match=r"\(M, 3\)"):
        plot_workspace(points[:, :2])


def test_plot_linearisation_error_draws_one_curve_per_row():
    scales = np.geomspace(1e-3, 2, 9)
    errors = np.stack([scales**2, 0.5 * scales**2])
    fig = plot_linearisation_error(scales, errors, labels=["all", "angles"], noise=0.01)
    ax = fig.axes[0]
    assert len(_gids(ax, "curve-")) == 2
    assert ax.get_xscale() == "log" and ax.get_yscale() == "log"
    assert _gids(ax, "noise") == ["noise"]
    with pytest.raises(ValueError, match="positive"):
        plot_linearisation_error(np.r_[0.0, scales[1:]], errors)
    with pytest.raises(ValueError, match="labels"):
        plot_linearisation_error(scales, errors, labels=["one"])


def test_no_plot_function_calls_show(monkeypatch):
    def fail(*args, **kwargs):
        raise AssertionError("plt.show() called")

    monkeypatch.setattr(plt, "show", fail)
    plot_arm(rs10n(), np.zeros(6))
    plot_workspace(np.zeros((3, 3)))
    plot_linearisation_error([0.1, 1.0], [0.01, 1.0])
