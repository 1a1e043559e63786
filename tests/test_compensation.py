"""Target compensation: tool Jacobian, batched IK, and the simulated shop-floor check."""

from __future__ import annotations

import math

import numpy as np
import pytest

from kincal.arm.workflow import calibrate_arm
from kincal.arm.compensation import CompensationError, compensate, solve_ik, tool_frames
from kincal.formats.dataset import read_dataset
from kincal.model.kinematics import smr_positions
from kincal.model.robot import Robot
from kincal.formats.robots import load_robot
from kincal.simulation import simulate_campaign
from kincal.simulation.configurations import random_configurations

ROOT = __import__("pathlib").Path(__file__).resolve().parents[1]


def _prismatic_arm():
    return Robot(name="RPR", convention="standard", dh=[[math.pi / 2, 100.0, 300.0, 0.0],
                                                         [-math.pi / 2, 0.0, 50.0, 0.2],
                                                         [0.0, 80.0, 40.0, 0.0]],
                 joint_types="RPR", joint_limits=[[-3, 3], [0, 500], [-3, 3]], smr=[10.0, 5.0, 20.0])


@pytest.mark.parametrize("robot", [load_robot("rs10n").replace(hayati=(3,), beta=[0, 0, 1e-3, 0, 0, 0]),
                                   load_robot("ur5"), _prismatic_arm()], ids=["rs10n-hayati", "ur5", "rpr"])
def test_tool_jacobian_matches_finite_differences(robot):
    rng = np.random.default_rng(1)
    q = rng.uniform(robot.joint_limits[:, 0], robot.joint_limits[:, 1], size=(5, robot.n_joints))
    tool, jac = tool_frames(robot, q)
    h = 1e-6
    for i in range(robot.n_joints):
        step = np.zeros(robot.n_joints)
        step[i] = h
        plus, _ = tool_frames(robot, q + step)
        minus, _ = tool_frames(robot, q - step)
        d_position = (plus[:, :3, 3] - minus[:, :3, 3]) / (2 * h)
        d_rotation = (plus[:, :3, :3] - minus[:, :3, :3]) / (2 * h) @ np.swapaxes(tool[:, :3, :3], 1, 2)
        omega = np.stack([d_rotation[:, 2, 1], d_rotation[:, 0, 2], d_rotation[:, 1, 0]], axis=1)
        np.testing.assert_allclose(jac[:, :3, i], d_position, atol=1e-5)
        np.testing.assert_allclose(jac[:, 3:, i], omega, atol=1e-8)


def test_batched_ik_equals_one_target_at_a_time():
    robot = load_robot("rs10n")
    rng = np.random.default_rng(2)
    q_true = random_configurations(robot, 8, rng)
    tool, _ = tool_frames(robot, q_true)
    start = q_true + rng.normal(scale=0.05, size=q_true.shape)
    batch = solve_ik(robot, tool[:, :3, 3], start, target_rotation=tool[:, :3, :3])
    assert batch.converged.all()
    for k in range(3):
        one = solve_ik(robot, tool[k:k + 1, :3, 3], start[k:k + 1], target_rotation=tool[k:k + 1, :3, :3])
        np.testing.assert_allclose(one.q[0], batch.q[k], atol=1e-10)
    reached, _ = tool_frames(robot, batch.q)
    np.testing.assert_allclose(reached, tool, atol=1e-8)


def _controller_reaches(nominal_in_world, result):
    """What a nominal controller does with the corrected poses: its own IK from its own solution."""
    ik = solve_ik(nominal_in_world, result.corrected_world[:, :3, 3], result.q_nominal,
                  target_rotation=result.corrected_world[:, :3, :3])
    return ik.q


def test_simulated_true_arm_reaches_targets_within_twice_the_floor():
    """RS10N: calibrate on a simulated campaign, compensate 1000 random reachable targets, move the true arm."""
    nominal = load_robot("rs10n")
    ident, valid = simulate_campaign(nominal, truth="realistic", n_identification=100, n_validation=100,
                                     noise="gaussian:0.01", rng=3)
    true_arm = nominal.with_deviations([ident.truth["deviations"][n] for n in nominal.parameter_names])
    arm = calibrate_arm(nominal, ident, validation=valid, method="lm", identify=("dh", "smr", "base"))
    floor = arm.noise_floor["rms_vs_truth_mm"]
    q_program = random_configurations(nominal, 1000, np.random.default_rng(9))
    targets = smr_positions(nominal, q_program)  # reachable: the nominal program's own points
    result = compensate(arm.calibrated, nominal, targets, q_nominal=q_program)
    usable = result.ok & ~result.near_singular
    assert usable.sum() >= 990, result.summary()["flags"]
    before = np.linalg.norm(smr_positions(true_arm, result.q_nominal) - targets, axis=1)[usable]
    q_sent = _controller_reaches(nominal.replace(base=arm.calibrated.base), result)
    after = np.linalg.norm(smr_positions(true_arm, q_sent) - targets, axis=1)[usable]
    rms_before, rms_after = np.sqrt(np.mean(before**2)), np.sqrt(np.mean(after**2))
    assert rms_before > 0.5, f"without compensation {rms_before:.3f} mm"
    assert rms_after < 2 * floor, f"after {rms_after:.4f} mm vs floor {floor:.4f} mm"
    assert result.residual_mm[usable].max() < 1e-6


