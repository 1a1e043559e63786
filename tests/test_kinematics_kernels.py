"""The compiled kinematics kernel (numba, the default) equals the numpy reference to a stated tolerance.

Tolerances: positions within 1e-9 mm (positions are ~1000 mm, so that is about a
thousand units in the last place; the kernels differ by a few, from another
order of the same products), Jacobian entries within ``rtol=1e-12, atol=1e-9``
(mm/rad, mm/mm).  The Jacobian itself is checked against finite differences in
``tests/test_kinematics.py``, under the default kernel.
"""

import os
import subprocess
import sys

import numpy as np
import pytest

from kincal.model import _kinematics_numba as N
from kincal.model import kinematics as K
from kincal.calibration import calibrate
from kincal.calibration.kalman import PoseEvaluator
from kincal.calibration.base import Problem
from kincal.model.error_model import CalibrationModel
from kincal.model.robot import Robot
from kincal.formats.robots import load_robot, rs10n
from kincal.simulation import simulate_campaign

POSITION_ATOL = 1e-9  # mm
JACOBIAN_TOL = dict(rtol=1e-12, atol=1e-9)  # mm/rad, mm/mm


def _arms():
    rng = np.random.default_rng(3)
    base = np.eye(4)
    base[:3, :3] = np.linalg.qr(rng.normal(size=(3, 3)))[0]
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


ARMS = _arms()


def _reference_positions(robot, q, deviations):
    """The numpy reference for parameter sets (S, 4 n) at poses (M, n), nan allowed (no input check)."""
    return K.point_in_world(K.propagate_frames(robot, np.asarray(q, dtype=float), deviations), robot.tool_point)


def test_the_compiled_kernel_is_the_default_where_numba_imports():
    assert N.AVAILABLE  # a core dependency
    env = {k: v for k, v in os.environ.items() if k != "KINCAL_KINEMATICS"}
    code = "import kincal.model.kinematics as K; print(K.active_kernel())"
    for value, expected in ((None, "numba"), ("numpy", "numpy"), ("NUMBA", "numba")):
        run_env = env if value is None else dict(env, KINCAL_KINEMATICS=value)
        out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=run_env, check=True)
        assert out.stdout.strip() == expected


def test_use_kernel_is_a_context_and_bad_names_are_refused():
    default = K.active_kernel()
    with K.use_kernel("numpy"):
        assert K.active_kernel() == "numpy" and K.compiled_kernel(rs10n()) is None
        with K.use_kernel("numba"):
            assert K.compiled_kernel(rs10n()) is N
        assert K.active_kernel() == "numpy"
    assert K.active_kernel() == default
    with pytest.raises(RuntimeError):  # restored whatever the block raises
        with K.use_kernel("numpy"):
            raise RuntimeError
    assert K.active_kernel() == default
    with pytest.raises(ValueError, match="kernel must be one of"):
        with K.use_kernel("cuda"):
            pass
    result = subprocess.run([sys.executable, "-c", "import kincal.model.kinematics"], capture_output=True, text=True,
                            env=dict(os.environ, KINCAL_KINEMATICS="fortran"))
    assert result.returncode != 0 and "KINCAL_KINEMATICS must be one of numpy, numba" in result.stderr


@pytest.mark.parametrize("robot", ARMS, ids=lambda r: r.name)
def test_public_calls_equal_the_reference(robot):
    rng = np.random.default_rng(7)
    n = robot.n_joints
    q = rng.uniform(-2.5, 2.5, size=(31, n))
    devs = rng.normal(scale=0.02, size=(2, 5, 4 * n))
    calls = {
        "many sets x poses": lambda: K.smr_positions(robot, q, devs),
        "one pose, one set": lambda: K.smr_positions(robot, q[3], devs[0, 0]),
        "nominal": lambda: K.smr_positions(robot, q[:2]),
        "sets at one pose": lambda: K.smr_positions(robot, q[:1], devs[0]),
        "position errors": lambda: K.position_errors(robot, q, devs[1]),
    }
    for name, call in calls.items():
        got = call()
        with K.use_kernel("numpy"):
            want = call()
        assert got.shape == want.shape, name
        np.testing.assert_allclose(got, want, rtol=0, atol=POSITION_ATOL, err_msg=name)
    p, j = K.positions_and_jacobian(robot, q, devs[0, 0])
    with K.use_kernel("numpy"):
        p_ref, j_ref = K.positions_and_jacobian(robot, q, devs[0, 0])
    np.testing.assert_allclose(p, p_ref, rtol=0, atol=POSITION_ATOL)
    np.testing.assert_allclose(j, j_ref, **JACOBIAN_TOL)


