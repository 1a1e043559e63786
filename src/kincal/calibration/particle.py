"""Particle identification: ``"pf-memoir"`` (the memoir's particle filter, (III.14)–(III.22), which collapses
on a static vector), ``"smc"`` (a tempered SMC sampler of the static posterior from the Laplace approximation,
:mod:`kincal.particles.smc`) and ``"ekf+pf"`` (the memoir's pipeline: an EKF method, then a particle method
started from its result).

Every result carries the posterior mean, covariance and equal-tailed credible
intervals (``diagnostics.family.credible_interval``, arrays (p,) in parameter
order).  Particles live in the identified subspace (``problem.mask``) [mm, rad].
"""

from __future__ import annotations

import dataclasses

import numpy as np

from kincal.calibration import diagnostics as D
from kincal.calibration.base import (CalibrationResult, Problem, call_method, check_particle_memory, method_function,
                                    method_options, register_method, resolve_options, unknown_option_message)
from kincal.calibration.finish import expand_covariance, finish_result
from kincal.calibration.spec import (DEFAULT_PRIOR_STD, MEMOIR, SPEC_FIELDS, IdentificationSpec, MeasurementNoise,
                                     covariance_option, initial_state, measurement_noise, options_record)
from kincal.errors import InputError
from kincal.model.kinematics import DEFAULT_CHUNK
from kincal.particles.cloud import Gaussian, summarize_cloud
from kincal.particles.filter import bootstrap_filter
from kincal.particles.laplace import laplace_approximation
from kincal.particles.likelihood import PositionLikelihood
from kincal.particles.smc import smc_sampler

__all__ = ["CalibrationTarget", "default_prior", "ekf_pf", "pf_memoir", "smc"]


