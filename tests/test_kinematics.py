"""Forward kinematics and the identification Jacobian (kincal.model.kinematics)."""

import json
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

import kincal
from kincal.model.conventions import to_modified, to_standard
from kincal.model.kinematics import forward_kinematics, identification_jacobian, joint_frames, smr_positions

REFERENCE = json.loads((Path(__file__).parent / "data" / "rs10n_fk_roboticstoolbox.json").read_text())
RS10N = kincal.rs10n()


def _rot(axis, angle):
    c, s = np.cos(angle), np.sin(angle)
    m = np.eye(4)
    i, j = {"x": (1, 2), "z": (0, 1)}[axis]
    m[i, i], m[i, j], m[j, i], m[j, j] = c, -s, s, c
    return m


def _trans(axis, length):
    m = np.eye(4)
    m["xyz".index(axis), 3] = length
    return m


def fk_loop(robot, q, deviations=None):
    """One pose at a time, 4x4 matrix products straight from (III.1)/(I.3): the slow reference."""
    params = robot.nominal_parameters + (0 if deviations is None else deviations)
    n = robot.n_joints
    alpha, a, d, theta = params[:n], params[n : 2 * n], params[2 * n : 3 * n], params[3 * n :]
    out = []
    for qk in np.atleast_2d(q):
        T = robot.base.copy()
        for i in range(n):
            th = theta[i] + (qk[i] if robot.joint_types[i] == "R" else 0.0)
            di = d[i] + (qk[i] if robot.joint_types[i] == "P" else 0.0)
            if robot.convention == "modified":
                T = T @ _rot("x", alpha[i]) @ _trans("x", a[i]) @ _rot("z", th) @ _trans("z", di)
            else:
                T = T @ _rot("z", th) @ _trans("z", di) @ _trans("x", a[i]) @ _rot("x", alpha[i])
        out.append(T @ robot.flange)
    return np.array(out)


def test_rs10n_table_is_table2():
    expected = np.array(REFERENCE["dh_rows_alpha_deg_a_mm_d_mm"], dtype=float)
    np.testing.assert_array_equal(np.rad2deg(RS10N.dh[:, 0]), expected[:, 0])
    np.testing.assert_array_equal(RS10N.dh[:, 1:3], expected[:, 1:])
    np.testing.assert_array_equal(RS10N.dh[:, 3], 0.0)
    assert RS10N.convention == "modified"


@pytest.mark.parametrize("case", range(len(REFERENCE["cases"])))
def test_fk_matches_independent_reference(case):
    """Equal to roboticstoolbox-python values (tests/data, provenance inside) to 1e-9 mm."""
    c = REFERENCE["cases"][case]
    q = np.array(c["q_rad"])
    T = forward_kinematics(RS10N, q)[0]
    np.testing.assert_allclose(T[:3, 3], np.array(c["T_base_flange"])[:3, 3], rtol=0, atol=1e-9)
    np.testing.assert_allclose(T[:3, :3], np.array(c["T_base_flange"])[:3, :3], rtol=0, atol=1e-12)
    p = smr_positions(RS10N.replace(smr=[30.0, 20.0, 50.0]), q)[0]
    np.testing.assert_allclose(p, c["p_smr_for_tool_30_20_50_mm"], rtol=0, atol=1e-9)


def test_batched_equals_one_at_a_time_and_loop():
    rng = np.random.default_rng(11)
    q = rng.uniform(-np.pi, np.pi, size=(40, 6))
    devs = rng.normal(scale=[0.01] * 6 + [1.0] * 12 + [0.01] * 6, size=(3, 5, 24))
    batched = forward_kinematics(RS10N, q, devs)
    assert batched.shape == (3, 5, 40, 4, 4)
    for i in range(3):
        for j in range(5):
            single = np.array([forward_kinematics(RS10N, q[k], devs[i, j])[0] for k in range(0, 40, 7)])
            np.testing.assert_allclose(batched[i, j, ::7], single, atol=1e-12)
            np.testing.assert_allclose(batched[i, j], fk_loop(RS10N, q, devs[i, j]), atol=1e-9)
    positions = smr_positions(RS10N, q, devs)
    expected = batched[..., :3, :3] @ RS10N.smr + batched[..., :3, 3]
    np.testing.assert_allclose(positions, expected, atol=1e-9)


