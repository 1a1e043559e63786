"""Kalman-filter identification: the memoir's EKF and better-posed variants.

The unknown is the (identified part of the) deviation vector ``x`` — static,
so the state equation is a random walk ``x_k = x_{k-1} + u_k`` (III.14) with
``u_k ~ N(0, Q)``, ``Q = 0`` for a truly static state — and each laser-tracker
measurement is one pose::

    z_k = K(X_N + x)_k + v_k,    v_k ~ N(0, R)     (III.15), (III.23)

Methods (all take ``mask`` through :func:`~kincal.calibration.calibrate`):

``ekf-memoir``
    Exactly Chapter III: linear model (III.9) ``Y_k = J_k X + E_k`` with the
    Jacobian at *nominal* and ``Y_k`` the measured minus nominal position;
    ``P0 = Q = 1e-4 I``, ``R = 1e-4 I3`` (both mixing mm and rad); predict
    ``P ← P + Q`` then (III.10)–(III.12), one pass.
``ekf``
    Relinearised at the current estimate, ``h(x) = K(X_N + x) − K(X_N)``,
    per-parameter prior scales (mm vs rad), ``Q = 0`` by default, Joseph form.
``iekf``
    Iterated EKF: Gauss–Newton iterations inside each update, then further
    passes over the data linearised at the previous pass's estimate
    (restarting from the prior, so no measurement counts twice): with
    ``Q = 0`` the passes are Gauss–Newton on the MAP cost.
``ukf``
    Unscented KF (II.24)–(II.38): the 2L+1 sigma points of every update go
    through one batched forward-kinematics call.
"""

from __future__ import annotations

import numpy as np

from kincal.calibration import _common as C
from kincal.calibration import diagnostics as D
from kincal.calibration.base import CalibrationResult, Problem, register_method
from kincal.calibration.spec import DEFAULT_PRIOR_STD, MEMOIR
from kincal.kalman.linear import kf_covariance, kf_gain, kf_update
from kincal.kalman.ukf import memoir_kappa, sigma_points, ukf_update, unscented_weights

__all__ = ["ekf", "ekf_memoir", "iekf", "ukf"]


#: The IEKF has converged when the change still to come, extrapolated from its last two pass steps at
#: their rate (``s_k r / (1 − r)``, ``r = s_k / s_{k−1} < 1/2``: a bound for Gauss–Newton's
#: faster-than-linear convergence), is below this many posterior σ.  Measured (``iekf`` with the
#: default 3 passes against 10, RS10N memoir and realistic, UR5 and UR10 realistic, 4 seeds each, 100
#: poses): the estimate after 3 passes is within 6e-4 posterior σ of the converged one in all 16 cases
#: and the extrapolation bounds that change by 2.7e-2 σ at most, while the last step itself reaches
#: 2.9 σ (UR10) and the former test (step < ``tol`` = 1e-8 prior σ) failed on 13 of the 16
#: (``benchmarks/iekf_convergence.py``).
REMAINING_POSTERIOR_SIGMA = 0.05

_NOT_USED_MEMOIR = {"start": "it linearises at nominal and starts there, as (III.9)",
                    "prior_mean": "its prior is centred at nominal"}
_NOT_USED_FILTER = {"prior_mean": "a Kalman filter's prior is centred at its start"}


def _filter_options(problem, method, start, prior_std, prior_covariance, process_std, process_covariance,
                    measurement_std, measurement_covariance, *, defaults=None):
    """Initial state, P0, Q, the measurement noise and the options record of a Kalman method.

    ``defaults`` (an :class:`~kincal.calibration.spec.IdentificationSpec`)
    gives the prior and process σ when neither form is set (ekf-memoir:
    :data:`~kincal.calibration.spec.MEMOIR`); otherwise
    :data:`~kincal.calibration.spec.DEFAULT_PRIOR_STD` and a static state.
    """
    x = C.initial_state(problem, start)
    prior_default = DEFAULT_PRIOR_STD if defaults is None else defaults.prior_std
    process_default = None if defaults is None else defaults.process_std
    P0 = C.covariance_option(problem, prior_std, prior_covariance, "prior", default=prior_default)
    Q = C.covariance_option(problem, process_std, process_covariance, "process", default=process_default,
                            semidefinite=True)
    noise = C.measurement_noise(problem, measurement_std, measurement_covariance, method=method)
    options = dict(start=start, prior_std=prior_std, prior_covariance=prior_covariance, process_std=process_std,
                   process_covariance=process_covariance, measurement_std=measurement_std,
                   measurement_covariance=measurement_covariance is not None)
    return x, P0, Q, noise, options