class CalibrationTarget:
    """Log-likelihood of the measurements for clouds of identified parameters (N, n) [mm, rad].

    Parameters
    ----------
    problem : Problem
    likelihood : PositionLikelihood
        Noise model of the position residuals.
    chunk : int
        Largest number of (particle x pose) evaluations per numpy pass.
    noise : MeasurementNoise, optional
        Per-point noise: residuals are whitened point by point and ``likelihood``
        evaluated with a unit covariance (``log p(r | R_k) = log p(L_k⁻¹ r | I) − ½ log |R_k|``).
    """

    def __init__(self, problem: Problem, likelihood: PositionLikelihood, *, chunk: int = DEFAULT_CHUNK,
                 noise: MeasurementNoise | None = None):
        self.problem, self.likelihood, self.chunk = problem, likelihood, int(chunk)
        self._pose_models: dict[int, object] = {}
        self._whiteners = None
        if noise is not None and noise.per_point:
            self._whiteners = noise.whitener  # (M, 3, 3)
            self._half_log_det = np.sum(np.log(np.diagonal(noise.cholesky, axis1=-2, axis2=-1)), axis=-1)  # (M,)

    @classmethod
    def from_noise(cls, problem: Problem, noise: MeasurementNoise, likelihood="gaussian", dof=4.0,
                   outlier_fraction=0.05, outlier_scale=100.0) -> "CalibrationTarget":
        """The target of a method's noise fields and ``likelihood`` option (:class:`PositionLikelihood` kinds)."""
        model = PositionLikelihood(kind=likelihood, cov=np.eye(3) if noise.per_point else noise.covariance, dof=dof,
                                   outlier_fraction=outlier_fraction, outlier_scale=outlier_scale)
        return cls(problem, model, noise=noise)

    @property
    def n_poses(self) -> int:
        return self.problem.model.n_poses

    def log_likelihood_at(self, k: int, x_identified) -> np.ndarray:
        """``log p(y_k | X^i)`` of measurement k for every particle, shape (N,) (log of (III.20))."""
        k = int(k)
        if k not in self._pose_models:
            self._pose_models[k] = self.problem.model.for_joints(self.problem.model.joints[k : k + 1])
        residual = self.problem.measured[k] - self._pose_models[k].positions(self.problem.expand(x_identified))[..., 0, :]
        if self._whiteners is None:
            return self.likelihood(residual)
        return self.likelihood(residual @ self._whiteners[k].T) - self._half_log_det[k]

    def linearise(self, x_identified) -> tuple[np.ndarray, np.ndarray]:
        """Predicted positions (M, 3) [mm] and Jacobian (M, 3, n) at one identified vector."""
        positions, jacobian = self.problem.model.linearise(self.problem.expand(x_identified))
        return positions, jacobian[..., self.problem.mask]

    def log_likelihood(self, x_identified) -> np.ndarray:
        """``Σ_k log p(y_k | X^i)`` over all measurements, shape (N,); chunked over particles."""
        x = np.atleast_2d(np.asarray(x_identified, dtype=float))
        n = x.shape[0]
        per_chunk = max(1, self.chunk // self.n_poses)
        out = np.empty(n)
        for start in range(0, n, per_chunk):
            stop = min(start + per_chunk, n)
            residual = self.problem.measured - self.problem.model.positions(self.problem.expand(x[start:stop]))
            if self._whiteners is None:
                out[start:stop] = self.likelihood(residual).sum(axis=-1)
            else:
                whitened = np.einsum("mij,nmj->nmi", self._whiteners, residual)
                out[start:stop] = self.likelihood(whitened).sum(axis=-1) - self._half_log_det.sum()
        return out


def default_prior(problem: Problem) -> Gaussian:
    """N(0, diag(DEFAULT_PRIOR_STD by unit)²) on the identified parameters [mm, rad]."""
    return Gaussian(np.zeros(int(problem.mask.sum())), _prior_covariance(problem, None, None))


def _prior_covariance(problem: Problem, prior_std, prior_covariance) -> np.ndarray:
    """The prior covariance of the identified entries (n, n), default diag(DEFAULT_PRIOR_STD)²."""
    return covariance_option(problem, prior_std, prior_covariance, "prior", default=DEFAULT_PRIOR_STD,
                             semidefinite=True)


def _result(problem: Problem, method: str, particles, weights, *, credible_level, history, diagnostics, options,
            noise, warnings=()) -> CalibrationResult:
    """The result of a weighted cloud: its mean, covariance and credible intervals added to the family part."""
    summary = summarize_cloud(particles, weights, credible_level=credible_level)
    interval = D.CredibleInterval(level=float(summary["level"]), lower=problem.expand(summary["lower"]),
                                  median=problem.expand(summary["median"]), upper=problem.expand(summary["upper"]))
    diagnostics = dataclasses.replace(diagnostics, credible_interval=interval, final_ess=float(summary["ess"]),
                                      n_particles=int(particles.shape[0]))
    return finish_result(problem, method, problem.expand(summary["mean"]), expand_covariance(problem, summary["cov"]),
                         history, diagnostics, options, noise=noise, warnings=warnings,
                         deficiency_policy="the particles keep their prior spread along them")


def _setup(method: str, problem: Problem, arguments: dict):
    """The memory check, the measurement noise, the options record and the target of a particle method
    from its ``arguments`` (``locals()`` on entry)."""
    check_particle_memory(method, arguments["n_particles"], int(problem.mask.sum()))
    noise = measurement_noise(problem, arguments["measurement_std"], arguments["measurement_covariance"],
                              method=method)
    options = options_record(arguments)
    target = CalibrationTarget.from_noise(problem, noise, arguments["likelihood"], arguments["dof"],
                                          arguments["outlier_fraction"], arguments["outlier_scale"])
    return noise, options, target


_NOISE_DOC = """measurement_std : float, array (3,), (M,) or (M, 3), optional
        Tracker noise σ [mm] (the Gaussian σ, the Student-t scale or the inlier σ), per axis or per point;
        default: the dataset's per-point uncertainties, else 0.01 mm (the memoir's ``R = 1e-4 I3``).
    measurement_covariance : array (3, 3) or (M, 3, 3), optional
        Full R [mm²].
    likelihood : {"gaussian", "student-t", "outliers"}
        Noise model (the memoir: Gaussian).
    dof, outlier_fraction, outlier_scale : float
        Student-t degrees of freedom; outlier mixing fraction and σ multiplier."""


@register_method("pf-memoir", defaults=IdentificationSpec(process_std=MEMOIR.process_std),
                 not_used={"prior_mean": "its initial cloud is centred at start"})
def pf_memoir(problem: Problem, *, n_particles: int = 1000, start=None, prior_std=None, prior_covariance=None,
              initial_scale: float = 1.0, process_std=None, process_covariance=None, measurement_std=None,
              measurement_covariance=None, resampling: str = "systematic", resample_threshold: float = 1.0,
              collapse_fraction: float = 0.01, credible_level: float = 0.95, likelihood: str = "gaussian",
              dof: float = 4.0, outlier_fraction: float = 0.05, outlier_scale: float = 100.0) -> CalibrationResult:
    """The memoir's particle filter over the measurements, (III.14)–(III.22) (:func:`kincal.particles.bootstrap_filter`),
    from ``X_0^i ~ N(start, initial_scale² · P0)``, weighting by the residual ``y_k − K(X_N + X_k^i)`` (III.19).

    Parameters
    ----------
    problem : Problem
    n_particles : int
        N (the memoir does not give it).
    start : array (p,) or (n,), or dict, optional
        Centre of the initial cloud (an EKF estimate in the memoir); default 0.
    prior_std, prior_covariance : optional
        Spread P0 of the initial cloud; default
        :data:`~kincal.calibration.spec.DEFAULT_PRIOR_STD` (2 mm, 0.05 rad).
    initial_scale : float
        Multiplies the initial standard deviations.
    process_std, process_covariance : optional
        The random walk ``U_k`` per step [mm, rad]; default σ = 0.01 (the
        memoir's EKF Q = 1e-4 I).  0: a static filter.
    {noise}
    resampling : {"systematic", "stratified", "multinomial", "residual"}
    resample_threshold : float in [0, 1]
        Resample when ESS ≤ threshold · N (1: every step, as the memoir).
    collapse_fraction : float
        Collapse warning when at most this fraction of N distinct particles survive.
    credible_level : float
        Level of the equal-tailed credible intervals.

    Returns
    -------
    CalibrationResult
        ``history``: ``estimate`` and ``variance`` (M, p), ``ess``,
        ``n_distinct``, ``resampled`` (M,); ``diagnostics.family`` a
        :class:`~kincal.calibration.diagnostics.ParticleFilterDiagnostics`.
    """
    noise, options, target = _setup("pf-memoir", problem, locals())
    mean = initial_state(problem, start)
    cov = _prior_covariance(problem, prior_std, prior_covariance) * float(initial_scale) ** 2
    cloud = Gaussian(mean, cov).sample(int(n_particles), problem.rng)
    process = covariance_option(problem, process_std, process_covariance, "process", default=MEMOIR.process_std,
                                semidefinite=True)
    run = bootstrap_filter(target.log_likelihood_at, target.n_poses, cloud, problem.rng, process_cov=process,
                           resampling=resampling, resample_threshold=resample_threshold,
                           collapse_fraction=collapse_fraction, warn=True)
    steps = run.collapsed_steps
    history = {"estimate": problem.expand(run.mean), "variance": problem.expand(run.variance), "ess": run.ess,
               "n_distinct": run.n_distinct, "resampled": run.resampled}
    diagnostics = D.ParticleFilterDiagnostics(
        collapsed=bool(run.collapsed), n_collapsed_steps=int(steps.size),
        first_collapse_step=int(steps[0]) if steps.size else None, collapse_threshold=int(run.collapse_threshold),
        min_distinct=int(run.n_distinct.min()), final_distinct=int(run.n_distinct[-1]),
        median_ess=float(np.median(run.ess)), log_evidence=float(run.log_evidence),
        likelihood=D.LikelihoodDescription(**target.likelihood.describe()))
    method_warnings = [f"particle cloud collapsed at {steps.size} of {target.n_poses} steps"] if run.collapsed else []
    return _result(problem, "pf-memoir", run.particles, run.weights, credible_level=credible_level, history=history,
                   diagnostics=diagnostics, options=options, noise=noise, warnings=method_warnings)


def _smc_start(problem, target, prior, start, reference_covariance, initial_scale, initialisation):
    """The reference q0, the prior's log-density (None: q0 is the prior), the independent-move proposal and the
    Laplace fit (or None) of an SMC run."""
    x_start = initial_state(problem, start, default=prior.mean)
    if initialisation == "laplace":
        laplace = laplace_approximation(target.linearise, problem.measured, target.likelihood, prior, x_start)
        reference = Gaussian(laplace.mode, laplace.gaussian.cov * float(initial_scale) ** 2)
        return reference, prior.logpdf, laplace.gaussian, laplace
    if start is None and reference_covariance is None and float(initial_scale) == 1.0:
        return prior, None, None, None
    cov = covariance_option(problem, None, reference_covariance, "reference", semidefinite=True,
                            default_matrix=prior.cov)
    return Gaussian(x_start, cov * float(initial_scale) ** 2), prior.logpdf, None, None


def _nanmean(values):
    values = np.asarray(values, dtype=float)
    return float(np.nanmean(values)) if np.any(np.isfinite(values)) else None


@register_method("smc", not_used={
    "process_std": "it samples the static posterior", "process_covariance": "it samples the static posterior"})
def smc(problem: Problem, *, n_particles: int = 1000, prior_mean=None, prior_std=None, prior_covariance=None,
        start=None, reference_covariance=None, initial_scale: float = 1.0, measurement_std=None,
        measurement_covariance=None, likelihood: str = "gaussian", dof: float = 4.0, outlier_fraction: float = 0.05,
        outlier_scale: float = 100.0, target_ess: float = 0.5, n_moves: int = 1, max_moves: int = 50,
        move_correlation: float = 0.1, kernel: str = "mixed", resampling: str = "systematic", max_steps: int = 500,
        credible_level: float = 0.95, initialisation: str = "laplace") -> CalibrationResult:
    """Posterior of the static deviations by tempered SMC (:mod:`kincal.particles.smc`).

    Target ``p(x) Π_k p(y_k | x)``, prior ``N(prior_mean, P0)``.  The
    particles start from the reference q0 and follow the bridge
    ``q0^{1−λ} (p L)^λ`` to λ = 1 with adaptive steps and Metropolis moves:
    the data are used once, the parameter stays static, the cloud diverse.

    Parameters
    ----------
    problem : Problem
    n_particles : int
    prior_mean, prior_std, prior_covariance : optional
        Prior on the identified deviations; default ``N(0, diag(DEFAULT_PRIOR_STD)²)`` (2 mm, 0.05 rad).
    start : array (p,) or (n,), or dict, optional
        Where the Laplace start's Gauss–Newton search begins, or the centre of
        q0 (``initialisation="reference"``); default ``prior_mean``.
    reference_covariance : scalar, variances or matrix, optional
        Covariance of q0 with ``initialisation="reference"`` (default the prior's).
    initial_scale : float
        Multiplies the reference standard deviations.
    {noise}
    target_ess : float
        ESS fraction kept at each tempering step.
    n_moves, max_moves : int
        Least and most Metropolis sweeps per step.
    move_correlation : float
        Sweeps stop (between the two bounds) once the moved cloud's correlation
        with the resampled one, averaged over coordinates, is at most this.
    kernel : {"mixed", "independent", "random-walk"}
        Move kernels (:func:`kincal.particles.smc.smc_sampler`).
    resampling : {"systematic", "stratified", "multinomial", "residual"}
    max_steps : int
        Bound on tempering steps (a warning and ``reached_one`` False if hit).
    credible_level : float
    initialisation : {"laplace", "reference"}
        ``"laplace"``: Gauss–Newton from ``start`` to the posterior mode; q0 and
        the independent-move proposal are the Laplace approximation ``N(x̂, H⁻¹)``
        (covariance times ``initial_scale²``).  ``"reference"``: q0 is
        ``N(start, initial_scale² reference_covariance)`` and the independent
        moves use the cloud's Gaussian fit.  Both sample the same posterior;
        the Laplace start needs far fewer tempering steps.

    Returns
    -------
    CalibrationResult
        ``history``: ``temperature`` (T+1,), ``ess``, ``acceptance``,
        ``acceptance_independent``, ``scale``, ``n_sweeps`` (T,), ``estimate``
        and ``variance`` (T, p); ``diagnostics.family`` an
        :class:`~kincal.calibration.diagnostics.SMCDiagnostics`.
    """
    noise, options, target = _setup("smc", problem, locals())
    prior = Gaussian(initial_state(problem, prior_mean, "prior_mean"),
                     _prior_covariance(problem, prior_std, prior_covariance))
    reference, log_prior, proposal, laplace = _smc_start(problem, target, prior, start, reference_covariance,
                                                         initial_scale, initialisation)
    run = smc_sampler(target.log_likelihood, reference, problem.rng, n_particles=n_particles, log_prior=log_prior,
                      target_ess=target_ess, n_moves=n_moves, max_moves=max_moves, move_correlation=move_correlation,
                      kernel=kernel, resampling=resampling, max_steps=max_steps, proposal=proposal)
    history = {"temperature": run.temperatures, "ess": run.ess, "acceptance": run.acceptance,
               "acceptance_independent": run.acceptance_independent, "scale": run.scale, "n_sweeps": run.n_sweeps,
               "estimate": problem.expand(run.mean), "variance": problem.expand(run.variance)}
    diagnostics = D.SMCDiagnostics(
        n_steps=int(run.ess.size), reached_one=bool(run.reached_one), final_temperature=float(run.temperatures[-1]),
        log_evidence=float(run.log_evidence), mean_acceptance=_nanmean(run.acceptance),
        mean_acceptance_independent=_nanmean(run.acceptance_independent),
        n_likelihood_evaluations=int(run.n_likelihood_evaluations),
        likelihood=D.LikelihoodDescription(**target.likelihood.describe()), start=initialisation,
        laplace=None if laplace is None else D.LaplaceStart(
            iterations=int(laplace.iterations), converged=bool(laplace.converged),
            log_posterior=float(laplace.log_posterior)))
    method_warnings = [] if run.reached_one else [f"tempering stopped at λ = {run.temperatures[-1]:.3g}"]
    return _result(problem, "smc", run.particles, run.weights, credible_level=credible_level, history=history,
                   diagnostics=diagnostics, options=options, noise=noise, warnings=method_warnings)


for _method in (pf_memoir, smc):
    _method.__doc__ = _method.__doc__.replace("{noise}", _NOISE_DOC)

#: The spec fields in groups: a group set in ``ekf_options`` is not overridden.
_GROUPS = {"measurement": ("measurement_std", "measurement_covariance"),
           "prior": ("prior_mean", "prior_std", "prior_covariance"), "process": ("process_std", "process_covariance")}


@register_method("ekf+pf", defaults=MEMOIR, not_used={
    "start": "its particle stage starts from the EKF result (a start for the EKF stage goes in ekf_options)"})
def ekf_pf(problem: Problem, *, ekf_method: str = "ekf-memoir", ekf_options: dict | None = None,
           particle_method: str = "pf-memoir", initial_scale: float = 1.0, prior_mean=None, prior_std=None,
           prior_covariance=None, process_std=None, process_covariance=None, measurement_std=None,
           measurement_covariance=None, **particle_options) -> CalibrationResult:
    """The memoir's pipeline: an EKF, then a particle method started from its result.

    Parameters
    ----------
    problem : Problem
    ekf_method : str
        Registered Kalman method run first (``"ekf-memoir"``: the memoir's settings).
    ekf_options : dict, optional
        Its options; a group of spec fields set here (measurement noise, prior
        or process noise) replaces that group of the pipeline's own.
    particle_method : {"pf-memoir", "smc"}
        ``"pf-memoir"`` draws its particles from ``N(estimate, initial_scale² ·
        EKF covariance)`` and re-runs the same measurements (the memoir's
        choice: the data are used twice); ``"smc"`` starts its Laplace search
        (``initialisation="reference"``: its q0) at the EKF result only, and
        samples ``prior × likelihood`` with the default prior, data used once.
    initial_scale : float
        Multiplies the EKF standard deviations for the initial cloud.
    prior_mean, prior_std, prior_covariance, process_std, process_covariance, measurement_std, measurement_covariance
        The spec fields: each to the EKF stage where it is used (the prior is
        its P0); the measurement noise also to the particle stage, the process
        noise to a ``pf-memoir`` stage.
    **particle_options
        The particle method's own options (not ``start``, ``prior_covariance``
        or ``reference_covariance``: they come from the EKF stage).

    Returns
    -------
    CalibrationResult
        The particle method's result; ``diagnostics.ekf`` (:class:`~kincal.calibration.diagnostics.EKFStage`)
        and ``history["ekf_estimate"]`` (p,) the EKF stage; ``options["not_used"]`` the fields neither stage used.
    """
    given = {k: v for k, v in locals().items() if k in SPEC_FIELDS and v is not None}  # particle_method: check_options
    from_ekf = ("start", "reference_covariance")
    taken = [k for k in particle_options if k in from_ekf]
    if taken:
        raise ValueError(f"ekf+pf: {', '.join(taken)} come from the EKF stage and cannot be set")
    method_function(ekf_method)  # looked up by name: an unknown method is a clear error before anything runs
    own = [name for name in method_options("ekf+pf") if name != "particle_method"]
    allowed = list(dict.fromkeys(own + [k for k in method_options(particle_method) if k not in from_ekf]))
    for key in particle_options:  # named for ekf+pf, the method the user called, not for its particle stage
        if key not in allowed:
            raise InputError(unknown_option_message("ekf+pf", key, allowed))
    ekf_options = dict(ekf_options or {})
    for group in _GROUPS.values():
        if not set(group) & set(ekf_options):
            ekf_options.update({k: given[k] for k in group if k in given})
    stage = dict(particle_options)
    stage_groups = ("measurement",) if particle_method == "smc" else ("measurement", "process")
    stage.update({k: given[k] for g in stage_groups for k in _GROUPS[g] if k in given})
    resolve_options(ekf_method, ekf_options)  # both stages checked before any computation
    resolve_options(particle_method, stage)
    ekf_result = call_method(ekf_method, problem, ekf_options)
    if ekf_result.covariance is None:
        raise ValueError(f"EKF method {ekf_method!r} returned no covariance to spread the particles with")
    spread = "reference_covariance" if particle_method == "smc" else "prior_covariance"
    stage.update({"start": ekf_result.estimate, spread: ekf_result.covariance})
    result = call_method(particle_method, problem, {**stage, "initial_scale": initial_scale})
    stage.pop("start")
    stage.pop(spread)
    result.history["ekf_estimate"] = np.asarray(ekf_result.estimate)
    result.diagnostics = dataclasses.replace(result.diagnostics, ekf=D.EKFStage(
        method=ekf_method, estimate=np.asarray(ekf_result.estimate, dtype=float), std=ekf_result.std,
        diagnostics=ekf_result.diagnostics))
    used = {k for k in given if k in ekf_options and k not in ekf_result.options["not_used"]}
    used |= {k for k in given if k in stage and k not in result.options["not_used"]}
    not_used = {k: f"neither {ekf_method} nor {particle_method} uses it" for k in given if k not in used}
    result.options = {"ekf_method": ekf_method, "ekf_options": {**ekf_options, "not_used": ekf_result.options["not_used"]},
                      "particle_method": particle_method, "initial_scale": initial_scale,
                      "particle_options": result.options, "not_used": not_used}
    return result