def test_chunked_positions_equal_unchunked():
    rng = np.random.default_rng(5)
    q = rng.uniform(-2, 2, size=(13, 6))
    devs = rng.normal(scale=0.01, size=(37, 24))
    np.testing.assert_array_equal(smr_positions(RS10N, q, devs, chunk=50), smr_positions(RS10N, q, devs))


def test_joint_frames_end_with_flange_and_start_at_base():
    rng = np.random.default_rng(2)
    q = rng.uniform(-2, 2, size=(6, 6))
    robot = RS10N.replace(base=fk_loop(RS10N, q[:1])[0])  # some non-trivial base
    frames = joint_frames(robot, q)
    assert frames.shape == (6, 7, 4, 4)
    np.testing.assert_allclose(frames[:, 0], np.broadcast_to(robot.base, (6, 4, 4)))
    np.testing.assert_allclose(frames[:, -1], forward_kinematics(robot, q), atol=1e-12)


joint_values = arrays(np.float64, (6,), elements=st.floats(-2 * np.pi, 2 * np.pi, allow_nan=False))
small_devs = arrays(np.float64, (24,), elements=st.floats(-0.1, 0.1, allow_nan=False))


@settings(max_examples=60, deadline=None)
@given(q=joint_values, dev=small_devs)
def test_rotation_part_stays_orthonormal(q, dev):
    T = forward_kinematics(RS10N, q, dev * np.r_[np.ones(6), 20 * np.ones(12), np.ones(6)])[0]
    R = T[:3, :3]
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-12)
    np.testing.assert_array_equal(T[3], [0, 0, 0, 1])


dh_tables = arrays(np.float64, (5, 4), elements=st.floats(-3.0, 3.0, allow_nan=False))


@settings(max_examples=40, deadline=None)
@given(table=dh_tables, q=arrays(np.float64, (5,), elements=st.floats(-3, 3, allow_nan=False)),
       prismatic=st.integers(0, 4))
def test_standard_and_modified_descriptions_give_the_same_poses(table, q, prismatic):
    table = table * np.array([1.0, 200.0, 200.0, 1.0])
    types = tuple("P" if i == prismatic else "R" for i in range(5))
    limits = np.tile([-10.0, 10.0], (5, 1))
    for convention, convert in (("modified", to_standard), ("standard", to_modified)):
        robot = kincal.Robot("arm", convention, table, types, limits, smr=[10.0, -5.0, 30.0])
        other = convert(robot)
        assert other.convention != convention
        np.testing.assert_allclose(forward_kinematics(other, q), forward_kinematics(robot, q), atol=1e-9)
        np.testing.assert_allclose(smr_positions(other, q), smr_positions(robot, q), atol=1e-9)
        np.testing.assert_allclose(fk_loop(other, q), fk_loop(robot, q), atol=1e-9)


def test_rs10n_in_standard_dh():
    standard = to_standard(RS10N)
    expected_rows = np.array(  # (alpha [deg], a, d) of the standard description
        [[-90, 99.5, 0], [0, 650.7, 0], [90, 0, 0], [-90, 0, 700.2], [90, 0, 0], [0, 0, 88]], dtype=float
    )
    np.testing.assert_allclose(np.rad2deg(standard.dh[:, 0]), expected_rows[:, 0])
    np.testing.assert_allclose(standard.dh[:, 1:3], expected_rows[:, 1:])
    np.testing.assert_array_equal(standard.base, np.eye(4))  # alpha0 = a0 = 0
    q = np.random.default_rng(3).uniform(-3, 3, size=(50, 6))
    np.testing.assert_allclose(forward_kinematics(standard, q), forward_kinematics(RS10N, q), atol=1e-9)
    assert standard.parameter_names[:2] == ("alpha1", "alpha2")


