"""The optional numba kinematics equals the numpy reference (skipped where numba is not installed)."""

import subprocess
import sys

import numpy as np
import pytest

from kincal import kinematics as K
from kincal.calibration import calibrate
from kincal.robot import Robot, load_robot, rs10n
from kincal.simulation import simulate_campaign

pytest.importorskip("numba")


def _arms():
    rng = np.random.default_rng(3)
    base = np.eye(4)
    base[:3, :3] = np.linalg.qr(rng.normal(size=(3, 3)))[0] * np.array([1, 1, 1])
    if np.linalg.det(base[:3, :3]) < 0:
        base[:3, 0] *= -1
    base[:3, 3] = [100.0, -50.0, 20.0]
    flange = np.eye(4)
    flange[:3, 3] = [0.0, 0.0, 12.0]
    dh = np.array([[0.0, 0.0, 300.0, 0.0], [np.pi / 2, 50.0, 0.0, 0.1], [0.0, 400.0, 10.0, -0.2],
                   [-np.pi / 2, 20.0, 0.0, 0.0]])
    prismatic = Robot(name="RPRR", convention="modified", dh=dh, joint_types="RPRR",
                      joint_limits=np.tile([-3.0, 3.0], (4, 1)), base=base, flange=flange, smr=np.array([5.0, 6.0, 7.0]))
    standard = prismatic.replace(name="RPRR standard", convention="standard")
    return [rs10n(), load_robot("ur5"), prismatic, standard]


