"""Alarms: every calibration checks its own result.

A calibration that ends worse than it started, a cloud that collapsed, a solver
stopped at its evaluation limit, an absurd geometry or a residual far from the
noise model is not a success, even when the method returned numbers.
:func:`result_alarms` checks a result against its problem (called by the
finishing path of every method: ``result.alarms``); :func:`validation_alarms`,
:func:`validation_error_alarm` and :func:`frame_alarm` add the checks that need
a validation set.  ``kincal calibrate`` prints them, writes them into
``report.md`` and ``result.json`` and with ``--strict`` exits with code 3.

The codes are ``worse-than-start``, ``particle-collapse``, ``not-converged``, ``ill-conditioned``,
``absurd-uncertainty``, ``absurd-geometry``, ``noise-mismatch``, ``degenerate-measurements``,
``unidentified-direction``, ``frame-mismatch`` and ``validation-error``; every threshold is a named
constant here.  The book's "Calibrate your own arm" (section "Alarms") tabulates what fires each one,
its threshold and what to do.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from kincal.calibration.diagnostics import (FullPoseConvergence, IteratedConvergence, NoiseCheck,
                                            ParticleFilterDiagnostics, SMCDiagnostics, SolverConvergence)

#: Identification RMS after / before above which the fit got worse: least squares and a filter's MAP estimate
#: never end worse than their start; 1e-3 leaves room for round-off only.
WORSE_THAN_START_RATIO = 1.001
#: Validation RMS after / before above which the model predicts new poses worse: calibrating an arm that
#: already matches its model costs about ``sqrt(1 + p / 3M)`` (5 % for 30 parameters on 100 poses).
VALIDATION_WORSE_RATIO = 1.10
#: A solver stopped before its tolerance is still ``not-converged`` unless its last step (IEKF: between
#: passes) was below this fraction of the estimate's σ, a change no one could measure.
UNCONVERGED_STEP_SIGMA = 0.01
#: A cloud with fewer distinct particles than this fraction of N, or a final ESS below the next, has collapsed.
MIN_DISTINCT_FRACTION = 0.01
MIN_ESS_FRACTION = 0.01
#: Condition number at the estimate / at the start (column-scaled stacked Jacobian) above which the estimate
#: sits where parameters trade off (a good calibration changes it by a few percent).
CONDITION_GROWTH = 10.0
#: Largest credible σ of an identified length [mm] and angle [rad] (about 11°).
ABSURD_LENGTH_STD_MM = 50.0
ABSURD_ANGLE_STD_RAD = 0.2
#: Largest credible DH deviation from nominal, length [mm] and angle [rad] (about 29°): a manufacturing error.
ABSURD_LENGTH_DEVIATION_MM = 50.0
ABSURD_ANGLE_DEVIATION_RAD = 0.5
#: Residual σ at the solution / assumed σ above which the noise model is wrong (the normalised residual is then
#: 9 times its expected 3), and below which the data are fitted better than the noise allows.
NOISE_RATIO_HIGH = 3.0
NOISE_RATIO_LOW = 1.0 / 3.0
#: Measured positions whose RMS distance to their centroid is below this [mm] do not move (one point, zeros).
DEGENERATE_SPREAD_MM = 1.0
#: Measured spread / the start model's predicted spread outside these bounds: not this arm at this scale.
SPREAD_RATIO_BOUNDS = (0.5, 2.0)


@dataclass(frozen=True)
class Alarm:
    """One failed self-check: a stable ``code`` (module docstring), a one-line ``message`` for a person (what
    was measured, the threshold, what to do), the measured ``value`` and the ``threshold`` it was compared with."""

    code: str
    message: str
    value: float | None = None
    threshold: float | None = None

    def as_dict(self) -> dict:
        """JSON-ready ``{"code", "message", "value", "threshold"}``."""
        def number(v):
            return None if v is None or not np.isfinite(v) else float(v)
        return {"code": self.code, "message": self.message, "value": number(self.value),
                "threshold": number(self.threshold)}

    def __str__(self) -> str:
        return f"[{self.code}] {self.message}"


#: Alarms that question the reported uncertainties only, not the identified geometry.
UNCERTAINTY_ALARMS = ("noise-mismatch",)


def alarm_codes(alarms) -> list[str]:
    """The codes of a list of alarms, in order, without repeats."""
    return list(dict.fromkeys(alarm.code for alarm in alarms))


def outcome(alarms) -> tuple[bool, str]:
    """``(success, message)`` of a result with these alarms, as :class:`scipy.optimize.OptimizeResult` has.

    ``message`` is ``"no alarm"``, or the number of alarms, their codes and the first one's message.
    """
    alarms = list(alarms)
    if not alarms:
        return True, "no alarm"
    return False, f"{len(alarms)} alarm(s) [{', '.join(alarm_codes(alarms))}]: {alarms[0].message}"


def verdict(alarms) -> str:
    """One sentence on what a list of alarms means for the calibration (empty list: "")."""
    if not alarms:
        return ""
    if any(a.code not in UNCERTAINTY_ALARMS for a in alarms):
        return f"{len(alarms)} alarm(s): this calibration is not to be trusted as it stands"
    return (f"{len(alarms)} alarm(s) on the reported uncertainties only: the identified geometry stands, "
            "its σ's are off by the factor named")


def _rms(residual: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.sum(residual**2, axis=-1))))


def _spread(points: np.ndarray) -> float:
    """RMS distance of points (M, 3) to their centroid [mm]."""
    return _rms(points - points.mean(axis=0))


def measurement_alarms(measured: np.ndarray, predicted: np.ndarray) -> list[Alarm]:
    """``degenerate-measurements`` from measured (M, 3) and start-model (M, 3) positions [mm]."""
    spread = _spread(measured)
    if not spread >= DEGENERATE_SPREAD_MM:
        return [Alarm("degenerate-measurements",
                      f"the measured positions do not move: RMS distance to their centroid {spread:.3g} mm "
                      f"< {DEGENERATE_SPREAD_MM:g} mm (all positions identical or zero?); nothing can be "
                      "identified from them", spread, DEGENERATE_SPREAD_MM)]
    model_spread = _spread(predicted)
    ratio = spread / model_spread if model_spread > 0 else np.inf
    low, high = SPREAD_RATIO_BOUNDS
    if not low <= ratio <= high:
        return [Alarm("degenerate-measurements",
                      f"the measured positions spread {spread:.4g} mm around their centroid but the start model "
                      f"predicts {model_spread:.4g} mm (ratio {ratio:.3g}, expected in [{low:g}, {high:g}]): wrong "
                      "length unit (m in an _mm column?), wrong robot, wrong file or a gross outlier", ratio,
                      high if ratio > high else low)]
    return []


def noise_check(problem, estimate: np.ndarray, noise_std: np.ndarray | None, *,
                fitted: np.ndarray | None = None) -> NoiseCheck | None:
    """The identification residuals at ``estimate`` (p,) against the assumed σ, (3,) or (M, 3) [mm].

    ``fitted`` (M, 3) [mm], if given, is ``problem.model.positions(estimate)``.  None without a noise
    model or without residual degrees of freedom.
    """
    if noise_std is None:
        return None
    residual = problem.measured - (problem.model.positions(estimate) if fitted is None else fitted)
    dof = residual.size - int(problem.mask.sum())
    if dof <= 0:
        return None
    sigma = np.broadcast_to(np.asarray(noise_std, dtype=float), residual.shape)
    estimated = float(np.sqrt(np.sum(residual**2) / dof))
    assumed = float(np.sqrt(np.mean(sigma**2)))
    return NoiseCheck(assumed_std_mm=assumed, estimated_std_mm=estimated, ratio=estimated / assumed,
                      normalised_residual_per_pose=float(np.sum((residual / sigma) ** 2) / residual.shape[0]),
                      normalised_residual_expected=3.0 * dof / residual.size)


def _worse_than_start(measured, start, fitted) -> list[Alarm]:
    before, after = _rms(measured - start), _rms(measured - fitted)
    ratio = after / before if before > 0 else (np.inf if after > 0 else 1.0)
    if not ratio > WORSE_THAN_START_RATIO:
        return []
    return [Alarm("worse-than-start",
                  f"identification RMS {before:.4g} mm at the start, {after:.4g} mm after: the calibrated model "
                  f"fits its own measurements worse (ratio {ratio:.4g} > {WORSE_THAN_START_RATIO:g})",
                  ratio, WORSE_THAN_START_RATIO)]


def _noise_mismatch(check: NoiseCheck | None) -> list[Alarm]:
    if check is None:
        return []
    estimated, assumed, ratio = check.estimated_std_mm, check.assumed_std_mm, check.ratio
    if ratio > NOISE_RATIO_HIGH:
        return [Alarm("noise-mismatch",
                      f"residual σ {estimated:.3g} mm at the estimate is {ratio:.3g} times the assumed "
                      f"measurement σ {assumed:.3g} mm (> {NOISE_RATIO_HIGH:g}; normalised residual "
                      f"{check.normalised_residual_per_pose:.3g} per pose, expected ≈ 3): the estimate does "
                      "not explain the data to the noise level (a method that did not fit, a model error, or "
                      "more noise than assumed); its reported uncertainties are too small by that factor",
                      ratio, NOISE_RATIO_HIGH)]
    if ratio < NOISE_RATIO_LOW:
        return [Alarm("noise-mismatch",
                      f"residual σ {estimated:.3g} mm at the estimate is {ratio:.3g} times the assumed "
                      f"measurement σ {assumed:.3g} mm (< {NOISE_RATIO_LOW:.3g}): the data are fitted better "
                      "than the noise allows (degenerate measurements, or a pessimistic noise level)",
                      ratio, NOISE_RATIO_LOW)]
    return []


def _not_converged(method: str, diag) -> list[Alarm]:
    conv, family, alarms = diag.convergence, diag.family, []
    failed, detail = False, ""
    if isinstance(conv, IteratedConvergence):
        last_step = conv.last_step_posterior_sigma
        failed = not conv.converged and not (last_step is not None and last_step < UNCONVERGED_STEP_SIGMA)
        detail = f"{conv.passes} passes"
    elif isinstance(conv, (SolverConvergence, FullPoseConvergence)):  # lse's one linear solve always converges
        failed, detail = not conv.converged, conv.message or ""
    if failed:
        alarms.append(Alarm("not-converged", f"{method or 'the method'} did not converge"
                            + (f" ({detail})" if detail else "") + "; the estimate is where the solver stopped"))
    if isinstance(family, SMCDiagnostics) and not family.reached_one:
        alarms.append(Alarm("not-converged", f"SMC tempering stopped at λ = {family.final_temperature:.3g} < 1: "
                            "the cloud does not sample the posterior (raise max_steps)",
                            family.final_temperature, 1.0))
    return alarms


def _particle_collapse(family) -> list[Alarm]:
    if not isinstance(family, (ParticleFilterDiagnostics, SMCDiagnostics)) or not family.n_particles:
        return []
    n_particles, ess = family.n_particles, family.final_ess
    final_distinct = family.final_distinct if isinstance(family, ParticleFilterDiagnostics) else None
    if final_distinct is not None and final_distinct < MIN_DISTINCT_FRACTION * n_particles:
        return [Alarm("particle-collapse",
                      f"{final_distinct} distinct particles of {n_particles} at the end "
                      f"(< {MIN_DISTINCT_FRACTION:g} N; collapsed at {family.n_collapsed_steps} "
                      "steps): the covariance and credible intervals describe a few points, not the posterior",
                      final_distinct, MIN_DISTINCT_FRACTION * n_particles)]
    if ess is not None and ess < MIN_ESS_FRACTION * n_particles:
        return [Alarm("particle-collapse", f"final effective sample size {ess:.3g} of {n_particles} particles "
                      f"(< {MIN_ESS_FRACTION:g} N)", ess, MIN_ESS_FRACTION * n_particles)]
    return []


def _ill_conditioned(ident, ident_estimate) -> list[Alarm]:
    at_start = None if ident is None else ident.condition_number
    at_estimate = None if ident_estimate is None else ident_estimate.condition_number
    if not (at_start and at_estimate and np.isfinite(at_start) and at_start > 0):
        return []
    growth = at_estimate / at_start
    if growth <= CONDITION_GROWTH:
        return []
    return [Alarm("ill-conditioned",
                  f"condition number {at_estimate:.3g} at the estimate against {at_start:.3g} at the start "
                  f"(× {growth:.3g} > {CONDITION_GROWTH:g}): the estimate moved where parameters trade "
                  "off; its geometry is not to be trusted", growth, CONDITION_GROWTH)]


def _absurd(model, mask, estimate, std) -> list[Alarm]:
    """``absurd-uncertainty`` (σ of any identified parameter) and ``absurd-geometry`` (DH deviations)."""
    alarms, names, units = [], np.asarray(model.names), np.asarray(model.units)
    if std is not None:
        bound = np.where(units == "mm", ABSURD_LENGTH_STD_MM, ABSURD_ANGLE_STD_RAD)
        bad = mask & ~(std <= bound)
        if bad.any():
            listed = ", ".join(f"{n} σ {s:.3g} {u}" for n, s, u in zip(names[bad], std[bad], units[bad]))
            alarms.append(Alarm("absurd-uncertainty",
                                f"{listed} (bounds {ABSURD_LENGTH_STD_MM:g} mm, {ABSURD_ANGLE_STD_RAD:g} rad): the data "
                                "do not determine these parameters; the geometry is absurd (fix them, add poses, or "
                                "check the SMR offset and robot file)", float(np.max(std[bad] / bound[bad])), 1.0))
    dh = np.zeros(model.n_params, dtype=bool)
    slices = getattr(model, "slices", None)
    if slices is not None and "dh" in slices:
        dh[slices["dh"]] = True
    bound = np.where(units == "mm", ABSURD_LENGTH_DEVIATION_MM, ABSURD_ANGLE_DEVIATION_RAD)
    bad = mask & dh & ~(np.abs(estimate) <= bound)
    if bad.any():
        listed = ", ".join(f"{n} {v:.4g} {u}" for n, v, u in zip(names[bad], estimate[bad], units[bad]))
        alarms.append(Alarm("absurd-geometry",
                            f"DH deviation(s) {listed} exceed a manufacturing error (bounds "
                            f"{ABSURD_LENGTH_DEVIATION_MM:g} mm, {ABSURD_ANGLE_DEVIATION_RAD:g} rad): the fit absorbed "
                            "something else (wrong SMR offset, wrong robot file, a trade-off between parameters)",
                            float(np.max(np.abs(estimate[bad]) / bound[bad])), 1.0))
    return alarms


def _unidentified_direction(ident, directions, has_covariance: bool) -> list[Alarm]:
    if ident is None or not ident.n_params or ident.rank >= ident.n_params or not has_covariance:
        return []
    return [Alarm("unidentified-direction",
                  f"stacked Jacobian at the start has rank {ident.rank} < {ident.n_params}: "
                  f"{', '.join(directions) or 'a direction'} is not determined by the data; the estimate "
                  "along it and the σ reported for its parameters are not measurements (identify a "
                  "selected set: kincal calibrate selects one automatically, or kincal.analysis.identifiability)",
                  float(ident.n_params - ident.rank), 0.0)]


def result_alarms(problem, result, *, noise_std: np.ndarray | None, fitted: np.ndarray | None = None) -> list[Alarm]:
    """Self-checks of one identification result (every method, through the finishing path).

    Parameters
    ----------
    problem : Problem
    result : CalibrationResult
        With ``estimate``, ``covariance`` (or None), ``mask`` and typed ``diagnostics`` filled in.
    noise_std : ndarray, shape (3,) or (M, 3), or None
        The measurement σ the method assumed [mm] (for :func:`noise_check` when the
        diagnostics do not hold it).
    fitted : ndarray, shape (M, 3), optional
        ``problem.model.positions(result.estimate)`` [mm] when the caller has it.

    Returns
    -------
    list of Alarm
        Empty for a calibration that passes every check.
    """
    model, diag = problem.model, result.diagnostics
    start = model.nominal_positions
    fitted = model.positions(result.estimate) if fitted is None else fitted
    check = diag.noise if diag.noise is not None else noise_check(problem, result.estimate, noise_std)
    return (measurement_alarms(problem.measured, start)
            + _worse_than_start(problem.measured, start, fitted)
            + _noise_mismatch(check)
            + _not_converged(result.method, diag)
            + _particle_collapse(diag.family)
            + _ill_conditioned(diag.identifiability, diag.identifiability_at_estimate)
            + _absurd(model, problem.mask, result.estimate, result.std)
            + _unidentified_direction(diag.identifiability, diag.unidentified_directions,
                                      result.covariance is not None))


def data_noise_alarm(noise: dict) -> Alarm | None:
    """``noise-mismatch`` of the data themselves from ``noise`` (``assumed_std_mm``, ``estimated_std_mm`` of the
    least-squares residuals [mm]: ``ArmCalibration.noise``)."""
    assumed, estimated = noise.get("assumed_std_mm"), noise.get("estimated_std_mm")
    if not assumed or estimated is None or not np.isfinite(estimated):
        return None
    ratio = estimated / assumed
    if ratio > NOISE_RATIO_HIGH:
        return Alarm("noise-mismatch",
                     f"the best least-squares fit of the identified parameters leaves a residual σ of {estimated:.3g} mm, "
                     f"{ratio:.3g} times the assumed measurement σ {assumed:.3g} mm (> {NOISE_RATIO_HIGH:g}): the "
                     "uncertainties are too small by that factor; if this is the tracker's noise, rerun with "
                     f"-o measurement_std={estimated:.2g}; else the model misses something (joint offsets, compliance, "
                     "temperature)", ratio, NOISE_RATIO_HIGH)
    if ratio < NOISE_RATIO_LOW:
        return Alarm("noise-mismatch",
                     f"the least-squares fit leaves a residual σ of {estimated:.3g} mm, {ratio:.3g} times the assumed "
                     f"σ {assumed:.3g} mm (< {NOISE_RATIO_LOW:.3g}): the measurements are fitted better than their noise "
                     f"allows (degenerate data, or a pessimistic noise level: -o measurement_std={estimated:.2g})",
                     ratio, NOISE_RATIO_LOW)
    return None


#: frame-mismatch: a rigid fit that leaves less than this fraction of the residual RMS.
FRAME_RESIDUAL_RATIO = 0.7
#: validation-error: a validation RMS above this multiple of the larger of the identification RMS and the noise floor.
VALIDATION_ERROR_RATIO = 3.0
#: frame-mismatch of the identification data against the robot file's base frame when it is not identified:
#: the start model carries its own DH errors, part of which a rigid fit removes (ratios 0.61-0.86 on simulated
#: UR5 campaigns in the right frame, 0.09-0.21 with the base 5 mm off), so the bound is lower.
FRAME_START_RATIO = 0.3


def frame_alarm(offset: dict, *, data: str, command: str, threshold: float = FRAME_RESIDUAL_RATIO) -> Alarm | None:
    """``frame-mismatch`` from the :func:`kincal.analysis.registration.rigid_offset` of one data set.

    ``offset`` has ``rms_mm``, ``rms_after_fit_mm``, ``ratio``, ``shift_mm``, ``rotation_deg``; ``data`` names
    the data set in the message (``"validation set D.csv"``), ``command`` the command that re-fits the base frame.
    """
    ratio = offset["ratio"]
    if not ratio < threshold:
        return None
    return Alarm("frame-mismatch",
                 f"the {data} is in another frame than the model's base: a rigid fit (a shift of "
                 f"{offset['shift_mm']:.4g} mm at the poses' centroid and a rotation of {offset['rotation_deg']:.4g} deg) "
                 f"lowers its RMS from {offset['rms_mm']:.4g} to {offset['rms_after_fit_mm']:.4g} mm (ratio "
                 f"{ratio:.3g} < {threshold:g}); if the tracker (or the arm) was moved, re-fit the base "
                 f"frame: {command}", ratio, threshold)


def validation_error_alarm(errors: dict, floor_mm: float | None) -> Alarm | None:
    """``validation-error``: the validation RMS of ``errors`` (``ArmCalibration.errors``) against the
    identification RMS and the noise floor ``floor_mm`` [mm] of the validation RMS."""
    if "validation" not in errors or "identification" not in errors:
        return None
    valid = errors["validation"]["calibrated"]["measured"]["rms"]
    ident = errors["identification"]["calibrated"]["measured"]["rms"]
    reference = max(ident, floor_mm or 0.0)
    ratio = valid / reference if reference > 0 else np.inf
    if not ratio > VALIDATION_ERROR_RATIO:
        return None
    return Alarm("validation-error",
                 f"validation RMS {valid:.4g} mm against an identification RMS of {ident:.4g} mm and a noise floor "
                 f"of {'—' if floor_mm is None else f'{floor_mm:.4g} mm'} (ratio {ratio:.3g} > {VALIDATION_ERROR_RATIO:g}): the calibrated model "
                 "does not predict the validation poses as the data allow (another arm or frame, rows out of order, "
                 "a unit or scale error in one file)", ratio, VALIDATION_ERROR_RATIO)


def validation_alarms(errors: dict) -> list[Alarm]:
    """``worse-than-start`` on the validation set of ``errors`` (``ArmCalibration.errors``:
    ``{set: {model: {"measured": stats}}}``)."""
    block = errors.get("validation")
    if not block:
        return []
    start = block.get("registered", block.get("nominal"))
    before, after = start["measured"]["rms"], block["calibrated"]["measured"]["rms"]
    ratio = after / before if before > 0 else np.inf
    if ratio > VALIDATION_WORSE_RATIO:
        return [Alarm("worse-than-start",
                      f"validation RMS {before:.4g} mm at the start, {after:.4g} mm after (ratio {ratio:.4g} > "
                      f"{VALIDATION_WORSE_RATIO:g}): the calibrated model predicts new poses worse than the start",
                      ratio, VALIDATION_WORSE_RATIO)]
    return []
