"""Kalman-filter identification: the memoir's EKF and better-posed variants.

The unknown is the identified part of the deviation vector ``x``, a random walk
``x_k = x_{k-1} + u_k`` (III.14), ``u_k ~ N(0, Q)`` (``Q = 0``: static), measured
one pose at a time: ``z_k = K(X_N + x)_k + v_k``, ``v_k ~ N(0, R)`` (III.15), (III.23).
``ekf-memoir`` is Chapter III exactly (linearised at nominal, (III.9)–(III.12));
``ekf`` relinearises at the current estimate; ``iekf`` iterates Gauss–Newton
inside each update, then relinearised passes; ``ukf`` pushes the 2L+1 sigma
points of every update through one batched kinematic call (II.24)–(II.38).
"""

from __future__ import annotations

import contextlib

import numpy as np

from kincal.calibration import diagnostics as D
from kincal.calibration.base import CalibrationResult, Problem, register_method
from kincal.calibration.finish import expand_covariance, finish_result
from kincal.calibration.spec import (DEFAULT_PRIOR_STD, MEMOIR, covariance_option, initial_state, measurement_noise,
                                     options_record)
from kincal.kalman.linear import kf_covariance, kf_gain, kf_update
from kincal.kalman.ukf import memoir_kappa, sigma_points, ukf_update, unscented_weights
from kincal.model.error_model import CalibrationModel
from kincal.model.kinematics import compiled_kernel, point_in_world, positions_and_jacobian, propagate_frames, use_kernel

__all__ = ["PoseEvaluator", "ekf", "ekf_memoir", "iekf", "ukf"]


#: The IEKF has converged when the change still to come, extrapolated from its last two pass steps at their
#: rate (``s_k r / (1 − r)``, ``r = s_k / s_{k−1} < 1/2``), is below this many posterior σ.  After the default
#: 3 passes the estimate is within 6e-4 posterior σ of the converged one on 16 campaigns (RS10N, UR5, UR10;
#: ``benchmarks/iekf_convergence.py``) and the extrapolation bounds that change by 2.7e-2 σ.
REMAINING_POSTERIOR_SIGMA = 0.05

_NOT_USED_MEMOIR = {"start": "it linearises at nominal and starts there, as (III.9)",
                    "prior_mean": "its prior is centred at nominal"}
_NOT_USED_FILTER = {"prior_mean": "a Kalman filter's prior is centred at its start"}


class PoseEvaluator:
    """Per-pose predicted positions and Jacobian columns of the identified entries.

    Sequential filters evaluate one pose at a time at a moving point: for the
    DH-only model this calls the batched kinematics on one pose (a batch of
    one) or the compiled kernel; other groups use cached per-pose models.
    """

    def __init__(self, problem: Problem):
        self.problem, self.model, self.mask = problem, problem.model, problem.mask
        self._dh_only = isinstance(self.model, CalibrationModel) and self.model.groups == ("dh",)
        self._models: dict[int, object] = {}
        self._tool = self.model.robot.tool_point if self._dh_only else None
        self._q_rows = list(self.model.joints)
        self._all = bool(np.all(self.mask))
        # The compiled kernel, decided once per calibration, where it covers the chain.
        self._kernel = compiled_kernel(self.model.robot) if self._dh_only else None
        self._compiled_linearisation = (None if self._kernel is None
                                        else self._kernel.PoseLinearisation(self.model.robot, np.flatnonzero(self.mask)))
        self._x_shape = (int(np.count_nonzero(self.mask)),)

    def kernel(self):
        """Context of the filter's updates: the compiled kernel where it covers the problem, else numpy throughout."""
        return contextlib.nullcontext() if self._kernel is not None else use_kernel("numpy")

    def _pose_model(self, k):
        if k not in self._models:
            self._models[k] = self.model.for_joints(self.model.joints[k : k + 1])
        return self._models[k]

    def linearise(self, k: int, x_identified):
        """Position (3,) [mm] and Jacobian (3, n) at pose k."""
        if self._compiled_linearisation is not None:
            x = np.asarray(x_identified, dtype=float)
            if x.shape == self._x_shape:  # else the numpy path below raises
                return self._compiled_linearisation(self._q_rows[k], x)
        x = np.asarray(x_identified, dtype=float) if self._all else self.problem.expand(x_identified)
        if self._dh_only:
            p, J = positions_and_jacobian(self.model.robot, self.model.joints[k : k + 1], x)
        else:
            p, J = self._pose_model(k).linearise(x)
        return p[0], J[0][:, self.mask]

    def positions(self, k: int, X_identified) -> np.ndarray:
        """Positions (B, 3) [mm] at pose k for a batch (B, n): one kinematic call."""
        X = np.asarray(X_identified, dtype=float) if self._all else self.problem.expand(X_identified)
        if self._kernel is not None and X.ndim == 2:  # the UKF's sigma points in one compiled call
            return self._kernel.positions(self.model.robot, self._q_rows[k][None, :], X, self._tool)[:, 0, :]
        if self._dh_only:
            p = point_in_world(propagate_frames(self.model.robot, self.model.joints[k : k + 1], X), self._tool)
        else:
            p = self._pose_model(k).positions(X)
        return p[..., 0, :]