def _finite_difference_jacobian(robot, q, x, step):
    jac = np.empty((q.shape[0], 3, x.size))
    for j in range(x.size):
        e = np.zeros_like(x)
        e[j] = step
        jac[..., j] = (smr_positions(robot, q, x + e) - smr_positions(robot, q, x - e)) / (2 * step)
    return jac


@pytest.mark.parametrize("convention", ["modified", "standard"])
@pytest.mark.parametrize("at", ["nominal", "deviated"])
def test_jacobian_equals_central_differences(convention, at):
    rng = np.random.default_rng(7)
    robot = RS10N if convention == "modified" else to_standard(RS10N)
    q = rng.uniform(-np.pi, np.pi, size=(25, 6))
    x = np.zeros(24) if at == "nominal" else rng.normal(scale=[0.05] * 6 + [3.0] * 12 + [0.05] * 6)
    analytic = identification_jacobian(robot, q, x)
    assert analytic.shape == (25, 3, 24)
    numeric = _finite_difference_jacobian(robot, q, x, 1e-6)
    scale = np.max(np.abs(analytic), axis=(0, 1))  # per column (mm/rad vs mm/mm)
    np.testing.assert_array_less(np.max(np.abs(analytic - numeric), axis=(0, 1)), 1e-6 * scale)


def test_jacobian_prismatic_and_batched():
    rng = np.random.default_rng(8)
    robot = kincal.Robot("rpr", "modified", [[0, 0, 0, 0], [0.3, 50, 10, 0.1], [-0.7, 20, 5, 0]], "RPR",
                         np.tile([-500.0, 500.0], (3, 1)), smr=[5.0, 6.0, 7.0])
    q = rng.uniform(-1, 1, size=(9, 3)) * [1, 100, 1]
    x = rng.normal(scale=0.05, size=(4, 12))
    batched = identification_jacobian(robot, q, x)
    assert batched.shape == (4, 9, 3, 12)
    for i in range(4):
        np.testing.assert_allclose(batched[i], _finite_difference_jacobian(robot, q, x[i], 1e-6), atol=1e-6)


@pytest.mark.parametrize(
    "q, message",
    [
        (np.zeros(5), "has 5 joint values per configuration"),
        (np.zeros((2, 7)), "has 7 joint values"),
        (np.zeros((2, 3, 6)), "must have shape"),
        (np.array([0, 0, np.nan, 0, 0, 0]), "non-finite value (nan) at pose 0, joint 3"),
        (np.array([[0, 0, 0, 0, 0, 0], [0, np.inf, 0, 0, 0, 0]]), "at pose 1, joint 2"),
        ("abc", "must be an array of numbers"),
    ],
)
def test_bad_joints_raise_clear_errors(q, message):
    with pytest.raises(ValueError, match=message.replace("(", r"\(").replace(")", r"\)")):
        smr_positions(RS10N, q)


def test_bad_deviations_raise_clear_errors():
    with pytest.raises(ValueError, match=r"shape \(\.\.\., 24\)"):
        forward_kinematics(RS10N, np.zeros(6), np.zeros(23))
    bad = np.zeros(24)
    bad[20] = np.nan
    with pytest.raises(ValueError, match="theta3"):
        identification_jacobian(RS10N, np.zeros(6), bad)
    with pytest.raises(ValueError, match="frame must be"):
        forward_kinematics(RS10N, np.zeros(6), frame="tool")


def test_empty_batches():
    assert smr_positions(RS10N, np.zeros((0, 6))).shape == (0, 3)
    assert smr_positions(RS10N, np.zeros((0, 6)), np.zeros((4, 24))).shape == (4, 0, 3)
    assert identification_jacobian(RS10N, np.zeros((0, 6))).shape == (0, 3, 24)
