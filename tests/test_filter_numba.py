"""The Kalman filters' fast configuration (compiled kinematics and updates) equals the numpy reference.

Under ``use_kernel("numba")`` the sequential filters of a DH-only model of a
chain the kernel covers linearise one pose with
:class:`kincal._kinematics_numba.PoseLinearisation` and update with
:mod:`kincal.kalman._numba` (the Hayati chain and the ``smr``/``base``
groups keep the numpy linearisation and updates; only ``finish``'s batched
Jacobians are compiled there): the same formulas in another order, so the
results agree with the numpy path to rounding, not bit for bit.  The
tolerance is that of ``tests/test_filter_reference.py``: 1e-10 of each
quantity's scale, or ten times the change a rounding-level change of R (one
part in 1e15) causes on the numpy path, where the problem amplifies rounding
more than that.  Skipped where numba is not installed.
"""

from __future__ import annotations

import numpy as np
import pytest

from kincal import kinematics as K
from kincal.calibration import calibrate
from kincal.calibration._common import PoseEvaluator
from kincal.calibration.base import Problem
from kincal.kalman import linear as L
from kincal.model import CalibrationModel
from kincal.robot import Robot, load_robot, rs10n
from kincal.simulation import simulate_campaign

pytest.importorskip("numba")

PRIOR = {"mm": 1.0, "rad": 0.01}


def _prismatic(convention):
    dh = np.array([[0.0, 0.0, 300.0, 0.0], [np.pi / 2, 50.0, 0.0, 0.1], [0.0, 400.0, 10.0, -0.2],
                   [-np.pi / 2, 20.0, 0.0, 0.0]])
    base = np.eye(4)
    base[:3, 3] = [100.0, -50.0, 20.0]
    flange = np.eye(4)
    flange[:3, 3] = [0.0, 0.0, 12.0]
    return Robot(name=f"RPRR {convention}", convention=convention, dh=dh, joint_types="RPRR",
                 joint_limits=np.tile([-1.5, 1.5], (4, 1)), base=base, flange=flange, smr=np.array([5.0, 6.0, 7.0]))


def _campaign(robot, n, seed):
    return simulate_campaign(robot, truth="realistic", n_identification=n, n_validation=1, noise="gaussian:0.01",
                             rng=np.random.default_rng(seed))[0]


def _cases():
    robot = rs10n()
    masked = [n for n in robot.parameter_names if n not in ("d2", "d3", "theta1")]
    return {
        "rs10n-100": (robot, _campaign(robot, 100, 1), {}, ("ekf", "iekf", "ekf-memoir")),
        "rs10n-masked": (robot, _campaign(robot, 30, 2), {"mask": masked}, ("ekf", "iekf", "ekf-memoir")),
        "rs10n-per-point-noise": (robot, _campaign(robot, 30, 2),
                                  {"measurement_std": np.random.default_rng(5).uniform(0.005, 0.02, size=30)},
                                  ("ekf", "iekf")),
        "rs10n-smr-base": (robot, _campaign(robot, 100, 1), {"identify": ("dh", "smr", "base")}, ("ekf", "iekf")),
        "ur5-standard": (load_robot("ur5"), _campaign(load_robot("ur5"), 40, 3), {}, ("ekf", "iekf", "ekf-memoir")),
        "rs10n-hayati": (robot.replace(hayati=(3,)), _campaign(robot.replace(hayati=(3,)), 40, 4), {},
                         ("ekf", "iekf")),
    }


CASES = [(case, method) for case, (_, _, _, methods) in _cases().items() for method in methods]


def _run(robot, dataset, kwargs, method):
    if method != "ekf-memoir":
        kwargs = {"prior_std": PRIOR, **kwargs}
    return calibrate(robot, dataset, method, rng=0, **kwargs)


def _quantities(result) -> dict:
    return {"estimate": result.estimate, "covariance": result.covariance, "nis": np.asarray(result.history["nis"]),
            "history": result.history["estimate"]}


