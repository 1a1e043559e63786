"""Parallel consecutive axes in any convention (issue 26): a standard-DH arm with parallel axes is
calibrated in modified DH with Hayati's beta at those joints (kincal.model.conventions.hayati_description)."""

from __future__ import annotations

import numpy as np
import pytest

from kincal.arm.workflow import calibrate_arm
from kincal.model.conventions import (
    PARALLEL_AXES_RAD,
    hayati_description,
    parallel_joints,
    to_modified,
)
from kincal.model.kinematics import smr_positions
from kincal.model.robot import Robot
from kincal.formats.robots import load_robot
from kincal.formats.robot_file import read_robot_file
from kincal.simulation import simulate_campaign

#: The UR10 (CB3) written by hand in modified DH (Craig), rows (alpha_{i-1}, a_{i-1}, d_i, theta_i) from
#: Universal Robots' standard table, with Hayati's beta at joints 3 and 4 (axes 2, 3, 4 parallel).
UR10_MODIFIED_HAYATI = """\
schema = "kincal-robot/2"
name = "UR10, modified DH with Hayati at joints 3 and 4 (by hand)"
convention = "modified"
length_unit = "mm"
angle_unit = "deg"
joints = [
  {type = "R", alpha = 0.0, a = 0.0, d = 127.3, theta = 0.0, limits = [-360.0, 360.0]},
  {type = "R", alpha = 90.0, a = 0.0, d = 0.0, theta = 0.0, limits = [-360.0, 360.0]},
  {type = "R", alpha = 0.0, a = -612.0, d = 0.0, theta = 0.0, limits = [-360.0, 360.0], hayati = true},
  {type = "R", alpha = 0.0, a = -572.3, d = 163.941, theta = 0.0, limits = [-360.0, 360.0], hayati = true},
  {type = "R", alpha = 90.0, a = 0.0, d = 115.7, theta = 0.0, limits = [-360.0, 360.0]},
  {type = "R", alpha = -90.0, a = 0.0, d = 92.2, theta = 0.0, limits = [-360.0, 360.0]},
]

[smr]
position = [0.0, 0.0, 93.2]
"""


def _random_frame(rng, scale_mm):
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    T = np.eye(4)
    T[:3, :3] = q * np.sign(np.linalg.det(q))
    T[:3, 3] = rng.normal(scale=scale_mm, size=3)
    return T


def _random_standard_arm(rng):
    """Six revolute joints, standard DH, axes 2-3 parallel and 3-4 anti-parallel, every end term non-zero."""
    dh = np.column_stack([rng.uniform(-np.pi, np.pi, 6), rng.uniform(-500, 500, 6),
                          rng.uniform(-300, 300, 6), rng.uniform(-np.pi, np.pi, 6)])
    dh[1, 0], dh[2, 0] = 0.0, np.pi  # alpha2 = 0: z2 parallel to z1; alpha3 = pi: z3 anti-parallel to z2
    dh[[0, 3, 4, 5], 0] = [1.1, 0.7, -0.9, 0.4]  # far from parallel elsewhere
    return Robot(name="random", convention="standard", dh=dh, joint_types="RRRRRR",
                 joint_limits=np.tile([-np.pi, np.pi], (6, 1)), base=_random_frame(rng, 1000.0),
                 flange=_random_frame(rng, 50.0), smr=rng.normal(scale=80.0, size=3))


@pytest.mark.parametrize("name", ["ur10", "ur5", "rs10n", "random"])
def test_the_hayati_description_keeps_every_smr_position(name):
    rng = np.random.default_rng(26)
    robot = _random_standard_arm(rng) if name == "random" else load_robot(name)
    described = hayati_description(robot)
    assert described.convention == "modified"
    assert described.hayati == {"ur10": (3, 4), "ur5": (3, 4), "rs10n": (3,), "random": (3, 4)}[name]
    q = rng.uniform(-np.pi, np.pi, size=(500, robot.n_joints))
    difference = np.linalg.norm(smr_positions(described, q) - smr_positions(robot, q), axis=1)
    assert difference.max() < 1e-9  # mm
    # beta_{i-1} takes the place of d_i in the parameter vector at every Hayati joint
    n = robot.n_joints
    assert [described.parameter_names[2 * n + i - 1] for i in described.hayati] == [f"beta{i - 1}"
                                                                                   for i in described.hayati]


def test_parallel_joints_threshold_and_existing_hayati_joints():
    robot = load_robot("ur10")
    assert parallel_joints(robot) == (3, 4)
    modified = to_modified(robot)
    for twist, expected in ((0.5 * PARALLEL_AXES_RAD, (3, 4)), (2 * PARALLEL_AXES_RAD, (4,)),
                            (np.pi - 0.5 * PARALLEL_AXES_RAD, (3, 4))):
        dh = modified.dh.copy()
        dh[2, 0] = twist  # alpha2, between axes 2 and 3
        assert parallel_joints(modified.replace(dh=dh)) == expected
    # a Hayati joint's tilt counts: beta far from 0 is no longer parallel, and the joint stays Hayati
    tilted = hayati_description(robot).replace(beta=[0, 0, 0.3, 0, 0, 0])
    assert parallel_joints(tilted) == (4,)
    assert hayati_description(tilted).hayati == (3, 4)