def _filter_options(problem, method, arguments, *, defaults=None):
    """Initial state, P0, Q, the measurement noise and the options record of a Kalman method from its
    ``arguments`` (``locals()`` on entry).

    ``defaults`` (ekf-memoir: :data:`~kincal.calibration.spec.MEMOIR`) gives the
    prior and process σ when neither form is set; otherwise
    :data:`~kincal.calibration.spec.DEFAULT_PRIOR_STD` and a static state.
    """
    a = arguments
    x = initial_state(problem, a.get("start"))
    P0 = covariance_option(problem, a["prior_std"], a["prior_covariance"], "prior",
                           default=DEFAULT_PRIOR_STD if defaults is None else defaults.prior_std)
    Q = covariance_option(problem, a["process_std"], a["process_covariance"], "process",
                          default=None if defaults is None else defaults.process_std, semidefinite=True)
    noise = measurement_noise(problem, a["measurement_std"], a["measurement_covariance"], method=method)
    return x, P0, Q, noise, options_record(a)


def _finish(problem, method, x, P, history, diagnostics, options, noise, at_estimate=True):
    return finish_result(problem, method, problem.expand(x), expand_covariance(problem, P), history,
                         diagnostics, options, at_estimate=at_estimate, noise=noise)


def _pass(problem, x, P, Q, update):
    """One filtering pass: at each pose k, ``P ← P + Q`` (skipped for a static state: P + 0 is P), then
    ``update(k, x, P) -> KalmanUpdate``.  Returns ``x``, ``P`` and the history: ``estimate``, ``variance``
    (M, p), ``innovation`` (M, 3), ``nis`` (M,)."""
    M, p, mask = problem.model.n_poses, problem.model.n_params, problem.mask
    history = {"estimate": np.zeros((M, p)), "variance": np.zeros((M, p)), "innovation": np.zeros((M, 3)),
               "nis": np.zeros(M)}
    static, records = not np.any(Q), []
    for k in range(M):
        if not static:
            P = P + Q
        step = update(k, x, P)
        x, P = step.x, step.P
        records.append((x, P.diagonal(), step.innovation, step.nis))
    if records:
        columns = slice(None) if mask.all() else mask
        for key, values in zip(("estimate", "variance"), zip(*records)):
            history[key][:, columns] = values
        history["innovation"][:], history["nis"][:] = [r[2] for r in records], [r[3] for r in records]
    return x, P, history