@pytest.mark.parametrize("robot", ARMS, ids=lambda r: r.name)
@pytest.mark.parametrize("n_sets, n_poses", [(200, 1), (600, 1), (600, 3), (1, 200), (1, 700), (3, 300), (2, 5000)])
def test_block_layouts_equal_the_reference(robot, n_sets, n_poses):
    """Lanes along sets (few poses) and along poses, several blocks, serial and parallel kernels."""
    rng = np.random.default_rng(n_sets * 7 + n_poses)
    n = robot.n_joints
    q = rng.uniform(-3.0, 3.0, size=(n_poses, n))
    devs = rng.normal(scale=0.02, size=(n_sets, 4 * n))
    got = N.positions(robot, q, devs, robot.tool_point)
    assert got.shape == (n_sets, n_poses, 3)
    np.testing.assert_allclose(got, _reference_positions(robot, q, devs), rtol=0, atol=POSITION_ATOL)
    if n_sets == 1:
        p, j = N.positions_and_jacobian(robot, q, devs[0], robot.tool_point)
        with K.use_kernel("numpy"):
            p_ref, j_ref = K.positions_and_jacobian(robot, q, devs[0])
        np.testing.assert_allclose(p, p_ref, rtol=0, atol=POSITION_ATOL)
        np.testing.assert_allclose(j, j_ref, **JACOBIAN_TOL)


def test_large_angles_equal_the_reference():
    """Joint angles of 3e5 rad: the C library's argument reduction on both sides."""
    robot = rs10n()
    rng = np.random.default_rng(11)
    q = rng.uniform(-3.0, 3.0, size=(600, 6))
    q[300, 0] = 3e5
    p, j = K.positions_and_jacobian(robot, q, np.zeros(24))
    with K.use_kernel("numpy"):
        p_ref, j_ref = K.positions_and_jacobian(robot, q, np.zeros(24))
    np.testing.assert_allclose(p, p_ref, rtol=0, atol=POSITION_ATOL)
    np.testing.assert_allclose(j, j_ref, **JACOBIAN_TOL)


@pytest.mark.parametrize("robot", ARMS, ids=lambda r: r.name)
def test_nan_and_inf_propagate_as_in_the_reference(robot):
    rng = np.random.default_rng(5)
    n = robot.n_joints
    point = robot.tool_point
    q = rng.uniform(-3.0, 3.0, size=(400, n))
    q[7, 1], q[300, n - 1] = np.nan, np.inf
    params = rng.normal(scale=0.02, size=(500, 4 * n))  # deviations
    params[3, 0], params[450, 3 * n + 2], params[451, n + 1] = np.nan, -np.inf, np.inf
    for qq, pp in ((q, params[:1]), (q[:2], params), (q[7:8], params[:300])):
        with np.errstate(invalid="ignore"):
            reference = _reference_positions(robot, qq, pp)
        got = N.positions(robot, qq, pp, point)
        # inf may surface as inf or nan depending on the order of the products; finiteness must match.
        np.testing.assert_array_equal(np.isfinite(got), np.isfinite(reference))
        finite = np.isfinite(reference)
        assert (~finite).any()
        np.testing.assert_allclose(got[finite], reference[finite], rtol=0, atol=POSITION_ATOL)
    p, j = N.positions_and_jacobian(robot, q, params[0], point)
    with np.errstate(invalid="ignore"), K.use_kernel("numpy"):
        p_ref, j_ref = K.positions_and_jacobian(robot, q, params[0])
    assert not np.isfinite(p[[7, 300]]).any() and np.isfinite(np.delete(p, [7, 300], axis=0)).all()
    np.testing.assert_array_equal(np.isfinite(p), np.isfinite(p_ref))
    np.testing.assert_array_equal(np.isfinite(j), np.isfinite(j_ref))
    np.testing.assert_allclose(j[np.isfinite(j_ref)], j_ref[np.isfinite(j_ref)], **JACOBIAN_TOL)


def test_hayati_chains_take_the_reference():
    robot = rs10n().replace(hayati=(3,))
    assert K.compiled_kernel(robot) is None
    q = np.random.default_rng(2).uniform(-1, 1, size=(5, 6))
    got = K.smr_positions(robot, q, np.full(24, 1e-3))
    with K.use_kernel("numpy"):
        np.testing.assert_array_equal(got, K.smr_positions(robot, q, np.full(24, 1e-3)))  # the same code


