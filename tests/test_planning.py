"""Campaign planning: valid poses, and the predicted error checked by simulated calibrations."""

from __future__ import annotations

import math

import numpy as np
import pytest

from kincal.arm.workflow import calibrate_arm
from kincal.analysis.metrics import noise_floor
from kincal.model.error_model import CalibrationModel
from kincal.arm.planning import (
    PlanError,
    order_poses,
    plan_campaign,
    predicted_error,
    read_workcell,
    whitened_jacobian,
)
from kincal.formats.robots import load_robot
from kincal.model.dataset import Dataset
from kincal.model.kinematics import smr_positions
from kincal.simulation.configurations import check_configurations, default_workcell, random_configurations
from kincal.simulation.noise import parse_noise
from kincal.simulation.truth import true_deviations

N_POSES = 30
N_SEEDS = 40


@pytest.fixture(scope="module")
def rs10n_plan():
    return plan_campaign("rs10n", N_POSES, rng=7, n_candidates=1500, n_validation=100)


def test_planned_poses_are_valid_in_the_workcell(rs10n_plan):
    plan = rs10n_plan
    assert plan.joints.shape == (N_POSES, 6)
    for joints in (plan.joints, plan.validation_joints):
        checks = check_configurations(plan.robot, joints, plan.workcell, coverage="large")
        assert checks["valid"].all(), {k: int((~v).sum()) for k, v in checks.items()}
    assert len({tuple(q) for q in plan.joints}) == N_POSES  # distinct poses


def test_same_seed_same_plan(rs10n_plan):
    again = plan_campaign("rs10n", N_POSES, rng=7, n_candidates=1500, n_validation=100)
    np.testing.assert_array_equal(again.joints, rs10n_plan.joints)
    assert again.predicted == rs10n_plan.predicted


def _prediction_spread(robot, joints, validation, groups, n_seeds):
    """Relative standard deviation of the mean over seeds of the realised validation mean square.

    To first order the realised mean square is sum_j lambda_j chi2_1 with lambda_j the
    eigenvalues of C M (C the estimate's covariance, M the mean validation information):
    mean sum(lambda), variance 2 sum(lambda^2).
    """
    noise = parse_noise("gaussian:0.01")
    Jw, _ = whitened_jacobian(robot, joints, identify=groups, noise=noise, workcell=default_workcell(robot))
    Jv = CalibrationModel(robot, validation, identify=groups).jacobian()
    C = noise_floor(Jw, Jv, np.eye(3))["covariance"]
    M = np.einsum("kia,kib->ab", Jv, Jv) / Jv.shape[0]
    lam = np.clip(np.linalg.eigvals(C @ M).real, 0, None)
    return math.sqrt(2 * np.sum(lam**2)) / np.sum(lam) / math.sqrt(n_seeds)


def _measure(robot, joints, deviations, smr_offset, rng) -> Dataset:
    """A simulated tracker's measurements at ``joints`` of the true arm (DH deviations, SMR nest offset) [mm]."""
    true_positions = smr_positions(robot.replace(smr=robot.smr + smr_offset), joints, deviations)
    measured = parse_noise("gaussian:0.01").sample(rng, true_positions, default_workcell(robot).tracker_position)
    return Dataset(joints=joints, positions=measured, true_positions=true_positions)


def _realised(robot, joints, validation, seed):
    """Validation RMS vs truth of kincal calibrate's workflow on one simulated campaign at ``joints``."""
    rng = np.random.default_rng(1000 + seed)
    deviations = true_deviations(robot, "realistic", rng)
    smr_offset = rng.normal(scale=1.0, size=3)  # the SMR nest is off by about a millimetre
    ident = _measure(robot, joints, deviations, smr_offset, rng)
    valid = _measure(robot, validation, deviations, smr_offset, rng)
    arm = calibrate_arm(robot, ident, validation=valid, method="lm", identify=("dh", "smr", "base"))
    return arm.errors["validation"]["calibrated"]["truth"]["rms"]


