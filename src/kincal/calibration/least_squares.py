"""Least-squares baselines: linear LSE at nominal (III.7) and Levenberg–Marquardt.

``lse``
    The linearised problem (III.7)/(III.9) stacked over all poses,
    ``J(0) x ≈ y − K(X_N)``, solved in one shot by SVD on unit-norm columns (mm
    and rad are not comparable): for a rank-deficient Jacobian the minimum-norm
    solution in the scaled metric (``d2`` and ``d3`` share their sum equally).
``lm``
    ``min Σ_k ‖R^{-1/2} (K(X_N + x)_k − y_k)‖²`` with :func:`scipy.optimize.least_squares`
    and the analytic Jacobian: MINPACK LM, or TRF for a robust loss (``f_scale`` in
    noise σ).  The search is restricted to the identifiable subspace at the start
    (column-scaled SVD), so structural null directions (``d2 − d3``) stay at their
    start instead of drifting once the deviations make them weakly identifiable.
    Covariance ``σ² (JᵀJ)⁺`` at the solution, ``σ²`` from the residuals
    (``RSS / (3M − rank)``) unless ``sigma="known"``.
"""

from __future__ import annotations

import numpy as np
import scipy.optimize

from kincal.analysis import identifiability
from kincal.calibration import diagnostics as D
from kincal.calibration.base import CalibrationResult, Problem, register_method
from kincal.calibration.finish import expand_covariance, finish_result
from kincal.calibration.spec import initial_state, measurement_noise, options_record

__all__ = ["lse", "lm"]


def _variance_factor(residual_whitened, dof: int, sigma: str) -> float:
    """``RSS / dof`` of the whitened residuals with ``sigma="estimate"`` (and dof > 0), else 1."""
    return float(np.sum(residual_whitened**2) / dof) if (sigma == "estimate" and dof > 0) else 1.0


#: Why least squares does not use the prior and process-noise fields.
_NO_PRIOR = {**dict.fromkeys(("prior_mean", "prior_std", "prior_covariance"), "least squares has no prior"),
             **dict.fromkeys(("process_std", "process_covariance"), "least squares has no process noise")}


@register_method("lse", not_used={"start": "it linearises at nominal (III.7)", **_NO_PRIOR})
def lse(problem: Problem, measurement_std=None, measurement_covariance=None,
        sigma: str = "estimate", rtol: float = identifiability.DEFAULT_RTOL) -> CalibrationResult:
    """Linear least squares on the stacked Jacobian at nominal (III.7).

    Parameters
    ----------
    problem : Problem
    measurement_std, measurement_covariance : optional
        The noise fields (:class:`~kincal.calibration.spec.IdentificationSpec`): the weights and, with
        ``sigma="known"``, the covariance scale.
    sigma : {"estimate", "known"}
        Scale the covariance by the residual variance factor, or trust R.
    rtol : float
        Relative singular-value cut-off (scaled Jacobian) for the minimum-norm solve.
    """
    options = options_record(locals())  # sigma's words: check_options
    noise = measurement_noise(problem, measurement_std, measurement_covariance, method="lse")
    J = problem.model.jacobian()[..., problem.mask]  # (M, 3, n) at nominal
    Jw = identifiability.stack(noise.whiten(J))
    yw = noise.whiten(problem.residual_at_nominal).ravel()
    info = identifiability.analyse(Jw, [str(i) for i in range(Jw.shape[1])], rtol=rtol)
    y_scaled, *_ = np.linalg.lstsq(Jw * info.scale, yw, rcond=rtol)
    x = info.scale * y_scaled
    residual = yw - Jw @ x
    rank = identifiability.analyse(J, [str(i) for i in range(J.shape[-1])], rtol=rtol).rank
    factor = _variance_factor(residual, 3 * problem.model.n_poses - rank, sigma)
    cov = factor * identifiability.pinv_covariance(Jw, rtol)[0]  # σ² (JᵀR⁻¹J)⁺
    history = {"estimate": problem.expand(x)[None, :]}
    diagnostics = D.LeastSquaresDiagnostics(
        convergence=D.LinearSolveConvergence(),
        residual_rms_mm=float(np.sqrt(np.mean(np.sum((problem.residual_at_nominal - (J @ x)) ** 2, axis=-1)))),
        variance_factor=factor)
    policy = "the minimum-norm solution sets them to zero (scaled metric)"
    return finish_result(problem, "lse", problem.expand(x), expand_covariance(problem, cov), history, diagnostics,
                    options, at_estimate=False, noise=noise, deficiency_policy=policy)