def _finish(problem, method, x, P, history, diagnostics, options, noise, jacobian_at=None):
    return C.finish(problem, method, problem.expand(x), C.expand_covariance(problem, P), history,
                    diagnostics, options, at_estimate=jacobian_at is None, noise=noise)


class _Steps:
    """Per-measurement records of a filtering pass, kept in lists and written into the (M, p)
    history once at the end (unidentified entries stay 0)."""

    def __init__(self, problem, n: int):
        self.problem = problem
        self.estimates, self.variances, self.innovations, self.nis = [], [], [], []

    def record(self, k: int, update) -> None:
        """Step k (steps come in order 0, 1, ...): the posterior mean and variances, the innovation and its NIS."""
        self.estimates.append(update.x)
        self.variances.append(update.P.diagonal())
        self.innovations.append(update.innovation)
        self.nis.append(update.nis)

    def finished(self) -> dict:
        """The history dict of the pass."""
        history = C.new_history(self.problem, self.problem.model.n_poses)
        mask = self.problem.mask
        if self.estimates:
            columns = slice(None) if mask.all() else mask  # a plain copy when every parameter is identified
            history["estimate"][:, columns] = self.estimates
            history["variance"][:, columns] = self.variances
            history["innovation"][:] = self.innovations
            history["nis"][:] = self.nis
        return history


@register_method("ekf-memoir", not_used=_NOT_USED_MEMOIR, defaults=MEMOIR)
def ekf_memoir(problem: Problem, prior_std=None, prior_covariance=None, process_std=None, process_covariance=None,
               measurement_std=None, measurement_covariance=None, joseph: bool = False) -> CalibrationResult:
    """The memoir's EKF identification, Chapter III, exactly.

    Random-walk state ``X_{k|k-1} = X_{k-1|k-1}``, ``P_{k|k-1} = P_{k-1|k-1} + Q``;
    measurement model (III.9) ``Y_k = J_k X_k + E_k`` with ``J_k`` the
    identification Jacobian (III.7) at *nominal* and ``Y_k`` the measured minus
    nominal SMR position; gain (III.10), update (III.11), covariance (III.12)
    ``P = (I − K J) P``; one pass over the measurements in file order, from
    nominal (no ``start``).

    Parameters
    ----------
    problem : Problem
    prior_std, prior_covariance : optional
        P0 (see :class:`~kincal.calibration.spec.IdentificationSpec`); default
        :data:`~kincal.calibration.spec.MEMOIR`: σ = 0.01 for every parameter,
        ``P0 = 1e-4 I`` (mm² and rad² mixed, as the memoir).
    process_std, process_covariance : optional
        Q; default σ = 0.01 per step, ``Q = 1e-4 I`` (the memoir's).
    measurement_std : float, array (3,) or per point, optional
        Tracker noise σ [mm], ``R = σ² I3``; default 0.01 mm, the memoir's
        ``R = 1e-4 I3`` (or the dataset's per-point uncertainties).
    measurement_covariance : array (3, 3) or (M, 3, 3), optional
        Full R [mm²].
    joseph : bool
        Use the Joseph form instead of (III.12) (same in exact arithmetic).

    Notes
    -----
    Because ``J_k`` is fixed at nominal this is the linear KF of (III.9); the
    result is the (regularised, forgetting — Q > 0 on a static state)
    linearised least-squares solution, with the linearisation bias of (III.7).
    """
    x, P, Q, noise, options = _filter_options(problem, "ekf-memoir", None, prior_std, prior_covariance, process_std,
                                              process_covariance, measurement_std, measurement_covariance,
                                              defaults=MEMOIR)
    del options["start"]
    options["joseph"] = bool(joseph)
    mask = problem.mask
    n = int(mask.sum())
    M = problem.model.n_poses
    J = problem.model.jacobian()  # (M, 3, p) at nominal
    H_all = J[..., mask]
    Y = problem.residual_at_nominal  # (M, 3)
    steps = _Steps(problem, n)
    with C.PoseEvaluator(problem).kernel():
        for k in range(M):
            P = P + Q
            update = kf_update(x, P, Y[k], H_all[k], noise.at(k), joseph=joseph)
            x, P = update.x, update.P
            steps.record(k, update)
    history = steps.finished()
    diagnostics = D.KalmanDiagnostics(D.FilterConvergence(passes=1, linearisation="nominal"))
    return _finish(problem, "ekf-memoir", x, P, history, diagnostics, options, noise, jacobian_at="nominal")


