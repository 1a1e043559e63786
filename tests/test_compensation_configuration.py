"""Configuration-true compensation on the memoir's truth (large deviations): the flagged rows are exactly
the rows whose configuration changed, by an independent computation, and no reachable in-limit target is
refused (issue 26)."""

from __future__ import annotations

import numpy as np
import pytest

from kincal.arm.compensation import arm_configuration, compensate, solve_ik, tool_frames
from kincal.formats.robots import load_robot
from kincal.simulation.truth import true_deviations


def _link(alpha, a, theta, d):
    """Modified DH: RotX(alpha) TransX(a) RotZ(theta) TransZ(d), (M, 4, 4) (written here, not kincal's chain)."""
    m = theta.shape[0]
    ca, sa, ct, st = np.cos(alpha), np.sin(alpha), np.cos(theta), np.sin(theta)
    T = np.zeros((m, 4, 4))
    T[:, 0] = np.stack([ct, -st, np.zeros(m), np.full(m, a)], -1)
    T[:, 1] = np.stack([st * ca, ct * ca, np.full(m, -sa), -sa * d * np.ones(m)], -1)
    T[:, 2] = np.stack([st * sa, ct * sa, np.full(m, ca), ca * d * np.ones(m)], -1)
    T[:, 3, 3] = 1.0
    return T


def independent_configuration(robot, q):
    """RS10N (modified DH, spherical wrist): the wrist centre (origin of frame 4) seen from frame 1 (shoulder:
    the sign of its x) and from frame 2 (elbow: the sign of its y, above or below the upper arm's x axis),
    and the sign of sin q5 (wrist)."""
    frames = [np.broadcast_to(np.eye(4), (q.shape[0], 4, 4))]
    for i in range(4):
        alpha, a, d, theta = robot.dh[i]
        frames.append(frames[-1] @ _link(alpha, a, theta + q[:, i], d))
    centre = frames[4][:, :, 3]
    in_1 = np.einsum("mji,mj->mi", frames[1], centre)[:, 0] - 0.0  # (frame 1 is a rotation about z: R^T c)
    in_2 = np.linalg.solve(frames[2], centre[..., None])[:, 1, 0]
    return np.stack([np.sign(in_1), np.sign(in_2), np.sign(np.sin(q[:, 4] + robot.dh[4, 3]))], -1)


@pytest.fixture(scope="module")
def memoir():
    nominal = load_robot("rs10n")
    truth = nominal.with_deviations(true_deviations(nominal, "memoir"))
    return nominal, truth


def test_configuration_agrees_with_an_independent_computation(memoir):
    nominal, _ = memoir
    rng = np.random.default_rng(0)
    q = rng.uniform(nominal.joint_limits[:, 0], nominal.joint_limits[:, 1], size=(2000, 6))
    np.testing.assert_array_equal(np.abs(arm_configuration(nominal, q)), 1)
    mine, theirs = arm_configuration(nominal, q), independent_configuration(nominal, q)
    # the same partition up to a fixed sign per indicator
    for k in range(3):
        assert np.all(mine[:, k] == mine[0, k] * theirs[0, k] * theirs[:, k]), k
    # the elbow flips where the RS10N's arm is stretched, between q3 = 90 and 95 deg (not at a 5-degree jump)
    q3 = np.radians(np.linspace(80.0, 100.0, 401))
    line = np.zeros((q3.size, 6))
    line[:, 2], line[:, 4] = q3, 0.5
    elbow = arm_configuration(nominal, line)[:, 1]
    flips = np.flatnonzero(np.diff(elbow))
    assert flips.size == 1 and 88.0 < np.degrees(q3[flips[0]]) < 95.0


def test_flagged_rows_are_the_rows_whose_configuration_changed(memoir):
    nominal, truth = memoir
    rng = np.random.default_rng(1)
    q_program = rng.uniform(nominal.joint_limits[:, 0], nominal.joint_limits[:, 1], size=(200, 6))
    pose, _ = tool_frames(nominal, q_program)
    result = compensate(truth, nominal, pose[:, :3, 3], target_rotation=pose[:, :3, :3], q_nominal=q_program)
    changed = np.any(independent_configuration(nominal, result.q_nominal)
                     != independent_configuration(nominal, result.q_calibrated), axis=1)
    np.testing.assert_array_equal(result.configuration_change, changed)
    assert 0 < changed.sum() < 50
    assert (result.joint_change[result.ok] > np.radians(5.0)).sum() > 50  # the old 5-degree rule flagged these
    # a large joint motion alone is no flag; every refused row has a reason that is not a heuristic
    reached = (result.residual_mm < 1e-6) & (result.rotation_residual_rad < 1e-9)
    within = truth.within_limits(result.q_calibrated)
    np.testing.assert_array_equal(result.ok, reached & within & ~changed)
    assert result.ok.sum() >= 150


def test_no_reachable_in_limit_position_target_is_refused(memoir):
    """Position targets without the program's joints: the nominal search (several seeds, within limits, the most
    regular solution) finds a solution for every target the arm reaches inside its limits."""
    nominal, truth = memoir
    rng = np.random.default_rng(2)
    margin = np.radians(10.0)
    q = rng.uniform(nominal.joint_limits[:, 0] + margin, nominal.joint_limits[:, 1] - margin, size=(200, 6))
    targets = tool_frames(truth, q)[0][:, :3, 3]  # reached by the true arm inside its limits
    # ... and by the nominal one (the controller's model), from the same joints
    nominal_ik = solve_ik(nominal, targets, q)
    reachable = (nominal_ik.position_residual < 1e-6) & nominal.within_limits(nominal_ik.q)
    assert reachable.sum() >= 190
    result = compensate(truth, nominal, targets)
    assert result.ok[reachable].all()
    assert np.all(result.nominal_failed[~result.ok])  # the only refusals: targets the nominal arm cannot reach