def _problem(robot, n, mask=None):
    q = np.random.default_rng(0).uniform(-1.5, 1.5, size=(n, robot.n_joints))
    model = CalibrationModel(robot, q)
    mask = np.ones(model.n_params, bool) if mask is None else mask
    return Problem(model=model, measured=np.zeros((n, 3)), mask=mask, rng=np.random.default_rng(0))


@pytest.mark.parametrize("robot", ARMS, ids=lambda r: r.name)
def test_the_filters_pose_evaluator_equals_the_reference(robot):
    """One pose's linearisation (ekf, iekf) and one batch at one pose (the UKF's sigma points)."""
    mask = np.arange(4 * robot.n_joints) % 5 != 2
    for m in (None, mask):
        problem = _problem(robot, 7, m)
        p_count = int(problem.mask.sum())
        x = np.random.default_rng(1).normal(scale=0.02, size=p_count)
        X = np.random.default_rng(2).normal(scale=0.02, size=(2 * p_count + 1, p_count))
        fast = PoseEvaluator(problem)
        with K.use_kernel("numpy"):
            reference = PoseEvaluator(problem)
        assert fast._compiled_linearisation is not None and reference._compiled_linearisation is None
        for k in range(7):
            p_ref, j_ref = reference.linearise(k, x)
            p, j = fast.linearise(k, x)
            assert j.shape == j_ref.shape == (3, x.size)
            np.testing.assert_allclose(p, p_ref, rtol=0, atol=POSITION_ATOL)
            np.testing.assert_allclose(j, j_ref, **JACOBIAN_TOL)
            np.testing.assert_allclose(fast.positions(k, X), reference.positions(k, X), rtol=0, atol=POSITION_ATOL)
        with pytest.raises(ValueError):  # a wrong size goes to the numpy path, which says so
            fast.linearise(0, np.zeros(x.size + 1))


def test_one_pose_kernel_takes_strided_joints(robot):
    """A row of a column-major joint table (strided, as a dataset read column by column gives) is fine."""
    q = np.asfortranarray(np.random.default_rng(3).uniform(-2, 2, size=(5, robot.n_joints)))
    assert not q[1].flags.c_contiguous
    columns = np.arange(4 * robot.n_joints)
    x = np.random.default_rng(4).normal(scale=0.01, size=columns.size)
    linearisation = N.PoseLinearisation(robot, columns)
    pos, jac = linearisation(q[1], x)
    pos_c, jac_c = linearisation(np.ascontiguousarray(q[1]), x)
    np.testing.assert_array_equal(pos, pos_c)  # the same compiled code on the same numbers
    np.testing.assert_array_equal(jac, jac_c)


def test_calibrations_equal_the_reference_and_repeat_exactly():
    """Whole runs to rounding of the numpy reference; the same seed gives the same numbers run to run."""
    robot = rs10n()
    ident, _ = simulate_campaign(robot, truth="realistic", n_identification=40, n_validation=1, rng=2)
    for method, options in (("ekf", {}), ("iekf", {}), ("ukf", {}), ("lm", {}), ("smc", {"n_particles": 200})):
        fast = calibrate(robot, ident, method, rng=0, **options)
        again = calibrate(robot, ident, method, rng=0, **options)
        np.testing.assert_array_equal(again.estimate, fast.estimate, err_msg=f"{method} not repeatable")
        with K.use_kernel("numpy"):
            reference = calibrate(robot, ident, method, rng=0, **options)
        # 1e-6 relative: the estimates are ~1e-2 to 1 (mm, rad) and rounding moves them by ~1e-12;
        # the SMC sampler's adaptive steps may amplify rounding, never to 1e-6.
        np.testing.assert_allclose(fast.estimate, reference.estimate, rtol=1e-6, atol=1e-9, err_msg=method)


def test_the_first_call_is_compiled_once_and_cached():
    """numba's on-disk cache: a fresh process loads the kernels (no compilation)."""
    code = ("import time, numpy as np; t = time.perf_counter(); import kincal.model.kinematics as K;"
            "import kincal; arm = kincal.load_robot('rs10n'); K.smr_positions(arm, np.zeros((3, 6)), np.zeros((2, 24))); K.identification_jacobian(arm, np.zeros(6));"
            "import kincal.model._kinematics_numba as N;"
            "print(sum(len(f.stats.cache_misses) for f in (N._positions_serial, N._jacobian_serial)))")
    subprocess.run([sys.executable, "-c", code], check=True, capture_output=True)  # fills the cache if needed
    out = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, text=True)
    assert out.stdout.strip() == "0"