def test_prediction_agrees_with_simulated_calibrations_and_beats_random_poses(rs10n_plan):
    """Realised error over seeds agrees with the prediction; random poses of the same count do worse.

    Tolerance: three standard deviations of the mean over seeds of the first-order
    distribution of the realised mean square (computed from the plan itself: about 5 %
    with 40 seeds, so the bound is about ±15 % on the mean square, ±7 % on the RMS):
    the prediction must be right in the mean, not merely in scale.
    """
    plan = rs10n_plan
    robot = plan.robot
    groups = ("dh", "smr", "base")
    predicted = plan.predicted["rms_vs_truth_mm"]
    realised = np.array([_realised(robot, plan.joints, plan.validation_joints, s) for s in range(N_SEEDS)])
    mean_square_ratio = np.mean(realised**2) / predicted**2
    spread = _prediction_spread(robot, plan.joints, plan.validation_joints, groups, N_SEEDS)
    assert abs(mean_square_ratio - 1) < 3 * spread, (realised, predicted, spread)
    # Random valid poses of the same count (what kincal simulate draws), same truths and noise.
    random_realised = np.array([
        _realised(robot, random_configurations(robot, N_POSES, np.random.default_rng(500 + s)),
                  plan.validation_joints, s) for s in range(N_SEEDS)])
    assert np.sqrt(np.mean(random_realised**2)) > np.sqrt(np.mean(realised**2))
    assert plan.random["median_mm"] > predicted and plan.random["p10_mm"] > predicted


def test_curve_decreases_and_planned_beats_random(rs10n_plan):
    curve = rs10n_plan.curve
    counts = [c["n_poses"] for c in curve]
    assert counts == sorted(counts) and N_POSES in counts
    planned = [c["planned_mm"] for c in curve]
    assert all(b <= a * (1 + 1e-9) for a, b in zip(planned, planned[1:]))
    assert all(c["planned_mm"] < c["random_median_mm"] for c in curve)
    at_n = next(c for c in curve if c["n_poses"] == N_POSES)
    assert rs10n_plan.predicted["rms_vs_truth_mm"] <= at_n["planned_mm"] * (1 + 1e-9)  # exchanges only improve


def test_predicted_error_is_the_noise_floor():
    robot = load_robot("rs10n")
    q = random_configurations(robot, 40, np.random.default_rng(1))
    qv = random_configurations(robot, 50, np.random.default_rng(2))
    model = CalibrationModel(robot, q, identify=("dh",))
    expected = noise_floor(model.jacobian(), model.for_joints(qv).jacobian(), 0.02**2 * np.eye(3))
    got = predicted_error(robot, q, qv, identify="dh", noise="gaussian:0.02")
    assert got["rms_vs_truth_mm"] == pytest.approx(expected["rms_vs_truth"], rel=1e-9)
    assert got["rms_vs_measured_mm"] == pytest.approx(expected["rms_vs_measured"], rel=1e-9)
    assert predicted_error(robot, q[:5], qv, identify="dh")["rms_vs_truth_mm"] == math.inf


def test_distance_dependent_tracker_noise_and_other_arm():
    plan = plan_campaign("ur5", 25, rng=3, n_candidates=800, n_validation=50, noise="tracker:0.015:0.006",
                         counts=[12, 25])
    assert math.isfinite(plan.predicted["rms_vs_truth_mm"])
    assert plan.predicted["rms_vs_truth_mm"] < plan.random["median_mm"]
    assert "theta1" not in plan.parameters["identified"] or "base_rz" not in plan.parameters["identified"]


def test_too_few_poses():
    with pytest.raises(PlanError, match="plan at least"):
        plan_campaign("rs10n", 5, rng=0, n_candidates=200, n_validation=20)


def test_order_poses_is_a_short_permutation():
    q = np.random.default_rng(0).uniform(-3, 3, size=(60, 6))
    order = order_poses(q)
    assert sorted(order) == list(range(60))
    travel = np.abs(np.diff(q[order], axis=0)).max(axis=1).sum()
    random_travel = np.abs(np.diff(q, axis=0)).max(axis=1).sum()
    assert travel < 0.7 * random_travel


def test_workcell_file(tmp_path):
    robot = load_robot("rs10n")
    path = tmp_path / "cell.toml"
    path.write_text('tracker_position_mm = [3000.0, 500.0, 200.0]\nfloor_z_mm = -600\ncoverage = "full"\n')
    workcell, coverage = read_workcell(path, robot)
    assert workcell.tracker_position.tolist() == [3000.0, 500.0, 200.0] and workcell.floor_z == -600.0
    assert coverage == "full"
    path.write_text("tracker_position = [1, 2, 3]\n")
    with pytest.raises(PlanError, match="cell.toml.*unknown key"):
        read_workcell(path, robot)
    path.write_text("floor_z_mm = 'low'\n")
    with pytest.raises(PlanError, match="floor_z_mm must be a finite number"):
        read_workcell(path, robot)
