"""The built-in UR10 against the real UR10 data (Landgraf et al., 2021; data/real/ur10-landgraf2021):
the nominal model, and the issue's 'Must show' on series C (positions only and full pose)."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pytest

from kincal.arm.workflow import calibrate_arm
from kincal.formats.dataset import read_dataset
from kincal.model.kinematics import forward_kinematics
from kincal.model.orientation import angle_between, rpy_to_matrix
from kincal.formats.robots import builtin_robot_names, load_robot

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "data" / "real" / "ur10-landgraf2021"

#: The dataset README's plain geometric figure on series C (200 random identification poses,
#: the other 2,573 validated): mean / RMS / max position error [mm].
README_FIGURE_MM = (0.45, 0.50, 1.7)


def series(name: str):
    files = {"A": "measurements_grid.csv", "C": "measurements_random_poses.csv", "D": "measurements_iso_cubes.csv"}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return read_dataset(DATA / "converted" / files[name], "ur10")


@pytest.fixture(scope="module")
def split_c():
    data = series("C")
    order = np.random.default_rng(0).permutation(data.n_poses)
    return data.subset(np.sort(order[:200])), data.subset(np.sort(order[200:]))


def test_ur10_is_built_in_with_its_source():
    assert "ur10" in builtin_robot_names()
    robot = load_robot("ur10")
    assert robot.convention == "standard" and robot.n_joints == 6
    assert "DH parameters for calculations of kinematics and dynamics" in robot.source
    np.testing.assert_allclose(robot.dh[:, 1], [0, -612.0, -572.3, 0, 0, 0])
    np.testing.assert_allclose(robot.dh[:, 2], [127.3, 0, 0, 163.941, 115.7, 92.2])


def test_nominal_model_reproduces_the_commanded_goal_poses():
    """Independent check: the controller's Goal poses (ROS base_link = DH base turned 180° about z,
    planning TCP 109 mm along the flange z axis, Trafo_TM_F_init.txt) equal the nominal FK."""
    lines = (DATA / "source" / "Series_C" / "measurements_random_poses.csv").read_text().strip().splitlines()
    values = np.array([[float(c.replace(",", ".")) for c in line.split(";")] for line in lines[1:]])
    q, goal_xyz, goal_rpy = values[:, 7:13], values[:, 1:4] * 1000.0, values[:, 4:7]
    T = forward_kinematics(load_robot("ur10"), q)
    base_link = np.diag([-1.0, -1.0, 1.0])
    tcp = (T[:, :3, 3] + 109.0 * T[:, :3, 2]) @ base_link.T
    distance = np.linalg.norm(tcp - goal_xyz, axis=1)
    assert distance.mean() < 0.1 and distance.max() < 0.5  # mm (the Goal columns are rounded)
    # Orientation: the goal frame is the flange frame turned by one constant rotation.
    relative = np.swapaxes(base_link @ T[:, :3, :3], 1, 2) @ rpy_to_matrix(goal_rpy)
    assert np.degrees(angle_between(relative, relative[:1])).max() < 0.1


def test_series_c_positions_only_matches_the_plain_geometric_figure_and_full_pose_improves(split_c):
    ident, valid = split_c
    position_only = calibrate_arm("ur10", ident, validation=valid, method="lm", identify="base,tool,dh",
                                  orientation="off")
    full_pose = calibrate_arm("ur10", ident, validation=valid, method="lm", identify="base,tool,dh",
                              orientation="on")
    po = position_only.errors["validation"]["calibrated"]["measured"]
    fp = full_pose.errors["validation"]["calibrated"]["measured"]
    assert valid.n_poses == 2573
    # Within 5 % of the README's 0.45 mm, or better.
    assert po["mean"] <= 1.05 * README_FIGURE_MM[0]
    assert po["rms"] <= 1.05 * README_FIGURE_MM[1]
    # Full pose: no worse in position, better in orientation (validation poses).
    assert fp["mean"] <= po["mean"] and fp["rms"] <= po["rms"]
    po_o = position_only.orientation_errors["validation"]["calibrated"]
    fp_o = full_pose.orientation_errors["validation"]["calibrated"]
    assert fp_o["mean"] < po_o["mean"] and fp_o["rms"] < po_o["rms"]
    # Both improve on the registered nominal arm.
    registered = position_only.errors["validation"]["registered"]["measured"]
    assert po["rms"] < registered["rms"]
    # The probe point sits ~93.2 mm along the flange z axis, on joint 6's axis.
    np.testing.assert_allclose(position_only.smr["calibrated_mm"][2], 93.2, atol=0.5)


def test_identifiability_finds_the_link_6_degeneracy_and_what_orientations_add(split_c):
    ident, _ = split_c
    arm = calibrate_arm("ur10", ident, method="lm", identify="base,tool,dh", orientation="on")
    positions_only = set(arm.full_pose["positions_only_selection"])
    # Probe on the joint-6 axis: its rotation (theta6) moves no measured point; d6 merges with the probe z.
    assert "theta6" not in positions_only and "d6" not in positions_only
    gained = set(arm.full_pose["identifiable_only_with_orientations"])
    assert "theta6" in gained and gained.isdisjoint(positions_only)
    assert "d6" in arm.selection.fixed_names  # orientations do not see a translation along the axis