def _sensitivity(robot, dataset, kwargs, method, got) -> dict:
    """The largest change of each quantity under R × (1 ± 1e-15), R × (1 + 3e-15), numpy path."""
    base = np.asarray(kwargs.get("measurement_std", 0.01))
    out = {key: 0.0 for key in got}
    for factor in (1 + 1e-15, 1 - 1e-15, 1 + 3e-15):
        other = _quantities(_run(robot, dataset, dict(kwargs, measurement_std=base * factor), method))
        for key in got:
            out[key] = max(out[key], float(np.abs(other[key] - got[key]).max()))
    return out


@pytest.mark.parametrize("case, method", CASES, ids=[f"{c}-{m}" for c, m in CASES])
def test_fast_configuration_equals_numpy(case, method):
    robot, dataset, kwargs, _ = _cases()[case]
    reference = _run(robot, dataset, kwargs, method)
    with K.use_kernel("numba"):
        fast = _run(robot, dataset, kwargs, method)
        again = _run(robot, dataset, kwargs, method)
    want, have = _quantities(reference), _quantities(fast)
    for key, value in _quantities(again).items():  # fixed seeds: identical run to run
        np.testing.assert_array_equal(value, have[key], err_msg=f"{case} {method} {key} not repeatable")
    sensitivity = _sensitivity(robot, dataset, kwargs, method, want)
    for key in want:
        scale = max(np.abs(want[key]).max(), 1e-300)
        atol = max(1e-10 * scale, 10 * sensitivity[key])
        assert atol <= 1e-4 * scale, f"{case} {method} {key}: the problem amplifies rounding too much to compare"
        np.testing.assert_allclose(have[key], want[key], rtol=0, atol=atol, err_msg=f"{case} {method} {key}")
    # The diagnostics' decisions are the same.
    assert [a.code for a in fast.alarms] == [a.code for a in reference.alarms]
    # (The names of a null space of dimension > 1 are one basis of it, which rounding may pick otherwise: the
    # UR5's {d2 − d4, d3 − d4} comes out as {d2 − d3, d3 − d4} under the batched kernel's nominal Jacobian.)
    assert len(fast.diagnostics.warnings) == len(reference.diagnostics.warnings)
    assert len(fast.diagnostics.unidentified_directions) == len(reference.diagnostics.unidentified_directions)
    for which in ("identifiability", "identifiability_at_estimate"):
        assert getattr(fast.diagnostics, which).rank == getattr(reference.diagnostics, which).rank
    convergence, expected = fast.diagnostics.family.convergence, reference.diagnostics.family.convergence
    for field in ("passes", "converged", "update_iterations_mean", "update_iterations_max"):
        assert getattr(convergence, field, None) == getattr(expected, field, None), field


def _evaluator(robot, n, mask=None, seed=0):
    q = np.random.default_rng(seed).uniform(-1.5, 1.5, size=(n, robot.n_joints))
    model = CalibrationModel(robot, q)
    mask = np.ones(model.n_params, bool) if mask is None else mask
    return Problem(model=model, measured=np.zeros((n, 3)), mask=mask, rng=np.random.default_rng(0))


@pytest.mark.parametrize("robot", [rs10n(), load_robot("ur5"), _prismatic("modified"), _prismatic("standard")],
                         ids=lambda r: r.name)
def test_compiled_linearise_equals_numpy(robot):
    mask = np.arange(4 * robot.n_joints) % 5 != 2
    for m in (None, mask):
        problem = _evaluator(robot, 7, m)
        x = np.random.default_rng(1).normal(scale=0.02, size=int(problem.mask.sum()))
        reference = PoseEvaluator(problem)
        with K.use_kernel("numba"):
            fast = PoseEvaluator(problem)
        assert fast._compiled_linearisation is not None and reference._compiled_linearisation is None
        for k in range(7):
            p_ref, j_ref = reference.linearise(k, x)
            p, j = fast.linearise(k, x)
            assert j.shape == j_ref.shape == (3, x.size)
            np.testing.assert_allclose(p, p_ref, rtol=0, atol=1e-9)  # mm
            np.testing.assert_allclose(j, j_ref, rtol=1e-12, atol=1e-9)
        with pytest.raises(ValueError):  # a wrong size goes to the numpy path, which says so
            fast.linearise(0, np.zeros(x.size + 1))