def _sequential_pass(problem, evaluator, x, P, Q, noise, *, iterations=1, tol=1e-10, scale=None, fixed=None, joseph=True):
    """One filtering pass over every measurement.

    ``fixed`` = (positions (M, 3), jacobian (M, 3, n), x_lin (n,)) linearises
    every pose at the same point (batched); otherwise each update linearises at
    the running estimate and, with ``iterations > 1``, iterates Gauss–Newton on
    the update (the IEKF of Bell & Cathey): ``x_{i+1} = x⁻ + K_i (z − h(x_i) −
    H_i (x⁻ − x_i))`` until the step, scaled by ``scale``, is below ``tol``.
    """
    M = problem.model.n_poses
    z_all = problem.measured
    used = np.zeros(M, dtype=int)
    static = not np.any(Q)  # P + 0 is P: skip the addition (bit for bit the same)
    steps = _Steps(problem, x.size)
    if fixed is None and iterations <= 1:  # the plain EKF: one linearisation at the prior mean per update
        linearise, record, at = evaluator.linearise, steps.record, noise.at
        for k in range(M):
            if not static:
                P = P + Q
            p_k, H_k = linearise(k, x)
            update = kf_update(x, P, z_all[k], H_k, at(k), hx=p_k, joseph=joseph)
            x, P = update.x, update.P
            record(k, update)
        used[:] = 1
        return x, P, steps.finished(), used
    for k in range(M):
        if not static:
            P = P + Q
        R_k = noise.at(k)
        if fixed is not None:
            p_lin, H_lin, x_lin = fixed
            update = kf_update(x, P, z_all[k], H_lin[k], R_k, hx=p_lin[k] + H_lin[k] @ (x - x_lin), joseph=joseph)
            used[k] = 1
        else:
            x_prior = x
            x_i = x
            for i in range(max(1, iterations)):
                p_i, H_i = evaluator.linearise(k, x_i)
                # At the first iteration x_i is x_prior and h(x_i) + H (x_prior − x_i) is h(x_i) exactly.
                hx = p_i if x_i is x_prior else p_i + H_i @ (x_prior - x_i)
                # Only the last iteration's covariance is kept: the others stop at the gain.
                gain = kf_gain(x_prior, P, z_all[k], H_i, R_k, hx=hx)
                step = gain.x - x_i
                x_i = gain.x
                used[k] = i + 1
                # (the array's max method: the same value as np.max, without its dispatch, ~1 µs an iteration)
                if iterations <= 1 or i == iterations - 1 or np.abs(step / scale).max() < tol:
                    break
            update = kf_covariance(gain, P, H_i, R_k, joseph=joseph)
        x, P = update.x, update.P
        steps.record(k, update)
    history = steps.finished()
    return x, P, history, used


_COMMON_DOC = """
    start : array (p,) or dict, optional
        Initial state and centre of the prior [mm, rad] (nominal, 0, by default).
    prior_std : float, dict or array, optional
        Prior σ per parameter [mm or rad]; default
        :data:`~kincal.calibration.spec.DEFAULT_PRIOR_STD` (2 mm, 0.05 rad).
    prior_covariance : float, variances or matrix (p, p) / (n, n), optional
        Full P0 instead (positive definite).
    process_std : float, dict or array, optional
        Random-walk σ per step (default 0: a static state).
    process_covariance : float, variances or matrix, optional
        Full Q instead (positive semi-definite).
    measurement_std : float, array (3,), (M,) or (M, 3), optional
        Tracker noise σ [mm], ``R = σ² I3`` or per axis / per point (default:
        the dataset's per-point uncertainties, else 0.01 mm, the memoir's R).
    measurement_covariance : array (3, 3) or (M, 3, 3), optional
        Full R [mm²] (positive definite).
"""

