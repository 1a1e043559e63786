"""Time every identification method on 100 measurements, and our EKF/UKF beside filterpy's.

Run: ``PYTHONPATH=src python benchmarks/bench_methods.py [--repeat N] [--n 100] [--breakdown]``
(``--breakdown``: only the per-update and finishing costs of ``ekf`` and ``ukf``, :func:`stage_breakdown`).

Problem: the RS10N, a ``realistic`` simulated campaign (kincal.simulation),
Gaussian noise σ = 0.01 mm, 24 DH parameters.  Times are the best of
``--repeat`` runs of :func:`kincal.calibration.calibrate` (validation,
model construction, diagnostics included).  filterpy's
``ExtendedKalmanFilter`` and ``UnscentedKalmanFilter`` run the same filter
(same prior, R, Q = 0, same per-pose model evaluations, the UKF compared
with our ``joseph=False`` since filterpy uses (II.38); filterpy's UKF calls
``hx`` once per sigma point, as its API requires).  Targets of issue 4: EKF
under 20 ms, UKF under 50 ms on 100 measurements.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import scipy.optimize
from filterpy.kalman import ExtendedKalmanFilter, MerweScaledSigmaPoints, UnscentedKalmanFilter

from kincal.calibration import available_methods, calibrate
from kincal.calibration.kalman import PoseEvaluator
from kincal.calibration.base import Problem
from kincal.analysis.metrics import evaluate
from kincal.model.error_model import CalibrationModel
from kincal.formats.robots import rs10n
from kincal.simulation import simulate_campaign


def best_of(function, repeat):
    times = []
    for _ in range(repeat):
        start = time.perf_counter()
        out = function()
        times.append(time.perf_counter() - start)
    return min(times), out


def campaign(robot, n, seed):
    """The benchmark campaign: ``n`` identification and 100 validation measurements, σ = 0.01 mm."""
    return simulate_campaign(robot, truth="realistic", n_identification=n, n_validation=100,
                             noise="gaussian:0.01", rng=np.random.default_rng(seed))


def filterpy_filters(robot, ident):
    """filterpy's EKF and UKF on the same problem as ours: ``(ekf(), ukf())`` callables returning x (24,)."""
    model = CalibrationModel(robot, ident.joints)
    problem = Problem(model=model, measured=ident.positions, mask=np.ones(24, bool), rng=np.random.default_rng(0))
    evaluator = PoseEvaluator(problem)
    prior = np.where(np.array(robot.parameter_units) == "mm", 1.0, 0.01)
    P0, R = np.diag(prior**2), 1e-4 * np.eye(3)

    def filterpy_ekf():
        f = ExtendedKalmanFilter(dim_x=24, dim_z=3)
        f.x, f.P, f.R, f.Q = np.zeros(24), P0.copy(), R, np.zeros((24, 24))
        for k in range(model.n_poses):
            f.predict()
            f.update(ident.positions[k], lambda x, k=k: evaluator.linearise(k, x)[1],
                     lambda x, k=k: evaluator.linearise(k, x)[0])
        return f.x

    def filterpy_ukf():
        points = MerweScaledSigmaPoints(24, alpha=1.0, beta=2.0, kappa=0.0)
        f = UnscentedKalmanFilter(dim_x=24, dim_z=3, dt=1.0, fx=lambda x, dt: x, hx=None, points=points)
        f.x, f.P, f.R, f.Q = np.zeros(24), P0.copy(), R, np.zeros((24, 24))
        for k in range(model.n_poses):
            f.predict()
            f.update(ident.positions[k], hx=lambda x, k=k: evaluator.positions(k, x[None, :])[0])
        return f.x

    return filterpy_ekf, filterpy_ukf


def scipy_lm(robot, ident):
    """Plain ``scipy.optimize.least_squares(method="lm")`` on the 24 DH deviations, analytic Jacobian.

    The reference for ``lm``: the same solver and kinematics without kincal's
    subspace restriction, covariance and diagnostics.  Returns a callable giving x (24,).
    """
    model = CalibrationModel(robot, ident.joints)

    def run():
        solution = scipy.optimize.least_squares(
            lambda x: (model.positions(x) - ident.positions).ravel() / 0.01, np.zeros(24),
            jac=lambda x: model.jacobian(x).reshape(-1, 24) / 0.01, method="lm", xtol=1e-12, ftol=1e-12, gtol=1e-12)
        return solution.x

    return run