def test_unsupported_chain_keeps_the_numpy_linearisation():
    problem = _evaluator(rs10n().replace(hayati=(3,)), 5)
    x = np.full(24, 1e-3)
    with K.use_kernel("numba"):
        fast = PoseEvaluator(problem)
    assert fast._compiled_linearisation is None
    for k in range(5):
        for a, b in zip(fast.linearise(k, x), PoseEvaluator(problem).linearise(k, x)):
            np.testing.assert_array_equal(a, b)


def _update_problem(n, seed):
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(n, n))
    P = A @ A.T + 0.1 * np.eye(n)
    return (rng.normal(size=n), 0.5 * (P + P.T), rng.normal(size=3), rng.normal(size=(3, n)),
            np.diag([1e-4, 2e-4, 3e-4]), rng.normal(size=3))


@pytest.mark.parametrize("joseph", [True, False])
def test_compiled_updates_equal_numpy(joseph):
    for n, seed in ((24, 0), (5, 1), (1, 2)):
        x, P, z, H, R, hx = _update_problem(n, seed)
        reference = L.kf_update(x, P, z, H, R, hx=hx, joseph=joseph)
        ref_gain = L.kf_gain(x, P, z, H, R, hx=hx)
        with K.use_kernel("numba"):
            fast = L.kf_update(x, P, z, H, R, hx=hx, joseph=joseph)
            gain = L.kf_gain(x, P, z, H, R, hx=hx)
            completed = L.kf_covariance(gain, P, H, R, joseph=joseph)
            linear = L.kf_update(x, P, z, H, R, joseph=joseph)  # h(x) = H x
        for got in (fast, completed):
            for field in reference._fields:
                want = np.asarray(getattr(reference, field))
                np.testing.assert_allclose(getattr(got, field), want, rtol=1e-9, atol=1e-12 * np.abs(want).max(),
                                           err_msg=field)
            np.testing.assert_array_equal(got.P, got.P.T)
        for field in ref_gain._fields:
            np.testing.assert_allclose(getattr(gain, field), getattr(ref_gain, field), rtol=1e-9, atol=1e-14)
        np.testing.assert_allclose(linear.x, L.kf_update(x, P, z, H, R, joseph=joseph).x, rtol=1e-9, atol=1e-12)


def test_compiled_updates_fall_back_to_numpy():
    x, P, z, H, R, hx = _update_problem(4, 3)
    with K.use_kernel("numba"):
        refused = L.kf_update(x, P, z, H, R, hx=hx, compiled=False)  # the numpy reference, bit for bit
        gain = L.kf_gain(x, P, z, H, R, hx=hx, compiled=False)
        completed = L.kf_covariance(gain, P, H, R, compiled=False)
    for a, b in zip(refused + completed, L.kf_update(x, P, z, H, R, hx=hx) * 2):
        np.testing.assert_array_equal(a, b)
    forced = L.kf_update(x, P, z, H, R, hx=hx, compiled=True)  # numba imports: the compiled update
    np.testing.assert_allclose(forced.P, refused.P, rtol=1e-9, atol=1e-12 * np.abs(refused.P).max())
    with K.use_kernel("numba"):
        with pytest.raises(ValueError):  # wrong sizes: numpy's own error, nothing written out of bounds
            L.kf_update(x, P[:3, :3], z, H, R, hx=hx)
        with pytest.raises(ValueError):
            L.kf_update(x, P, z, H[:, :3], R, hx=hx)
        # S not positive definite: the numpy path's answer (numpy.linalg.inv), the same as without the kernel
        bad = L.kf_update(x, P, z, np.zeros((3, 4)), -R, hx=hx)
        two = L.kf_update(x, P, z[:2], H[:2], R[:2, :2], hx=hx[:2])  # m = 2: the numpy path
    np.testing.assert_array_equal(bad.P, L.kf_update(x, P, z, np.zeros((3, 4)), -R, hx=hx).P)
    np.testing.assert_array_equal(two.P, L.kf_update(x, P, z[:2], H[:2], R[:2, :2], hx=hx[:2]).P)