@pytest.fixture(scope="module")
def split_c():
    from test_ur10 import series

    data = series("C")
    order = np.random.default_rng(0).permutation(data.n_poses)
    return data.subset(np.sort(order[:200])), data.subset(np.sort(order[200:]))


def _assert_same_calibration(through_workflow, direct, valid, tol_mm):
    for label in ("identification", "validation"):
        a = through_workflow.errors[label]["calibrated"]["measured"]
        b = direct.errors[label]["calibrated"]["measured"]
        for key in ("mean", "rms", "max"):
            assert a[key] == pytest.approx(b[key], abs=tol_mm), (label, key)
    assert through_workflow.selection.selected_names == direct.selection.selected_names
    moved = smr_positions(through_workflow.calibrated, valid.joints) - smr_positions(direct.calibrated, valid.joints)
    assert np.abs(moved).max() < tol_mm


def test_builtin_ur10_equals_its_modified_dh_hayati_description_on_series_c(split_c, tmp_path):
    ident, valid = split_c
    path = tmp_path / "ur10-hayati.toml"
    path.write_text(UR10_MODIFIED_HAYATI)
    by_hand = read_robot_file(path)
    q = np.random.default_rng(1).uniform(-np.pi, np.pi, size=(200, 6))
    assert np.abs(smr_positions(by_hand, q) - smr_positions(load_robot("ur10"), q)).max() < 1e-9
    through_workflow = calibrate_arm("ur10", ident, validation=valid, method="lm", identify="base,tool,dh",
                                     orientation="off")
    direct = calibrate_arm(by_hand, ident, validation=valid, method="lm", identify="base,tool,dh", orientation="off")
    assert direct.description is None  # a modified-DH arm is calibrated as described
    assert through_workflow.description["hayati_joints"] == [3, 4]
    assert (through_workflow.calibrated.convention, through_workflow.calibrated.hayati) == ("modified", (3, 4))
    assert {"beta2", "beta3"} <= set(through_workflow.selection.selected_names)
    # the two solve the same problem from tables equal to rounding: the same arm to well below the tracker's σ
    _assert_same_calibration(through_workflow, direct, valid, tol_mm=1e-6)
    summary = through_workflow.summary()
    assert summary["convention"] == "modified" and summary["description"]["given_convention"] == "standard"
    assert "described in modified DH with Hayati at joints 3, 4" in through_workflow.calibrated.notes["calibration"]


def test_builtin_ur5_equals_its_modified_dh_hayati_description():
    nominal = load_robot("ur5")
    true_arm = nominal.replace(smr=nominal.smr + [1.0, -2.0, 0.5])
    ident, valid = simulate_campaign(true_arm, truth="realistic", n_identification=60, n_validation=40,
                                     tracker_position=[1500.0, 0.0, 0.0], rng=7)
    by_hand = nominal.replace(convention="modified", hayati=(3, 4), dh=np.column_stack([
        np.append(0.0, nominal.dh[:-1, 0]), np.append(0.0, nominal.dh[:-1, 1]), nominal.dh[:, 2], nominal.dh[:, 3]]))
    assert not nominal.dh[-1, :2].any()  # alpha6 = a6 = 0: the flange stays as it is
    through_workflow = calibrate_arm("ur5", ident, validation=valid, method="lm")
    direct = calibrate_arm(by_hand, ident, validation=valid, method="lm")
    _assert_same_calibration(through_workflow, direct, valid, tol_mm=1e-6)
    assert through_workflow.errors["validation"]["calibrated"]["truth"]["rms"] < 0.05  # mm: the noise level


def test_without_the_base_and_tool_groups_a_standard_arm_stays_as_given_and_says_why():
    nominal = load_robot("ur5")
    ident, valid = simulate_campaign(nominal, truth="realistic", n_identification=40, n_validation=10, rng=3)
    arm = calibrate_arm(nominal, ident, validation=valid, method="lm", identify="dh")
    assert arm.calibrated.convention == "standard" and not arm.calibrated.hayati
    assert arm.description["hayati_joints"] == [] and "needs the base and tool groups" in arm.description["note"]


def test_a_standard_dh_mask_name_is_refused_with_the_description():
    ident, _ = simulate_campaign(load_robot("ur5"), truth="realistic", n_identification=30, n_validation=5, rng=4)
    with pytest.raises(KeyError, match="described in modified DH with Hayati at joints 3, 4"):
        calibrate_arm("ur5", ident, method="lm", mask=["d3", "a2"])


def test_on_the_real_ur10_the_hayati_description_transfers_better_with_full_pose(split_c):
    """Identified with positions and orientations on 200 poses of series C, validated on series D (other tracker
    placement, base frame re-fitted): Hayati's description (the workflow's) against the plain DH one kincal used
    before (to_modified: the standard table's exact modified form, no beta)."""
    from test_ur10 import series

    from kincal.arm.workflow import validate_arm

    ident, _ = split_c
    d = series("D")
    mean = {}
    for label, robot in (("hayati", "ur10"), ("plain", to_modified(load_robot("ur10")))):
        arm = calibrate_arm(robot, ident, method="lm", identify="base,tool,dh", orientation="on")
        check = validate_arm(arm.calibrated, d, identify=("base",))
        mean[label] = check.errors["validation"]["base_refitted"]["measured"]["mean"]
    assert mean["hayati"] < 0.97 * mean["plain"], mean  # measured: 0.704 vs 0.742 mm