@register_method("ekf", not_used=_NOT_USED_FILTER)
def ekf(problem: Problem, start=None, prior_std=None, prior_covariance=None, process_std=None,
        process_covariance=None, measurement_std=None, measurement_covariance=None) -> CalibrationResult:
    """Extended Kalman filter relinearised at the current estimate.

    Each update uses ``h(x) = K(X_N + x) − K(X_N)`` and its Jacobian at
    ``X_N + x̂⁻`` (the correct (II.14)–(II.16), Joseph form); one pass.

    Parameters
    ----------
    problem : Problem
    """
    x, P0, Q, noise, options = _filter_options(problem, "ekf", start, prior_std, prior_covariance, process_std,
                                               process_covariance, measurement_std, measurement_covariance)
    evaluator = C.PoseEvaluator(problem)
    with evaluator.kernel():
        x, P, history, used = _sequential_pass(problem, evaluator, x, P0, Q, noise)
    diagnostics = D.KalmanDiagnostics(D.FilterConvergence(passes=1, linearisation="current estimate"))
    return _finish(problem, "ekf", x, P, history, diagnostics, options, noise)


@register_method("iekf", not_used=_NOT_USED_FILTER)
def iekf(problem: Problem, start=None, prior_std=None, prior_covariance=None, process_std=None,
         process_covariance=None, measurement_std=None, measurement_covariance=None, iterations: int = 5, passes: int = 3, tol: float = 1e-8) -> CalibrationResult:
    """Iterated EKF: Gauss–Newton inside each update, then repeated passes.

    Pass 1 is the EKF with up to ``iterations`` Gauss–Newton iterations per
    update (linearising at the updated estimate until the step, in units of
    the prior σ, is below ``tol``).  Each further pass restarts from the prior
    ``(start, P0)`` and filters every measurement again, linearised at the
    previous pass's final estimate (one batched Jacobian for all poses) —
    restarting means no measurement is counted twice; with ``Q = 0`` each pass
    is exactly one Gauss–Newton step on the MAP cost
    ``‖x − start‖²_{P0⁻¹} + Σ_k ‖z_k − p_k(x)‖²_{R⁻¹}``.  Passes stop early when
    the change of the final estimate is below ``tol`` prior σ.  The result is
    flagged converged then, or when the change still to come, extrapolated
    from the last two pass steps, is below :data:`REMAINING_POSTERIOR_SIGMA`
    posterior σ (Gauss–Newton converges faster than linearly: three passes
    usually leave a last step of a posterior σ or so, after which the estimate
    no longer moves).

    Parameters
    ----------
    problem : Problem
    iterations : int
        Gauss–Newton iterations per update in pass 1 (1 = plain EKF).
    passes : int
        Total passes over the data (1 = no relinearised passes).
    tol : float
        Convergence threshold on steps, in prior standard deviations.
    """
    iterations, passes = int(iterations), int(passes)
    if iterations < 1 or passes < 1:
        raise ValueError(f"iekf: iterations and passes must be >= 1, got {iterations}, {passes}")
    if not tol > 0:
        raise ValueError(f"iekf: tol must be positive, got {tol}")
    x_prior, P0, Q, noise, options = _filter_options(problem, "iekf", start, prior_std, prior_covariance,
                                                     process_std, process_covariance, measurement_std,
                                                     measurement_covariance)
    options.update(iterations=iterations, passes=passes, tol=tol)
    scale = np.sqrt(np.diag(P0))
    evaluator = C.PoseEvaluator(problem)
    with evaluator.kernel():
        x, P, history, used = _sequential_pass(problem, evaluator, x_prior, P0, Q, noise, iterations=iterations, tol=tol,
                                               scale=scale)
    pass_estimates = [problem.expand(x)]
    steps = []
    converged = passes == 1
    last_step_posterior = None
    for _ in range(passes - 1):
        x_full = problem.expand(x)
        p_lin, J_lin = problem.model.linearise(x_full)
        with evaluator.kernel():
            x_new, P, history, _ = _sequential_pass(problem, evaluator, x_prior, P0, Q, noise,
                                                    fixed=(p_lin, J_lin[..., problem.mask], x))
        step = float(np.max(np.abs((x_new - x) / scale)))
        steps.append(step)
        last_step_posterior = float(np.max(np.abs(x_new - x) / np.sqrt(np.clip(np.diag(P), 1e-300, None))))
        x = x_new
        pass_estimates.append(problem.expand(x))
        if step < tol:
            converged = True
            break
    if not converged and len(steps) >= 2 and steps[-2] > 0 and steps[-1] / steps[-2] < 0.5:
        rate = steps[-1] / steps[-2]
        converged = last_step_posterior * rate / (1 - rate) < REMAINING_POSTERIOR_SIGMA
    history["pass_estimate"] = np.array(pass_estimates)
    diagnostics = D.KalmanDiagnostics(D.IteratedConvergence(
        passes=len(pass_estimates),
        pass_steps_prior_sigma=tuple(steps),
        last_step_posterior_sigma=last_step_posterior,
        converged=bool(converged),
        update_iterations_mean=float(used.mean()),
        update_iterations_max=int(used.max()),
        linearisation="iterated per update, then previous pass's estimate",
    ))
    return _finish(problem, "iekf", x, P, history, diagnostics, options, noise)


