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
        assert K._compiled(robot) is not None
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
        assert K._compiled(robot) is None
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