@pytest.mark.parametrize("robot", _arms(), ids=lambda r: r.name)
def test_numba_positions_and_jacobian_equal_numpy(robot):
    rng = np.random.default_rng(7)
    n = robot.n_joints
    q = rng.uniform(-2.5, 2.5, size=(31, n))
    devs = rng.normal(scale=0.02, size=(2, 5, 4 * n))
    reference = K.smr_positions(robot, q, devs)
    p_ref, j_ref = K.positions_and_jacobian(robot, q, devs[0, 0])
    with K.use_kernel("numba"):
        assert K.active_kernel() == "numba"
        assert K.compiled_kernel(robot) is not None
        positions = K.smr_positions(robot, q, devs)
        p, j = K.positions_and_jacobian(robot, q, devs[0, 0])
        nominal = K.smr_positions(robot, q[:2])
    assert K.active_kernel() == "numpy"
    np.testing.assert_allclose(positions, reference, rtol=0, atol=1e-9)  # mm
    np.testing.assert_allclose(p, p_ref, rtol=0, atol=1e-9)
    np.testing.assert_allclose(j, j_ref, rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(nominal, K.smr_positions(robot, q[:2]), rtol=0, atol=1e-9)
    assert nominal.shape == (2, 3)


def test_hayati_chains_fall_back_to_numpy():
    robot = rs10n().replace(hayati=(3,))
    with K.use_kernel("numba"):
        assert K.compiled_kernel(robot) is None
        q = np.zeros((2, 6))
        np.testing.assert_array_equal(K.smr_positions(robot, q), K.smr_positions(robot, q))


def test_calibration_with_numba_equals_numpy():
    robot = rs10n()
    ident, _ = simulate_campaign(robot, truth="realistic", n_identification=40, n_validation=1, rng=2)
    for method in ("ekf", "lm", "smc"):
        reference = calibrate(robot, ident, method, rng=0, **({"n_particles": 200} if method == "smc" else {}))
        with K.use_kernel("numba"):
            fast = calibrate(robot, ident, method, rng=0, **({"n_particles": 200} if method == "smc" else {}))
        np.testing.assert_allclose(fast.estimate, reference.estimate, rtol=1e-6, atol=1e-9, err_msg=method)


def test_bad_kernel_names_are_refused():
    with pytest.raises(ValueError, match="kernel must be one of"):
        with K.use_kernel("cuda"):
            pass
    result = subprocess.run([sys.executable, "-c", "import kincal.kinematics"], capture_output=True, text=True,
                            env={"KINCAL_KINEMATICS": "fortran", "PATH": ""})
    assert result.returncode != 0 and "KINCAL_KINEMATICS must be one of numpy, numba" in result.stderr


def _numpy_positions(robot, q, params):
    """The numpy reference for full parameter sets, nan allowed (no input check)."""
    deviations = np.asarray(params) - robot.nominal_parameters
    return K.point_in_world(K.propagate_frames(robot, np.asarray(q, dtype=float), deviations), K.tool_point(robot))


@pytest.mark.parametrize("robot", _arms(), ids=lambda r: r.name)
@pytest.mark.parametrize("n_sets, n_poses", [(200, 1), (600, 1), (600, 3), (1, 200), (1, 700), (3, 300), (2, 5000), (1, 9000)])
def test_numba_block_layouts_equal_numpy(robot, n_sets, n_poses):
    """Lanes along sets (few poses) and along poses, several blocks, serial and parallel kernels."""
    from kincal import _kinematics_numba as numba_kernel

    rng = np.random.default_rng(n_sets * 7 + n_poses)
    n = robot.n_joints
    q = rng.uniform(-3.0, 3.0, size=(n_poses, n))
    params = robot.nominal_parameters + rng.normal(scale=0.02, size=(n_sets, 4 * n))
    got = numba_kernel.positions(robot, q, params, K.tool_point(robot))
    assert got.shape == (n_sets, n_poses, 3)
    np.testing.assert_allclose(got, _numpy_positions(robot, q, params), rtol=0, atol=1e-9)
    if n_sets == 1:
        p, j = numba_kernel.positions_and_jacobian(robot, q, params[0], K.tool_point(robot))
        p_ref, j_ref = K.positions_and_jacobian(robot, q, params[0] - robot.nominal_parameters)
        np.testing.assert_allclose(p, p_ref, rtol=0, atol=1e-9)
        np.testing.assert_allclose(j, j_ref, rtol=1e-12, atol=1e-9)


@pytest.mark.parametrize("robot", _arms()[::2], ids=lambda r: r.name)
def test_numba_angles_beyond_the_fast_sincos_bound_use_libm(robot):
    """A pose with a joint angle of 3e5 rad: its block takes the C library's cos/sin, still equal to numpy."""
    from kincal import _fast_trig

    rng = np.random.default_rng(11)
    q = rng.uniform(-3.0, 3.0, size=(600, robot.n_joints))
    q[300, 0] = 3.0 * _fast_trig.BOUND
    devs = rng.normal(scale=0.01, size=(400, robot.n_parameters))
    with K.use_kernel("numba"):
        p, j = K.positions_and_jacobian(robot, q, np.zeros(robot.n_parameters))
        positions = K.smr_positions(robot, q)
        sets = K.smr_positions(robot, q[300], devs)  # one pose: numpy sums the angles too
    p_ref, j_ref = K.positions_and_jacobian(robot, q, np.zeros(robot.n_parameters))
    np.testing.assert_allclose(positions, p_ref, rtol=0, atol=1e-9)
    np.testing.assert_allclose(p, p_ref, rtol=0, atol=1e-9)
    np.testing.assert_allclose(j, j_ref, rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(sets, K.smr_positions(robot, q[300], devs), rtol=0, atol=1e-9)


@pytest.mark.parametrize("robot", _arms(), ids=lambda r: r.name)
def test_numba_nan_and_inf_propagate_as_in_numpy(robot):
    from kincal import _kinematics_numba as numba_kernel

    rng = np.random.default_rng(5)
    n = robot.n_joints
    point = K.tool_point(robot)
    q = rng.uniform(-3.0, 3.0, size=(400, n))
    q[7, 1], q[300, n - 1] = np.nan, np.inf
    params = robot.nominal_parameters + rng.normal(scale=0.02, size=(500, 4 * n))
    params[3, 0], params[450, 3 * n + 2], params[451, n + 1] = np.nan, -np.inf, np.inf
    for qq, pp in ((q, params[:1]), (q[:2], params), (q[7:8], params[:300])):
        with np.errstate(invalid="ignore"):
            reference = _numpy_positions(robot, qq, pp)
        got = numba_kernel.positions(robot, qq, pp, point)
        # inf may surface as inf or nan depending on the order of the products; finiteness must match.
        np.testing.assert_array_equal(np.isfinite(got), np.isfinite(reference))
        finite = np.isfinite(reference)
        assert (~finite).any()
        np.testing.assert_allclose(got[finite], reference[finite], rtol=0, atol=1e-9)
    p, j = numba_kernel.positions_and_jacobian(robot, q, params[0], point)
    with np.errstate(invalid="ignore"):
        p_ref, j_ref = K.positions_and_jacobian(robot, q, params[0] - robot.nominal_parameters)
    assert not np.isfinite(p[[7, 300]]).any() and np.isfinite(np.delete(p, [7, 300], axis=0)).all()
    np.testing.assert_array_equal(np.isfinite(p), np.isfinite(p_ref))
    np.testing.assert_array_equal(np.isfinite(j), np.isfinite(j_ref))
    np.testing.assert_allclose(j[np.isfinite(j_ref)], j_ref[np.isfinite(j_ref)], rtol=1e-12, atol=1e-9)