@register_method("ukf", not_used=_NOT_USED_FILTER)
def ukf(problem: Problem, start=None, prior_std=None, prior_covariance=None, process_std=None,
        process_covariance=None, measurement_std=None, measurement_covariance=None, alpha: float = 1.0, beta: float = 2.0, kappa=0.0,
        joseph: bool = True) -> CalibrationResult:
    """Unscented Kalman filter (II.24)–(II.38) on the calibration model.

    Per measurement: predict ``P ← P + Q`` (static state, ``f`` = identity so
    (II.27)–(II.29) reduce to this), redraw the 2L+1 sigma points (II.30)–
    (II.31), push *all of them through one batched forward-kinematics call*
    (II.32), then (II.33)–(II.38).  See :mod:`kincal.kalman.ukf` for the
    weights and for why the Joseph form keeps P positive definite.

    Parameters
    ----------
    problem : Problem
    alpha, beta : float
        Spread (default 1) and distribution (2, Gaussian) parameters.
    kappa : float or "memoir"
        Secondary scaling (default 0); ``"memoir"`` uses ``3 − L``.
    joseph : bool
        Joseph-form covariance update (default) or (II.38).
    """
    x, P0, Q, noise, options = _filter_options(problem, "ukf", start, prior_std, prior_covariance, process_std,
                                               process_covariance, measurement_std, measurement_covariance)
    L = x.size
    kappa_value = memoir_kappa(L) if kappa == "memoir" else float(kappa)
    weights = unscented_weights(L, alpha=float(alpha), beta=float(beta), kappa=kappa_value)
    options.update(alpha=float(alpha), beta=float(beta), kappa=kappa, kappa_value=kappa_value, lambda_=weights.lam,
                   joseph=bool(joseph))
    evaluator = C.PoseEvaluator(problem)
    M = problem.model.n_poses
    P = P0
    static = not np.any(Q)  # P + 0 is P: skip the addition (bit for bit the same)
    steps = _Steps(problem, L)
    with evaluator.kernel():
        for k in range(M):
            if not static:
                P = P + Q
            points = sigma_points(x, P, weights.lam)
            predicted = evaluator.positions(k, points)  # (2L+1, 3), one kinematic call
            update = ukf_update(x, P, problem.measured[k], points, predicted, noise.at(k), weights, joseph=joseph)
            x, P = update.x, update.P
            steps.record(k, update)
    history = steps.finished()
    diagnostics = D.KalmanDiagnostics(D.FilterConvergence(passes=1), weights=D.UnscentedWeights(
        w0_mean=float(weights.mean[0]), w0_covariance=float(weights.covariance[0]),
        wj=float(weights.mean[1]), lam=float(weights.lam)))
    return _finish(problem, "ukf", x, P, history, diagnostics, options, noise)


for _f in (ekf, iekf, ukf):
    _f.__doc__ = _f.__doc__.replace("    problem : Problem\n", "    problem : Problem\n" + _COMMON_DOC.strip("\n").replace("\n    ", "\n    ") + "\n", 1)
