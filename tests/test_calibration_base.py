"""The common calibration interface (kincal.calibration.base)."""

import numpy as np
import pytest

import kincal
from kincal.calibration.base import CalibrationResult, calibrate, register_method, resolve_mask
from kincal.model.dataset import Dataset
from kincal.model.error_model import CalibrationModel

RS10N = kincal.rs10n()


@register_method("test-gauss-newton-step")
def _one_gauss_newton_step(problem, *, damping=0.0):
    """A real (if minimal) method for testing the interface: one damped Gauss-Newton step."""
    jac = problem.model.jacobian()[..., problem.mask].reshape(-1, problem.mask.sum())
    residual = problem.residual_at_nominal.reshape(-1)
    normal = jac.T @ jac + damping * np.eye(jac.shape[1])
    step = np.linalg.lstsq(normal, jac.T @ residual, rcond=None)[0]
    return CalibrationResult(
        method="", names=problem.model.names, units=problem.model.units, estimate=problem.expand(step)
    )


def _dataset(rng, n=30, deviations=None):
    q = rng.uniform(-2, 2, size=(n, 6))
    return Dataset(q, kincal.smr_positions(RS10N, q, deviations)[..., :, :], robot="rs10n")


def test_calibrate_runs_a_registered_method_and_stamps_the_result():
    rng = np.random.default_rng(1)
    truth = np.zeros(24)
    truth[RS10N.parameter_index("a2")] = 0.01  # a small length deviation: one GN step is exact enough
    result = calibrate(RS10N, _dataset(rng, deviations=truth), "test-gauss-newton-step", mask=["a2", "d4"])
    assert result.method == "test-gauss-newton-step"
    assert result.run_time_s >= 0 and result.groups == ("dh",)
    assert result.mask.sum() == 2
    assert result.as_dict()["a2"] == pytest.approx(0.01, abs=1e-8)
    assert result.as_dict()["theta1"] == 0.0
    summary = result.summary()
    assert summary["parameters"][RS10N.parameter_index("a2")]["identified"] is True


_BLAS_THREADS_SEEN = []


@register_method("test-blas-threads")
def _record_blas_threads(problem):
    """Records the BLAS thread counts the method runs with."""
    from threadpoolctl import threadpool_info

    _BLAS_THREADS_SEEN.append({lib["filepath"]: lib["num_threads"] for lib in threadpool_info()
                               if lib["user_api"] == "blas"})
    return _one_gauss_newton_step(problem)


def test_calibrate_runs_on_one_blas_thread_and_gives_the_threads_back():
    from threadpoolctl import threadpool_info, threadpool_limits

    def blas_threads():
        return {lib["filepath"]: lib["num_threads"] for lib in threadpool_info() if lib["user_api"] == "blas"}

    _BLAS_THREADS_SEEN.clear()
    with threadpool_limits(limits=2, user_api="blas"):  # a process started with two BLAS threads
        before = blas_threads()
        calibrate(RS10N, _dataset(np.random.default_rng(3)), "test-blas-threads", mask=["a2"])
        after = blas_threads()
    assert before and set(before.values()) == {2}
    assert _BLAS_THREADS_SEEN == [{path: 1 for path in before}]
    assert after == before


def test_success_and_message_follow_the_alarms():
    """Like scipy's OptimizeResult: ``success`` and a one-line ``message``, derived from the alarms."""
    from kincal.calibration.alarms import Alarm

    result = CalibrationResult(method="lm", names=("a",), units=("mm",), estimate=np.zeros(1))
    assert result.success and result.message == "no alarm"
    result.alarms = [Alarm("not-converged", "stopped after 3 passes"), Alarm("noise-mismatch", "σ 10x the assumed")]
    assert not result.success
    assert result.message == "2 alarm(s) [not-converged, noise-mismatch]: stopped after 3 passes"
    summary = result.summary()
    assert summary["success"] is False and summary["message"] == result.message


def test_calibrate_rejects_bad_inputs_before_computing():
    rng = np.random.default_rng(2)
    data = _dataset(rng)
    with pytest.raises(ValueError, match="unknown calibration method 'ekf-magic'"):
        calibrate(RS10N, data, "ekf-magic")
    with pytest.raises(ValueError, match="has no option.*dampnig.*damping"):
        calibrate(RS10N, data, "test-gauss-newton-step", dampnig=1.0)
    with pytest.raises(ValueError, match="has 5 joint columns but robot 'Kawasaki RS10N' has 6"):
        calibrate(RS10N, Dataset(np.zeros((10, 5)), np.zeros((10, 3))), "test-gauss-newton-step")
    with pytest.raises(ValueError, match="non-finite measured positions"):
        calibrate(RS10N, Dataset(np.zeros((10, 6)), np.full((10, 3), np.nan)), "test-gauss-newton-step")


def test_resolve_mask_forms():
    model = CalibrationModel(RS10N, np.zeros((1, 6)))
    assert resolve_mask(model, None).all()
    assert resolve_mask(model, "d2, theta6").sum() == 2
    with pytest.raises(ValueError, match="selects no parameter"):
        resolve_mask(model, np.zeros(24, dtype=bool))
    with pytest.raises(ValueError, match=r"shape \(24,\)"):
        resolve_mask(model, np.ones(5, dtype=bool))