def stage_breakdown(robot, ident, repeat: int = 5) -> dict:
    """Where the time of ``ekf`` and ``ukf`` goes: per-update pieces and the finishing path [µs].

    Each piece is timed alone (best of ``repeat`` loops) on the benchmark's
    problem: one pose's linearisation (:class:`~kincal.calibration.kalman.PoseEvaluator`),
    one EKF update, the sigma points, their 49 positions at one pose, one UKF
    update, and the finishing path (:func:`kincal.calibration.finish.finish_result`:
    Jacobians at nominal — on a fresh model, as every ``calibrate`` call builds one —
    and at the estimate, two identifiability analyses, the alarms).
    """
    import timeit

    from kincal.calibration import kalman as kalman_methods
    from kincal.kalman.linear import kf_update
    from kincal.kalman.ukf import sigma_points, ukf_update, unscented_weights

    model = CalibrationModel(robot, ident.joints)
    problem = Problem(model=model, measured=ident.positions, mask=np.ones(24, bool), rng=np.random.default_rng(0))
    evaluator = PoseEvaluator(problem)
    x = calibrate(robot, ident, "ekf", rng=0).estimate
    P = np.diag(np.where(np.array(robot.parameter_units) == "mm", 1.0, 0.01) ** 2)
    R, z = 1e-4 * np.eye(3), ident.positions[0]
    weights = unscented_weights(24)
    p, H = evaluator.linearise(0, x)
    points = sigma_points(x, P, weights.lam)
    predicted = evaluator.positions(0, points)
    captured = {}

    def spy(*args, **kwargs):
        captured["call"] = (args, kwargs)
        return finish(*args, **kwargs)

    finish = kalman_methods.finish_result
    kalman_methods.finish_result = spy
    try:
        calibrate(robot, ident, "ekf", rng=0)
    finally:
        kalman_methods.finish_result = finish
    args, kwargs = captured["call"]

    def fresh_finish():
        args[0].model._nominal_jacobian = None  # a new model's first call, as in calibrate
        finish(*args, **kwargs)

    pieces = {
        "ekf: linearise one pose": lambda: evaluator.linearise(0, x),
        "ekf: kf_update": lambda: kf_update(x, P, z, H, R, hx=p),
        "ukf: sigma_points": lambda: sigma_points(x, P, weights.lam),
        "ukf: 49 positions at one pose": lambda: evaluator.positions(0, points),
        "ukf: ukf_update": lambda: ukf_update(x, P, z, points, predicted, R, weights),
        "finish (fresh model)": fresh_finish,
    }
    out = {}
    for name, function in pieces.items():
        number = 20 if name.startswith("finish") else 500
        out[name] = 1e6 * min(timeit.repeat(function, number=number, repeat=repeat)) / number
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=100, help="identification measurements")
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--breakdown", action="store_true", help="only the per-update and finishing costs of ekf/ukf")
    args = parser.parse_args()

    robot = rs10n()
    ident, valid = campaign(robot, args.n, args.seed)
    if args.breakdown:
        print(f"RS10N, {args.n} measurements: cost of the pieces of ekf and ukf (best of {args.repeat})")
        for name, us in stage_breakdown(robot, ident, args.repeat).items():
            print(f"  {name:<32}{us:>9.1f} µs")
        return
    print(f"RS10N, realistic campaign, {args.n} measurements, sigma 0.01 mm; best of {args.repeat}")
    print(f"{'method':<12}{'time [ms]':>11}{'val. RMS vs truth [mm]':>25}")
    methods = [m for m in ("lse", "ekf-memoir", "ekf", "iekf", "ukf", "lm") if m in available_methods()]
    methods += [m for m in available_methods() if m not in methods]
    for method in methods:
        try:
            seconds, result = best_of(lambda: calibrate(robot, ident, method, rng=0), args.repeat)
        except Exception as exc:  # another helper's method may need options
            print(f"{method:<12}{'failed':>11}   {type(exc).__name__}: {exc}")
            continue
        rms = evaluate(robot, valid, result.estimate)["truth"]["after"]["rms"]
        print(f"{method:<12}{1e3 * seconds:>11.1f}{rms:>25.4f}")

    # --- the same filters with filterpy's classes --------------------------------
    filterpy_ekf, filterpy_ukf = filterpy_filters(robot, ident)
    model = CalibrationModel(robot, ident.joints)
    problem = Problem(model=model, measured=ident.positions, mask=np.ones(24, bool), rng=np.random.default_rng(0))
    evaluator = PoseEvaluator(problem)
    t_ekf, x_ekf = best_of(filterpy_ekf, args.repeat)
    t_ukf, x_ukf = best_of(filterpy_ukf, args.repeat)
    ours_ekf = calibrate(robot, ident, "ekf")
    ours_ukf = calibrate(robot, ident, "ukf", joseph=False)  # filterpy uses (II.38), P - K S K^T
    print()
    print("filterpy on the same problem (same per-pose kinematics):")
    print(f"{'filterpy EKF':<18}{1e3 * t_ekf:>9.1f} ms   max |x - ours| = {np.abs(x_ekf - ours_ekf.estimate).max():.2e}")
    print(f"{'filterpy UKF':<18}{1e3 * t_ukf:>9.1f} ms   max |x - ours| = {np.abs(x_ukf - ours_ukf.estimate).max():.2e}")
    t_lin, _ = best_of(lambda: [evaluator.linearise(k, np.zeros(24)) for k in range(model.n_poses)], args.repeat)
    t_pos, _ = best_of(lambda: [evaluator.positions(k, np.zeros((49, 24))) for k in range(model.n_poses)], args.repeat)
    print(f"kinematics alone: {args.n} one-pose linearisations {1e3 * t_lin:.1f} ms, "
          f"{args.n} batched 49-sigma-point evaluations {1e3 * t_pos:.1f} ms")


if __name__ == "__main__":
    main()