def test_ur5_example_in_the_tracker_frame():
    """The shipped UR5 campaign (tracker frame, SMR offset): targets in the tracker frame, the true arm file."""
    nominal = load_robot(ROOT / "data/examples/ur5.toml")
    true_arm = load_robot(ROOT / "data/examples/ur5-true-arm.toml")
    ident = read_dataset(ROOT / "data/examples/ur5-tracker/identification.csv", nominal)
    valid = read_dataset(ROOT / "data/examples/ur5-tracker/validation.csv", nominal)
    deviations = ident.truth["deviations"]
    true_arm = true_arm.with_deviations([deviations[n] for n in true_arm.parameter_names])
    assert np.abs(smr_positions(true_arm, valid.joints) - valid.true_positions).max() < 1e-6
    arm = calibrate_arm(nominal, ident, validation=valid, method="lm")
    floor = arm.noise_floor["rms_vs_truth_mm"]
    q_program = random_configurations(nominal, 1000, np.random.default_rng(4))
    world_nominal = nominal.replace(base=arm.calibrated.base)
    targets = smr_positions(world_nominal, q_program)
    result = compensate(arm.calibrated, nominal, targets, q_nominal=q_program)
    usable = result.ok & ~result.near_singular
    assert usable.sum() >= 950
    before = np.linalg.norm(smr_positions(true_arm, result.q_nominal) - targets, axis=1)[usable]
    after = np.linalg.norm(smr_positions(true_arm, _controller_reaches(world_nominal, result)) - targets, axis=1)[usable]
    assert np.sqrt(np.mean(before**2)) > 1.0
    assert np.sqrt(np.mean(after**2)) < 2 * floor


def test_pose_targets_are_reached_in_position_and_orientation():
    nominal = load_robot("rs10n")
    calibrated = nominal.with_deviations(np.random.default_rng(5).normal(size=24) * np.repeat([2e-4, 0.2, 0.2, 2e-4], 6))
    q = random_configurations(nominal, 50, np.random.default_rng(6))
    tool, _ = tool_frames(nominal, q)
    result = compensate(calibrated, nominal, tool[:, :3, 3], target_rotation=tool[:, :3, :3], q_nominal=q)
    reached, _ = tool_frames(calibrated, result.q_calibrated)
    ok = result.ok
    assert ok.sum() >= 48
    np.testing.assert_allclose(reached[ok, :3, 3], tool[ok, :3, 3], atol=1e-6)
    np.testing.assert_allclose(reached[ok, :3, :3], tool[ok, :3, :3], atol=1e-9)
    assert result.correction_mm[ok].min() > 0.01  # the controller's targets did move


def test_branches_are_kept():
    """Programs for the same pose on the two wrist branches stay on their own branch."""
    nominal = load_robot("rs10n")
    calibrated = nominal.with_deviations(np.random.default_rng(7).normal(size=24) * np.repeat([2e-4, 0.2, 0.2, 2e-4], 6))
    up = np.radians([[10.0, -20.0, 30.0, 15.0, 40.0, 0.0]])
    pose, _ = tool_frames(nominal, up)
    flip = up + np.radians([[0.0, 0.0, 0.0, 180.0, 0.0, 180.0]])  # spherical wrist: (q4 + pi, -q5, q6 + pi)
    flip[0, 4] = -up[0, 4]
    np.testing.assert_allclose(tool_frames(nominal, flip)[0], pose, atol=1e-9)
    programs = np.vstack([up, flip])
    poses = np.concatenate([pose, pose])
    result = compensate(calibrated, nominal, poses[:, :3, 3], target_rotation=poses[:, :3, :3], q_nominal=programs)
    assert result.ok.all()
    assert np.abs(result.q_calibrated - programs).max() < np.radians(1.0)
    assert np.abs(result.q_calibrated[0] - result.q_calibrated[1]).max() > np.radians(30.0)


def test_unreachable_and_singular_targets_are_flagged():
    nominal = load_robot("rs10n")
    calibrated = nominal.with_deviations(np.zeros(24))
    wrist_straight = np.radians([[20.0, 10.0, 30.0, 40.0, 0.0, 10.0]])  # q5 = 0: joints 4 and 6 aligned
    tool, _ = tool_frames(nominal, wrist_straight)
    far = np.eye(4)
    far[:3, 3] = [5000.0, 0.0, 0.0]
    poses = np.stack([far, tool[0]])
    result = compensate(calibrated, nominal, poses[:, :3, 3], target_rotation=poses[:, :3, :3],
                        q_nominal=np.vstack([np.zeros((1, 6)), wrist_straight]))
    assert result.out_of_reach[0] and not result.ok[0]
    assert result.near_singular[1]


def test_bad_inputs():
    nominal = load_robot("rs10n")
    with pytest.raises(CompensationError, match="non-finite"):
        compensate(nominal, nominal, [[1000.0, np.nan, 0.0]])
    with pytest.raises(CompensationError, match="different joints"):
        compensate(load_robot("ur5").replace(joint_types="RRRRRP", joint_limits=[[-6, 6]] * 5 + [[0, 100]]),
                   nominal, [[1000.0, 0.0, 0.0]])
    with pytest.raises(CompensationError, match="shape"):
        compensate(nominal, nominal, [[1000.0, 0.0]])