_SPEC_DOC = """start, prior_std, prior_covariance, process_std, process_covariance, measurement_std, measurement_covariance
        The spec fields (:class:`~kincal.calibration.spec.IdentificationSpec`): initial state and prior
        centre [mm, rad] (default nominal), P0 (default σ 2 mm, 0.05 rad), Q (default 0: static), R (default
        the dataset's per-point σ, else 0.01 mm)."""


@register_method("ekf-memoir", not_used=_NOT_USED_MEMOIR, defaults=MEMOIR)
def ekf_memoir(problem: Problem, prior_std=None, prior_covariance=None, process_std=None, process_covariance=None,
               measurement_std=None, measurement_covariance=None, joseph: bool = False) -> CalibrationResult:
    """The memoir's EKF identification, Chapter III, exactly.

    Random walk ``P_{k|k-1} = P_{k-1|k-1} + Q``; measurement model (III.9)
    ``Y_k = J_k X_k + E_k`` with ``J_k`` the identification Jacobian (III.7) at
    *nominal* and ``Y_k`` the measured minus nominal SMR position; gain
    (III.10), update (III.11), covariance (III.12) ``P = (I − K J) P``; one
    pass in file order, from nominal.  This is the linear KF of (III.9): a
    regularised, forgetting (Q > 0) linearised least-squares solution.

    Parameters
    ----------
    problem : Problem
    prior_std, prior_covariance, process_std, process_covariance, measurement_std, measurement_covariance
        The spec fields; defaults :data:`~kincal.calibration.spec.MEMOIR`:
        ``P0 = Q = 1e-4 I`` (mm² and rad² mixed, as the memoir), ``R = 1e-4 I3``.
    joseph : bool
        Use the Joseph form instead of (III.12) (same in exact arithmetic).
    """
    x, P, Q, noise, options = _filter_options(problem, "ekf-memoir", locals(), defaults=MEMOIR)
    H_all = problem.model.jacobian()[..., problem.mask]  # (M, 3, n) at nominal
    Y = problem.residual_at_nominal  # (M, 3)
    with PoseEvaluator(problem).kernel():
        x, P, history = _pass(problem, x, P, Q, lambda k, x, P: kf_update(x, P, Y[k], H_all[k], noise.at(k),
                                                                          joseph=joseph))
    diagnostics = D.KalmanDiagnostics(D.FilterConvergence(passes=1, linearisation="nominal"))
    return _finish(problem, "ekf-memoir", x, P, history, diagnostics, options, noise, at_estimate=False)


def _iterated_update(evaluator, k, x, P, z, R_k, iterations, tol, scale, joseph):
    """Update k of the IEKF (Bell & Cathey): Gauss–Newton ``x_{i+1} = x⁻ + K_i (z − h(x_i) − H_i (x⁻ − x_i))``.

    Stops after ``iterations`` or when the step, in units of ``scale``, is below ``tol``; only the last
    iteration's covariance is formed.  Returns the update and the iterations used.
    """
    x_i = x
    for i in range(iterations):
        p_i, H_i = evaluator.linearise(k, x_i)
        hx = p_i if x_i is x else p_i + H_i @ (x - x_i)  # at i = 0, h(x_i) exactly
        gain = kf_gain(x, P, z, H_i, R_k, hx=hx)
        step = gain.x - x_i
        x_i = gain.x
        if iterations <= 1 or i == iterations - 1 or np.abs(step / scale).max() < tol:
            break
    return kf_covariance(gain, P, H_i, R_k, joseph=joseph), i + 1


