"""Full-pose identification: SO(3) helpers, the orientation Jacobian against finite differences,
exact recovery on simulated full-pose data, the weighting, and the workflow's options."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from kincal.calibration.full_pose import (
    TOOL_ROTATION_NAMES,
    FullPoseModel,
    flange_rotations,
    solve_full_pose,
    wants_full_pose,
)
from kincal.arm.workflow import calibrate_arm
from kincal.calibration import calibrate
from kincal.model.dataset import Dataset
from kincal.model.kinematics import smr_positions
from kincal.model.error_model import CalibrationModel
from kincal.model.orientation import (
    angle_between,
    fit_constant_rotation,
    left_jacobian_inverse,
    rotation_exp,
    rotation_log,
    rpy_to_matrix,
)
from kincal.formats.robots import load_robot, rs10n


def _central_differences(f, x, h=1e-7):
    cols = []
    for k in range(x.size):
        d = np.zeros_like(x)
        d[k] = h
        cols.append((f(x + d) - f(x - d)) / (2 * h))
    return np.stack(cols, axis=-1)


# ------------------------------------------------------------------ SO(3)


def test_rotation_log_inverts_exp_including_tiny_angles_and_near_pi():
    rng = np.random.default_rng(0)
    axes = rng.normal(size=(40, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    angles = np.concatenate([[0.0, 1e-12, 1e-7, 1e-3], rng.uniform(0, np.pi, 32), [np.pi - 1e-6, np.pi - 1e-9,
                                                                                     np.pi - 1e-3, 3.0]])
    w = axes * angles[:, None]
    R = rotation_exp(w)
    np.testing.assert_allclose(R, Rotation.from_rotvec(w).as_matrix(), atol=1e-14)
    back = rotation_exp(rotation_log(R))
    np.testing.assert_allclose(back, R, atol=1e-9)
    np.testing.assert_allclose(np.linalg.norm(rotation_log(R), axis=-1), angles, atol=1e-9)
    np.testing.assert_allclose(rpy_to_matrix([0.1, -0.2, 0.3]), Rotation.from_euler("xyz", [0.1, -0.2, 0.3]).as_matrix(),
                               atol=1e-15)


def test_left_jacobian_inverse_is_the_derivative_of_the_log():
    rng = np.random.default_rng(1)
    for e in [rng.normal(0, 0.5, 3), np.array([1e-6, -2e-6, 0.0]), np.array([2.0, -1.0, 0.5])]:
        E = rotation_exp(e)
        numeric = _central_differences(lambda w: rotation_log(rotation_exp(w) @ E), np.zeros(3))
        np.testing.assert_allclose(left_jacobian_inverse(e), numeric, atol=1e-7)


def test_fit_constant_rotation_recovers_a_tool_rotation():
    rng = np.random.default_rng(2)
    chain = rotation_exp(rng.normal(0, 1, (30, 3)))
    tool = rotation_exp(np.array([0.3, -0.1, 1.2]))
    assert angle_between(fit_constant_rotation(chain, chain @ tool), tool) < 1e-12


# --------------------------------------------------------- the Jacobians

HAYATI = rs10n().replace(hayati=(3,))


@pytest.mark.parametrize("robot", [load_robot("ur10"), rs10n(), HAYATI], ids=["standard", "modified", "hayati"])
def test_orientation_and_position_jacobians_equal_finite_differences(robot):
    rng = np.random.default_rng(3)
    q = rng.uniform(-2, 2, (6, robot.n_joints))
    model = CalibrationModel(robot, q, identify=("dh", "smr", "base"))
    fmodel = FullPoseModel(model, rpy_to_matrix([0.3, -0.2, 1.0]))
    x = rng.normal(0, 1e-2, fmodel.n_params)
    R_meas = rotation_exp(rng.normal(0, 0.05, (6, 3))) @ fmodel.rotations(x)
    analytic = fmodel.orientation_jacobian(x, R_meas)
    numeric = _central_differences(lambda v: fmodel.orientation_residuals(v, R_meas), x)
    np.testing.assert_allclose(analytic, numeric, atol=1e-7)
    np.testing.assert_allclose(fmodel.position_jacobian(x),
                               _central_differences(fmodel.positions, x, h=1e-6), atol=1e-5)
    # Angular velocity: δR = [Ω δx]× R for a small step.
    step = rng.normal(0, 1e-7, fmodel.n_params)
    predicted = rotation_exp(fmodel.angular_jacobian(x) @ step) @ fmodel.rotations(x)
    assert np.max(angle_between(predicted, fmodel.rotations(x + step))) < 1e-12


def test_flange_rotations_equal_forward_kinematics():
    from kincal.model.kinematics import forward_kinematics

    robot = load_robot("ur10")
    q = np.random.default_rng(4).uniform(-3, 3, (5, 6))
    np.testing.assert_allclose(flange_rotations(robot, q), forward_kinematics(robot, q)[:, :3, :3], atol=1e-15)


# ----------------------------------------------------- simulated full pose


def _full_pose_campaign(n, seed, *, position_noise=0.0, orientation_noise=0.0, file_std=None):
    """A UR10 with DH deviations, an unknown tracker frame and probe rotation, measured in 6D."""
    rng = np.random.default_rng(seed)
    nominal = load_robot("ur10")
    deviations = np.zeros(nominal.n_parameters)
    deviations[:24] = np.concatenate([rng.normal(0, 1e-3, 6), rng.normal(0, 0.3, 6), rng.normal(0, 0.3, 6),
                                      rng.normal(0, 1e-3, 6)])
    base = np.eye(4)
    base[:3, :3] = rpy_to_matrix([0.02, -0.01, 2.1])
    base[:3, 3] = [2500.0, -800.0, -300.0]
    true = nominal.with_deviations(deviations).replace(base=base, smr=nominal.smr + np.array([0.4, -0.3, 0.6]))
    tool = rpy_to_matrix([0.001, -0.002, -1.5708])
    q = rng.uniform(-np.pi, np.pi, (n, 6))
    positions = smr_positions(true, q) + rng.normal(0, position_noise, (n, 3)) if position_noise else smr_positions(true, q)
    R = flange_rotations(true, q) @ tool
    if orientation_noise:
        R = rotation_exp(rng.normal(0, orientation_noise, (n, 3))) @ R
    rpy = Rotation.from_matrix(R).as_euler("xyz")
    extra = {}
    if file_std is not None:
        extra = dict(position_std=np.full((n, 3), file_std[0]), orientation_std=np.full((n, 3), file_std[1]))
    data = Dataset(joints=q, positions=positions, orientations=rpy, robot=nominal.name, **extra)
    return nominal, data, true, tool


def test_full_pose_calibration_recovers_a_noise_free_arm_exactly():
    nominal, data, true, tool = _full_pose_campaign(80, 5)
    ident, valid = data.subset(np.arange(50)), data.subset(np.arange(50, 80))
    arm = calibrate_arm(nominal, ident, validation=valid, identify="base,tool,dh", orientation="on")
    assert arm.full_pose["used"]
    assert arm.errors["validation"]["calibrated"]["measured"]["max"] < 1e-5
    assert arm.orientation_errors["validation"]["calibrated"]["max"] < 1e-6  # deg
    # Positions alone cannot see the rotation about the probe's own axis (theta6); orientations can.
    assert "theta6" in arm.full_pose["identifiable_only_with_orientations"]
    assert "theta6" not in arm.full_pose["positions_only_selection"]
    assert set(TOOL_ROTATION_NAMES) & set(arm.selection.fixed_names)  # merged with theta6/alpha6, reported
    positions_only = calibrate_arm(nominal, ident, validation=valid, identify="base,tool,dh", orientation="off")
    assert positions_only.full_pose is None
    # Deviations of the merged link-5/6 parameters move the points only to second order ...
    assert positions_only.errors["validation"]["calibrated"]["measured"]["max"] < 1e-3
    # ... but they turn the probe frame, which a closed-form probe rotation cannot absorb.
    assert (positions_only.orientation_errors["validation"]["calibrated"]["max"]
            > 100 * arm.orientation_errors["validation"]["calibrated"]["max"])
    assert "closed form" in positions_only.orientation_errors["tool_rotation_source"]["calibrated"]


def test_full_pose_is_a_calibrate_method_with_the_orientations_in_the_problem():
    nominal, data, true, tool = _full_pose_campaign(50, 12)
    arm = calibrate_arm(nominal, data, identify="base,tool,dh", orientation="on")
    assert arm.result.method == "full-pose" and arm.result.names[-3:] == TOOL_ROTATION_NAMES
    # the workflow's call, made directly: the same estimate (the data in the registered base frame)
    T0 = arm.registration["tracker_T_base0"]
    inverse = np.linalg.inv(T0)
    R_work = T0[:3, :3].T @ rpy_to_matrix(data.orientations)
    work = data.replace(positions=data.positions @ inverse[:3, :3].T + inverse[:3, 3],
                        orientations=Rotation.from_matrix(R_work).as_euler("xyz"))
    start = arm.start_robot.replace(base=np.eye(4))  # the description calibrated (Hayati at the parallel axes)
    p = CalibrationModel(start, data.joints, identify=("dh", "smr", "base")).n_params
    fixed = [n for n in arm.selection.fixed_names if n in TOOL_ROTATION_NAMES]
    direct = calibrate(start, work, "full-pose", identify=("dh", "smr", "base"),
                       mask=arm.selection.selected[:p], fixed_extra=fixed)
    np.testing.assert_allclose(direct.estimate, arm.result.estimate, atol=1e-9)
    assert direct.options["full_pose"] and not direct.mask[p:][[n in fixed for n in TOOL_ROTATION_NAMES]].any()
    # without orientations in the data the tool angles stay fixed: a positions-only weighted fit
    positions = calibrate(nominal, Dataset(joints=data.joints, positions=data.positions, robot=data.robot),
                          "full-pose", identify=("dh",), mask=["a1", "a2", "d4"])
    assert not positions.options["full_pose"] and positions.mask.sum() == 3 and positions.names[-3:] == TOOL_ROTATION_NAMES


def test_variance_components_recover_the_noise_levels():
    sp, so = 0.05, 2e-4
    nominal, data, _, _ = _full_pose_campaign(400, 6, position_noise=sp, orientation_noise=so,
                                              file_std=(0.002, 1e-5))
    arm = calibrate_arm(nominal, data, identify="base,tool,dh", orientation="on")
    vc = arm.full_pose["variance_components"]
    # s² = σ² + τ²: τ carries what the file's σ does not.
    assert vc["tau_position_mm"] == pytest.approx(math.sqrt(sp**2 - 0.002**2), rel=0.1)
    assert math.radians(vc["tau_orientation_deg"]) == pytest.approx(math.sqrt(so**2 - 1e-5**2), rel=0.1)
    assert arm.full_pose["per_point_std_from_file"] == {"position": True, "orientation": True}


def test_solver_positions_only_matches_the_lm_method_on_equal_weights():
    nominal, data, _, _ = _full_pose_campaign(60, 7, position_noise=0.02)
    lm = calibrate_arm(nominal, data, identify="base,tool,dh", orientation="off")
    model = CalibrationModel(lm.start_robot.replace(base=np.eye(4)), data.joints, identify=("dh", "smr", "base"))
    fmodel = FullPoseModel(model, np.eye(3))
    inverse = np.linalg.inv(lm.registration["tracker_T_base0"])
    work = data.positions @ inverse[:3, :3].T + inverse[:3, 3]
    mask = np.concatenate([lm.selection.selected, np.zeros(3, bool)])
    solved = solve_full_pose(fmodel, work, np.broadcast_to(np.eye(3), (60, 3, 3)), mask,
                             position_std=np.full((60, 3), 0.01), orientation_std=np.full((60, 3), 1e-4),
                             use_orientation=False, variance_components=False)
    np.testing.assert_allclose(solved["estimate"][: model.n_params], lm.result.estimate, atol=1e-8)


def test_workflow_options_and_errors():
    nominal, data, _, _ = _full_pose_campaign(40, 8)
    positions = Dataset(joints=data.joints, positions=data.positions, robot=data.robot)
    assert wants_full_pose("auto", data, "lm") and not wants_full_pose("auto", data, "ekf")
    assert not wants_full_pose("auto", positions, "lm") and not wants_full_pose(False, data, "lm")
    with pytest.raises(ValueError, match="has no orientation columns"):
        calibrate_arm(nominal, positions, identify="base,tool,dh", orientation="on")
    with pytest.raises(ValueError, match="method 'lm' only"):
        calibrate_arm(nominal, data, method="ekf", identify="base,tool,dh", orientation="on")
    with pytest.raises(ValueError, match="orientation must be"):
        calibrate_arm(nominal, data, orientation="sometimes")
    with pytest.raises(ValueError, match="has no option.*loss"):
        calibrate_arm(nominal, data, identify="base,tool,dh", loss="huber")
    arm = calibrate_arm(nominal, positions, identify="base,tool,dh")
    assert arm.orientation_errors is None and arm.full_pose is None
    summary = calibrate_arm(nominal, data, identify="base,tool,dh").summary()
    assert summary["full_pose"]["used"] and "validation" not in summary["orientation_errors_deg"]


# ------------------------------------------------------------- compliance


def test_compliance_jacobians_equal_finite_differences():
    rng = np.random.default_rng(9)
    robot = load_robot("ur10")
    q = rng.uniform(-2, 2, (6, 6))
    model = CalibrationModel(robot, q, identify=("dh", "smr", "base"))
    fmodel = FullPoseModel(model, rpy_to_matrix([0.3, -0.2, 1.0]), compliance_joints=(2, 3, 4))
    x = rng.normal(0, 1e-2, fmodel.n_params)
    R_meas = rotation_exp(rng.normal(0, 0.05, (6, 3))) @ fmodel.rotations(x)
    np.testing.assert_allclose(fmodel.orientation_jacobian(x, R_meas),
                               _central_differences(lambda v: fmodel.orientation_residuals(v, R_meas), x), atol=1e-7)
    np.testing.assert_allclose(fmodel.position_jacobian(x), _central_differences(fmodel.positions, x, h=1e-6),
                               atol=1e-5)


def test_gravity_levers_of_a_stretched_arm():
    robot = load_robot("ur10")
    from kincal.calibration.full_pose import gravity_levers
    from kincal.model.kinematics import forward_kinematics

    # Shoulder at 0: the upper arm and forearm stretch horizontally; the lever of joint 2 is the horizontal
    # distance from its axis to the flange, in m (sign: a downward weight turns the joint negatively).
    q = np.zeros((1, 6))
    flange = forward_kinematics(robot, q)[0, :3, 3]
    lever = gravity_levers(robot, q, (2,))[0, 0]
    assert abs(lever) == pytest.approx(np.hypot(flange[0], flange[1]) / 1000.0, abs=0.2)  # flange ~0.16 m off axis
    assert abs(lever) > 1.0  # reach of the UR10 (612 + 572 mm)
    q_up = np.array([[0.0, -np.pi / 2, 0.0, -np.pi / 2, 0.0, 0.0]])  # arm pointing up: no torque at joint 2
    assert abs(gravity_levers(robot, q_up, (2, 3))[0]).max() < 0.2


def test_a_simulated_gravity_deflection_is_recovered():
    from kincal.calibration.full_pose import gravity_levers

    nominal, data, true, tool = _full_pose_campaign(150, 10)
    k = np.array([2e-3, -1e-3])  # rad/m
    bent = data.joints.copy()
    bent[:, [1, 2]] += gravity_levers(true, data.joints, (2, 3)) * k
    rpy = Rotation.from_matrix(flange_rotations(true, bent) @ tool).as_euler("xyz")
    measured = Dataset(joints=data.joints, positions=smr_positions(true, bent), orientations=rpy, robot=data.robot)
    ident, valid = measured.subset(np.arange(100)), measured.subset(np.arange(100, 150))
    rigid = calibrate_arm(nominal, ident, validation=valid, identify="base,tool,dh", orientation="on")
    compliant = calibrate_arm(nominal, ident, validation=valid, identify="base,tool,dh,compliance", orientation="on")
    found = compliant.full_pose["compliance"]["k_rad_per_m"]
    np.testing.assert_allclose([found["q2"], found["q3"]], k, rtol=1e-3)
    # The levers are computed with the nominal geometry in the registered frame, not the true arm's:
    # a 1e-3 relative lever error on ~2 mm of deflection.
    assert compliant.errors["validation"]["calibrated"]["measured"]["max"] < 1e-2
    assert rigid.errors["validation"]["calibrated"]["measured"]["rms"] > 100 * \
        compliant.errors["validation"]["calibrated"]["measured"]["rms"]
    with pytest.raises(ValueError, match="compliance group is identified by method 'lm' only"):
        calibrate_arm(nominal, ident, method="ekf", identify="base,tool,dh,compliance")


# ------------------------------------------------------------- the CLI and the report


def test_cli_calibrate_reports_orientations_and_full_pose(tmp_path, monkeypatch):
    import json

    from kincal.cli import main
    from kincal.formats.dataset import write_dataset

    nominal, data, _, _ = _full_pose_campaign(60, 11, position_noise=0.02, orientation_noise=1e-4)
    monkeypatch.chdir(tmp_path)
    write_dataset(data.subset(np.arange(40)), tmp_path / "ident.csv", angle_unit="rad")
    write_dataset(data.subset(np.arange(40, 60)), tmp_path / "valid.csv", angle_unit="rad")
    assert main(["calibrate", "ur10", "ident.csv", "--validate", "valid.csv", "--identify", "base,tool,dh,compliance",
                 "--out", "full", "--no-figures", "-q"]) == 0
    report = (tmp_path / "full" / "report.md").read_text()
    for heading in ("## Orientation errors", "## Full-pose identification", "## Gravity compliance"):
        assert heading in report
    result = json.loads((tmp_path / "full" / "result.json").read_text())
    assert result["full_pose"]["used"] and "theta6" in result["full_pose"]["identifiable_only_with_orientations"]
    assert "compliance_q2" not in result["full_pose"]["identifiable_only_with_orientations"]
    assert result["orientation_errors_deg"]["validation"]["calibrated"]["rms"] < 0.05
    assert main(["calibrate", "ur10", "ident.csv", "--validate", "valid.csv", "--identify", "base,tool,dh",
                 "-o", "orientation=false", "--out", "positions", "--no-figures", "-q"]) == 0
    positions = json.loads((tmp_path / "positions" / "result.json").read_text())
    assert positions["full_pose"] is None and positions["orientation_errors_deg"]["validation"]
    assert "## Full-pose identification" not in (tmp_path / "positions" / "report.md").read_text()
