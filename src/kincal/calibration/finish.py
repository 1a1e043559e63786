"""The one finishing path of every method: the common diagnostics, the alarms, the result."""

from __future__ import annotations

import numpy as np
from scipy.special import gammaincinv

from kincal.analysis import identifiability
from kincal.calibration import diagnostics as D
from kincal.calibration.alarms import noise_check, result_alarms
from kincal.calibration.base import CalibrationResult
from kincal.calibration.spec import MeasurementNoise

__all__ = ["expand_covariance", "finish_result", "identifiability_diagnostics", "innovation_diagnostics"]


def innovation_diagnostics(innovation: np.ndarray, nis: np.ndarray, m: int = 3) -> D.InnovationStatistics:
    """Statistics of the innovations (K, 3) [mm] and NIS (K,); a consistent filter has NIS ~ χ²(m)."""
    # The 2.5 % and 97.5 % quantiles of χ²(m): scipy.stats.chi2.ppf's formula without its argument handling.
    low, high = 2.0 * gammaincinv(0.5 * m, np.array([0.025, 0.975]))
    return D.InnovationStatistics(
        innovation_rms_mm=float(np.sqrt(np.mean(np.sum(innovation**2, axis=-1)))),
        innovation_mean_mm=innovation.mean(axis=0), nis_mean=float(nis.mean()), nis_expected=float(m),
        nis_fraction_in_95=float(np.mean((nis >= low) & (nis <= high))), nis_95_bounds=(float(low), float(high)))


def identifiability_diagnostics(problem, jacobian: np.ndarray) -> identifiability.Identifiability:
    """SVD summary of the stacked Jacobian (M, 3, p) restricted to the identified columns."""
    names = [n for n, m in zip(problem.model.names, problem.mask) if m]
    return identifiability.analyse(jacobian[..., problem.mask], names)


def expand_covariance(problem, P: np.ndarray) -> np.ndarray:
    """Full (p, p) covariance from the identified block (n, n), zero rows/columns for the fixed parameters."""
    p = problem.model.n_params
    if P.shape == (p, p):
        return np.array(P, dtype=float)
    out = np.zeros((p, p))
    out[np.ix_(problem.mask, problem.mask)] = P
    return out


def finish_result(problem, method: str, x_full, covariance, history, diagnostics: D.MethodDiagnostics, options, *,
                  at_estimate=True, noise: MeasurementNoise | None = None, warnings=(),
                  deficiency_policy: str | None = None) -> CalibrationResult:
    """A :class:`~kincal.calibration.base.CalibrationResult` with the common diagnostics and alarms.

    ``diagnostics`` is the method's family part; this adds the structural
    identifiability (at nominal) and the one at the estimate (``at_estimate``
    False: the method linearises at nominal, recorded with a note), the
    innovation/NIS statistics when ``history`` has them, the noise model and
    the residual check against it, the ``warnings`` and one naming the
    unidentifiable directions with ``deficiency_policy``, and ``result.alarms``.
    """
    info = identifiability_diagnostics(problem, problem.model.jacobian())
    null_directions = tuple(info.null_directions()) if info.deficiency else ()
    warnings = list(warnings)
    if info.deficiency:
        warnings.append(f"stacked Jacobian at nominal has rank {info.rank} < {info.n_params}: unidentifiable "
                        f"direction(s) {', '.join(null_directions)}; "
                        + (deficiency_policy or "they keep their prior (estimate and variance)"))
    noise_std = None if noise is None else noise.std
    estimate = np.asarray(x_full, dtype=float)
    fitted, jacobian_at_estimate = problem.model.linearise(estimate)  # one kinematic pass for every check
    typed = D.Diagnostics(
        family=diagnostics,
        identifiability=info,
        identifiability_at_estimate=identifiability_diagnostics(problem, jacobian_at_estimate),
        at_estimate_note=None if at_estimate else "the method linearises at nominal; shown for the alarms",
        innovation=innovation_diagnostics(history["innovation"], history["nis"])
        if "innovation" in history and "nis" in history else None,
        measurement_noise=None if noise is None else D.NoiseDescription(
            source=noise.source, per_point=noise.per_point, std_mm=noise_std.mean(axis=0) if noise.per_point else noise_std),
        noise=noise_check(problem, estimate, noise_std, fitted=fitted),
        unidentified_directions=null_directions,
        warnings=tuple(warnings),
    )
    result = CalibrationResult(method=method, names=problem.model.names, units=problem.model.units,
                               estimate=estimate, covariance=covariance, mask=problem.mask, history=history,
                               diagnostics=typed, options=options)
    result.alarms = result_alarms(problem, result, noise_std=noise_std, fitted=fitted)
    return result