def _sequential_pass(problem, evaluator, x, P, Q, noise, *, iterations=1, tol=1e-10, scale=None, fixed=None,
                     joseph=True):
    """One filtering pass over every measurement: ``(x, P, history, iterations used per update (M,))``.

    ``fixed = (positions (M, 3), jacobian (M, 3, n), x_lin (n,))`` linearises
    every pose at one point; otherwise each update linearises at the running
    estimate, iterated with ``iterations > 1`` (:func:`_iterated_update`).
    """
    z_all = problem.measured
    used = np.ones(problem.model.n_poses, dtype=int)

    def update(k, x, P):
        if fixed is not None:
            p_lin, H_lin, x_lin = fixed
            return kf_update(x, P, z_all[k], H_lin[k], noise.at(k), hx=p_lin[k] + H_lin[k] @ (x - x_lin),
                             joseph=joseph)
        if iterations <= 1:  # the plain EKF: one linearisation at the prior mean
            p_k, H_k = evaluator.linearise(k, x)
            return kf_update(x, P, z_all[k], H_k, noise.at(k), hx=p_k, joseph=joseph)
        step, used[k] = _iterated_update(evaluator, k, x, P, z_all[k], noise.at(k), iterations, tol, scale, joseph)
        return step

    return (*_pass(problem, x, P, Q, update), used)


@register_method("ekf", not_used=_NOT_USED_FILTER)
def ekf(problem: Problem, start=None, prior_std=None, prior_covariance=None, process_std=None,
        process_covariance=None, measurement_std=None, measurement_covariance=None) -> CalibrationResult:
    """Extended Kalman filter relinearised at the current estimate, one pass.

    Each update uses ``h(x) = K(X_N + x) − K(X_N)`` and its Jacobian at
    ``X_N + x̂⁻`` (the correct (II.14)–(II.16), Joseph form).

    Parameters
    ----------
    problem : Problem
    {spec}
    """
    x, P0, Q, noise, options = _filter_options(problem, "ekf", locals())
    evaluator = PoseEvaluator(problem)
    with evaluator.kernel():
        x, P, history, _ = _sequential_pass(problem, evaluator, x, P0, Q, noise)
    diagnostics = D.KalmanDiagnostics(D.FilterConvergence(passes=1, linearisation="current estimate"))
    return _finish(problem, "ekf", x, P, history, diagnostics, options, noise)


@register_method("iekf", not_used=_NOT_USED_FILTER)
def iekf(problem: Problem, start=None, prior_std=None, prior_covariance=None, process_std=None,
         process_covariance=None, measurement_std=None, measurement_covariance=None, iterations: int = 5,
         passes: int = 3, tol: float = 1e-8) -> CalibrationResult:
    """Iterated EKF: Gauss–Newton inside each update, then repeated passes.

    Pass 1 is the EKF with up to ``iterations`` Gauss–Newton iterations per
    update (until the step is below ``tol`` prior σ).  Each further pass
    restarts from the prior ``(start, P0)`` and filters every measurement
    again, linearised at the previous pass's estimate, so no measurement counts
    twice; with ``Q = 0`` each pass is one Gauss–Newton step on the MAP cost
    ``‖x − start‖²_{P0⁻¹} + Σ_k ‖z_k − p_k(x)‖²_{R⁻¹}``.  Passes stop when the
    change is below ``tol`` prior σ; the result is flagged converged then, or
    when the change still to come, extrapolated from the last two pass steps,
    is below :data:`REMAINING_POSTERIOR_SIGMA` posterior σ.

    Parameters
    ----------
    problem : Problem
    {spec}
    iterations : int
        Gauss–Newton iterations per update in pass 1 (1 = plain EKF).
    passes : int
        Total passes over the data (1 = no relinearised passes).
    tol : float
        Convergence threshold on steps, in prior standard deviations.
    """
    x_prior, P0, Q, noise, options = _filter_options(problem, "iekf", locals())  # the ranges: check_options
    iterations, passes = int(iterations), int(passes)
    options.update(iterations=iterations, passes=passes)
    scale = np.sqrt(np.diag(P0))
    evaluator = PoseEvaluator(problem)
    with evaluator.kernel():
        x, P, history, used = _sequential_pass(problem, evaluator, x_prior, P0, Q, noise, iterations=iterations,
                                               tol=tol, scale=scale)
    pass_estimates, steps = [problem.expand(x)], []
    converged = passes == 1
    last_step_posterior = None
    for _ in range(passes - 1):
        p_lin, J_lin = problem.model.linearise(problem.expand(x))
        with evaluator.kernel():
            x_new, P, history, _ = _sequential_pass(problem, evaluator, x_prior, P0, Q, noise,
                                                    fixed=(p_lin, J_lin[..., problem.mask], x))
        steps.append(float(np.max(np.abs((x_new - x) / scale))))
        last_step_posterior = float(np.max(np.abs(x_new - x) / np.sqrt(np.clip(np.diag(P), 1e-300, None))))
        x = x_new
        pass_estimates.append(problem.expand(x))
        if steps[-1] < tol:
            converged = True
            break
    if not converged and len(steps) >= 2 and steps[-2] > 0 and steps[-1] / steps[-2] < 0.5:
        rate = steps[-1] / steps[-2]
        converged = last_step_posterior * rate / (1 - rate) < REMAINING_POSTERIOR_SIGMA
    history["pass_estimate"] = np.array(pass_estimates)
    diagnostics = D.KalmanDiagnostics(D.IteratedConvergence(
        passes=len(pass_estimates), pass_steps_prior_sigma=tuple(steps), last_step_posterior_sigma=last_step_posterior,
        converged=bool(converged), update_iterations_mean=float(used.mean()), update_iterations_max=int(used.max())))
    return _finish(problem, "iekf", x, P, history, diagnostics, options, noise)