@register_method("lm", not_used=_NO_PRIOR)
def lm(problem: Problem, start=None, measurement_std=None, measurement_covariance=None,
       loss: str = "linear", f_scale: float = 1.0, solver: str = "auto", sigma: str = "estimate",
       max_nfev: int | None = None, xtol: float = 1e-12, ftol: float = 1e-12, gtol: float = 1e-12,
       min_norm: bool = True, rtol: float = identifiability.DEFAULT_RTOL) -> CalibrationResult:
    """Levenberg–Marquardt nonlinear least squares, the industrial baseline.

    Parameters
    ----------
    problem : Problem
    start : array (p,) or dict, optional
        Starting point [mm, rad] (nominal by default).
    measurement_std, measurement_covariance
        Noise model: residuals are whitened by ``R^{-1/2}``.
    loss : {"linear", "soft_l1", "huber", "cauchy", "arctan"}
        Robust loss on the whitened residuals; ``f_scale`` is its soft
        threshold in noise standard deviations.
    solver : {"auto", "lm", "trf"}
        ``"auto"``: MINPACK LM for the linear loss, TRF for robust losses
        (MINPACK has no robust loss).
    sigma : {"estimate", "known"}
        Covariance scaled by the residual variance factor, or R trusted.
    max_nfev, xtol, ftol, gtol
        Passed to :func:`scipy.optimize.least_squares`.
    min_norm : bool
        Search only the identifiable subspace of the Jacobian at the start
        point (structural null directions stay at ``start``: the minimum-norm
        solution from nominal); ``False`` searches all parameters.
    rtol : float
        Rank tolerance (scaled Jacobian).
    """
    options = options_record(locals())  # the words of loss, solver and sigma, f_scale > 0: check_options
    if solver == "lm" and loss != "linear":
        raise ValueError(f"lm: MINPACK Levenberg-Marquardt has no robust loss; use solver='trf' with loss={loss!r}")
    noise = measurement_noise(problem, measurement_std, measurement_covariance, method="lm")
    x_start = initial_state(problem, start)
    chosen = options["solver"] = ("lm" if loss == "linear" else "trf") if solver == "auto" else solver
    model, mask = problem.model, problem.mask
    iterates = []

    # x = x_start + B y, B spanning the identifiable subspace at the start (column-scaled): else LM wanders
    # along d2 - d3 (condition ~1e7 with a small alpha2 deviation) to d2 = -d3 = tens of metres.
    J_start = model.jacobian(problem.expand(x_start))[..., mask]
    info0 = identifiability.analyse(J_start, [str(i) for i in range(J_start.shape[-1])], rtol=rtol)
    if min_norm:
        B = info0.scale[:, None] * info0.identifiable_basis.T  # (n, r)
    else:
        B = np.diag(info0.scale)

    def full(y):
        return problem.expand(x_start + B @ y)

    def residual(y):
        return noise.whiten(model.positions(full(y)) - problem.measured).ravel()

    def jacobian(y):
        iterates.append(full(y))
        return identifiability.stack(noise.whiten(model.jacobian(full(y))[..., mask])) @ B

    kwargs = dict(jac=jacobian, method=chosen, xtol=xtol, ftol=ftol, gtol=gtol)
    if chosen != "lm":
        kwargs.update(loss=loss, f_scale=f_scale)
    if max_nfev is not None:
        kwargs["max_nfev"] = int(max_nfev)
    solution = scipy.optimize.least_squares(residual, np.zeros(B.shape[1]), **kwargs)
    x = x_start + B @ solution.x
    J_sol = model.jacobian(problem.expand(x))[..., mask]
    r = residual(solution.x)
    Jy = identifiability.stack(noise.whiten(J_sol)) @ B
    cov_y, rank = identifiability.pinv_covariance(Jy, rtol)
    factor = _variance_factor(r, 3 * problem.model.n_poses - rank, sigma)
    cov = factor * (B @ cov_y @ B.T)
    history = {"estimate": np.array(iterates) if iterates else problem.expand(x)[None, :]}
    diagnostics = D.LeastSquaresDiagnostics(
        convergence=D.SolverConvergence(
            converged=bool(solution.success), status=int(solution.status), message=str(solution.message),
            nfev=int(solution.nfev), njev=int(solution.njev) if solution.njev is not None else None,
            iterations=len(iterates), cost=float(solution.cost), optimality=float(solution.optimality)),
        residual_rms_mm=float(np.sqrt(np.mean(np.sum((model.positions(problem.expand(x)) - problem.measured) ** 2, -1)))),
        variance_factor=factor, search_dimension=int(B.shape[1]))
    policy = ("they are kept at the starting point (search restricted to the identifiable subspace)"
              if min_norm else "left where the solver put them")
    return finish_result(problem, "lm", problem.expand(x), expand_covariance(problem, cov), history, diagnostics, options,
                    noise=noise, deficiency_policy=policy)