@register_method("ukf", not_used=_NOT_USED_FILTER)
def ukf(problem: Problem, start=None, prior_std=None, prior_covariance=None, process_std=None,
        process_covariance=None, measurement_std=None, measurement_covariance=None, alpha: float = 1.0,
        beta: float = 2.0, kappa=0.0, joseph: bool = True) -> CalibrationResult:
    """Unscented Kalman filter (II.24)–(II.38) on the calibration model.

    Per measurement: predict ``P ← P + Q`` (static state: (II.27)–(II.29)
    reduce to this), redraw the 2L+1 sigma points (II.30)–(II.31), push all of
    them through one batched forward-kinematics call (II.32), then
    (II.33)–(II.38) (:mod:`kincal.kalman.ukf`).

    Parameters
    ----------
    problem : Problem
    {spec}
    alpha, beta : float
        Spread (default 1) and distribution (2, Gaussian) parameters.
    kappa : float or "memoir"
        Secondary scaling (default 0); ``"memoir"`` uses ``3 − L``.
    joseph : bool
        Joseph-form covariance update (default) or (II.38).
    """
    x, P, Q, noise, options = _filter_options(problem, "ukf", locals())
    L = x.size
    kappa_value = memoir_kappa(L) if kappa == "memoir" else float(kappa)
    weights = unscented_weights(L, alpha=float(alpha), beta=float(beta), kappa=kappa_value)
    options.update(alpha=float(alpha), beta=float(beta), kappa_value=kappa_value, lambda_=weights.lam,
                   joseph=options.pop("joseph"))
    evaluator = PoseEvaluator(problem)

    def update(k, x, P):
        points = sigma_points(x, P, weights.lam)
        predicted = evaluator.positions(k, points)  # (2L+1, 3), one kinematic call
        return ukf_update(x, P, problem.measured[k], points, predicted, noise.at(k), weights, joseph=joseph)

    with evaluator.kernel():
        x, P, history = _pass(problem, x, P, Q, update)
    diagnostics = D.KalmanDiagnostics(D.FilterConvergence(passes=1), weights=D.UnscentedWeights(
        w0_mean=float(weights.mean[0]), w0_covariance=float(weights.covariance[0]),
        wj=float(weights.mean[1]), lam=float(weights.lam)))
    return _finish(problem, "ukf", x, P, history, diagnostics, options, noise)


for _method in (ekf, iekf, ukf):
    _method.__doc__ = _method.__doc__.replace("{spec}", _SPEC_DOC)
