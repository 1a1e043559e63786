"""Shop-floor exercises, their reference solutions and checkers: a damped-least-squares IK step, the
predicted validation error, the corrected controller target.

References, independent of the solutions: the normal equations of ``[J; λI] Δq ≈ [e; 0]``, and
:func:`kincal.analysis.metrics.noise_floor` with ``R = σ² I``; for the corrected target, any
calibrated solution that reaches the target on the nominal branch is accepted, and its corrected
target must be the nominal tool point at it.
"""

from __future__ import annotations

import numpy as np

from kincal.arm.compensation import compensate, configuration_change, tool_frames
from kincal.exercises.checking import Case, CheckResult, Mistake, check, random_configurations
from kincal.exercises.registry import exercise
from kincal.model.kinematics import identification_jacobian
from kincal.analysis.metrics import noise_floor
from kincal.model.error_model import CalibrationModel
from kincal.formats.robots import load_robot, rs10n

__all__ = ["check_corrected_target", "check_dls_step", "check_predicted_rms", "corrected_target", "dls_step",
           "predicted_rms"]


# --------------------------------------------------------------- reference solutions


def dls_step(J, error, damping):
    """One damped-least-squares (Levenberg–Marquardt) inverse-kinematics step, batched.

    Δq = Jᵀ (J Jᵀ + λ² I)⁻¹ e, which minimises ‖J Δq − e‖² + λ² ‖Δq‖².

    Parameters
    ----------
    J : ndarray, shape (M, 3, n)
        Position Jacobians d(tool point)/dq of M configurations [mm/rad].
    error : ndarray, shape (M, 3)
        Target minus current tool-point position [mm].
    damping : float or ndarray, shape (M,)
        Damping λ [mm/rad], one for all or one per configuration.

    Returns
    -------
    step : ndarray, shape (M, n)
        Joint change Δq [rad] to add to the configurations.
    """
    lam = np.broadcast_to(np.asarray(damping, dtype=float), (J.shape[0],))
    gram = J @ np.swapaxes(J, 1, 2) + (lam**2)[:, None, None] * np.eye(3)  # (M, 3, 3)
    y = np.linalg.solve(gram, error[..., None])  # (M, 3, 1)
    return (np.swapaxes(J, 1, 2) @ y)[..., 0]


def predicted_rms(J_id, J_val, sigma):
    """Predicted validation RMS error of a calibration (the noise floor), from Jacobians.

    sqrt(σ² trace(Σ_k Jv_k F⁺ Jv_kᵀ) / Mv), F = Σ_k J_kᵀ J_k, the pseudo-inverse
    F⁺ taken on the identifiable subspace (singular values of the stacked
    identification Jacobian above 1e-9 × the largest).

    Parameters
    ----------
    J_id : ndarray, shape (M, 3, p)
        Identification Jacobian at the M identification poses [mm per parameter unit].
    J_val : ndarray, shape (Mv, 3, p)
        Jacobian at the Mv validation poses.
    sigma : float
        Measurement noise per axis [mm] (independent, isotropic).

    Returns
    -------
    rms : float
        RMS over the validation poses of ‖predicted − true position‖ [mm]
        of a least-squares calibration.
    """
    p = J_id.shape[-1]
    _, s, Vt = np.linalg.svd(J_id.reshape(-1, p), full_matrices=False)
    r = int(np.sum(s > 1e-9 * s[0]))
    A = J_val.reshape(-1, p) @ (Vt[:r].T / s[:r])  # (3 Mv, r): trace(Jv F⁺ Jvᵀ) = |A|²
    return float(np.sqrt(sigma**2 * np.sum(A**2) / J_val.shape[0]))


def corrected_target(robot, deviations, target, q_nominal):
    """Joints reaching targets on the calibrated arm, and the target to send a nominal controller.

    Iterates dls_step (small damping) on the calibrated arm from the nominal
    solution; the corrected target is the nominal tool point at those joints.

    Parameters
    ----------
    robot : str
        Robot name ("rs10n", "ur5"): load_robot(robot) is the nominal arm.
    deviations : ndarray, shape (4 n,)
        DH deviations of the calibrated arm [rad, mm]: robot.with_deviations(deviations).
    target : ndarray, shape (M, 3)
        Tool-point targets in the base frame [mm].
    q_nominal : ndarray, shape (M, n)
        The nominal controller's solution: nominal tool point = target [rad].

    Returns
    -------
    q_calibrated : ndarray, shape (M, n)
        Joints putting the calibrated arm's tool point on the target [rad].
    corrected : ndarray, shape (M, 3)
        Nominal tool point at q_calibrated [mm]: what the controller must be sent.
    """
    from kincal.arm.compensation import tool_frames
    from kincal.formats.robots import load_robot

    nominal = load_robot(robot)
    calibrated = nominal.with_deviations(deviations)
    q = np.array(q_nominal, dtype=float)
    for _ in range(50):
        tool, jacobian = tool_frames(calibrated, q)
        error = target - tool[:, :3, 3]
        if np.max(np.abs(error)) < 1e-9:
            break
        q = q + dls_step(jacobian[:, :3], error, 1e-6)
    corrected = tool_frames(nominal, q)[0][:, :3, 3]
    return q, corrected


# --------------------------------------------------------------- checkers


def _position_jacobians(robot, rng, m: int) -> np.ndarray:
    """d(tool point)/dq at m random configurations, shape (m, 3, n) [mm/rad]."""
    return tool_frames(robot, random_configurations(robot, rng, m))[1][:, :3]


# --------------------------------------------------------------------------- damped least squares


def _dls_reference(J, error, damping):
    """(JᵀJ + λ² I)⁻¹ Jᵀ e: the normal equations of min ‖J Δq − e‖² + λ² ‖Δq‖²."""
    n = J.shape[-1]
    lam = np.broadcast_to(np.asarray(damping, dtype=float), (J.shape[0],))
    JT = np.swapaxes(J, 1, 2)
    normal = JT @ J + (lam**2)[:, None, None] * np.eye(n)
    return np.linalg.solve(normal, (JT @ error[..., None]))[..., 0]


def _dls_variant(J, error, damping, *, factor=1.0, power=2, transpose=True):
    """Jᵀ (J Jᵀ + factor · λ^power I)⁻¹ e, with J for Jᵀ unless ``transpose``: the mistakes of check_dls_step."""
    lam = np.broadcast_to(np.asarray(damping, dtype=float), (J.shape[0],))
    y = np.linalg.solve(J @ np.swapaxes(J, 1, 2) + factor * (lam**power)[:, None, None] * np.eye(3), error[..., None])
    return ((np.swapaxes(J, 1, 2) if transpose else J) @ y)[..., 0]


def _dls_cases(seed: int) -> list[Case]:
    rng = np.random.default_rng(seed)
    robot = rs10n()
    cases = []
    # Wrist locked: the three positioning joints, a square 3x3 Jacobian.
    J3 = _position_jacobians(robot, rng, 8)[..., :3]
    cases.append(Case((J3, rng.normal(0.0, 2.0, (8, 3)), 50.0),
                      label=f"RS10N, wrist locked (3 joints), 8 configurations, λ = 50 mm/rad, seed {seed}"))
    J3 = _position_jacobians(robot, rng, 5)[..., :3]
    cases.append(Case((J3, rng.normal(0.0, 0.5, (5, 3)), 400.0),
                      label="RS10N, wrist locked, strong damping λ = 400 mm/rad"))
    # Two identical columns: J Jᵀ and Jᵀ J are singular; only the damping keeps the step finite.
    J = _position_jacobians(robot, rng, 6)
    J[:, :, 4] = J[:, :, 3]
    cases.append(Case((J, rng.normal(0.0, 1.0, (6, 3)), 20.0),
                      label="6 joints with two parallel joint axes (a singular Jacobian), λ = 20 mm/rad"))
    J = _position_jacobians(robot, rng, 20)
    cases.append(Case((J, rng.normal(0.0, 3.0, (20, 3)), rng.uniform(5.0, 300.0, 20)),
                      label=f"RS10N, 6 joints, 20 configurations, one damping per configuration, seed {seed}"))
    ur5 = load_robot("ur5")
    J = _position_jacobians(ur5, rng, 12)
    cases.append(Case((J, rng.normal(0.0, 1.0, (12, 3)), 150.0), label="UR5, 12 configurations, λ = 150 mm/rad"))
    return cases


@exercise("ex-shop-dls-step", 8, "dls_step", "One damped-least-squares step of inverse kinematics")
def check_dls_step(student_function, *, seed: int = 0) -> CheckResult:
    """Check ``dls_step(J, error, damping) -> step (M, n)`` against the augmented normal equations."""
    mistakes = [
        Mistake(lambda J, e, lam: _dls_variant(J, e, lam, factor=0.0), "Your step is the undamped Gauss–Newton (pseudo-inverse) step Jᵀ (J Jᵀ)⁻¹ e, or "
                          "(Jᵀ J)⁻¹ Jᵀ e: the damping λ² I is missing. It is what keeps the step short near a "
                          "singular configuration: Δq = Jᵀ (J Jᵀ + λ² I)⁻¹ e.", name="no damping"),
        Mistake(lambda J, e, lam: _dls_variant(J, e, lam, power=1), "You added λ I; the damping term is λ² I (λ is in mm/rad like J, so λ² has the "
                                     "units of J Jᵀ): Δq = Jᵀ (J Jᵀ + λ² I)⁻¹ e.", name="damping not squared"),
        Mistake(lambda J, e, lam: _dls_variant(J, e, lam, transpose=False), "You multiplied by J where Jᵀ belongs: Δq = Jᵀ (J Jᵀ + λ² I)⁻¹ e (J maps joint "
                                 "changes to positions; Jᵀ brings the solved 3-vector back to joint space). With the "
                                 "wrist locked J is square, so the shapes did not warn you.", name="J instead of Jᵀ"),
        Mistake(lambda J, e, lam: -_dls_reference(J, e, lam),
                "Your step has the wrong sign: error = target − current position, and the step Δq is to be "
                "*added* to q, so it goes along +Jᵀ(…)⁻¹ e.", name="wrong sign"),
        Mistake(lambda J, e, lam: (np.swapaxes(J, 1, 2) @ e[..., None])[..., 0], "You returned Jᵀ e, the gradient (Jacobian-transpose) direction, not the damped "
                               "least-squares step: solve (J Jᵀ + λ² I) y = e first, then Δq = Jᵀ y.",
                name="Jᵀ e only"),
    ]
    hints = {"shape": "One joint change per configuration and joint: shape (M, n), n the number of columns of J.",
             "exception": "Shapes: J is (M, 3, n), J @ J.swapaxes(1, 2) is (M, 3, 3); solve it against "
                          "error[..., None] (M, 3, 1) and multiply by Jᵀ, (M, n, 3). np.linalg.solve is batched "
                          "over the first axis. If it says 'Singular matrix', the damping is missing.",
             "value": "Δq = Jᵀ (J Jᵀ + λ² I)⁻¹ e minimises ‖J Δq − e‖² + λ² ‖Δq‖²; λ may be one float or one per "
                      "configuration (broadcast it to shape (M,))."}
    return check(student_function, _dls_reference, _dls_cases(seed), rtol=1e-8, atol=1e-12, name="dls_step",
                 mistakes=mistakes, hints=hints)


# --------------------------------------------------------------------------- predicted validation error


def _floor_reference(J_id, J_val, sigma):
    return noise_floor(J_id, J_val, sigma**2 * np.eye(3))["rms_vs_truth"]


def _floor_cases(seed: int) -> list[Case]:
    rng = np.random.default_rng(seed)
    cases = []
    J = rng.normal(0.0, 50.0, (12, 3, 5))
    Jv = rng.normal(0.0, 50.0, (8, 3, 5))
    cases.append(Case((J, Jv, 0.02), label=f"random full-rank Jacobians, M = 12, Mv = 8, p = 5, σ = 0.02 mm, "
                                           f"seed {seed}"))
    robot = rs10n()
    cases.append(Case((identification_jacobian(robot, random_configurations(robot, rng, 30)),
                       identification_jacobian(robot, random_configurations(robot, rng, 20)), 0.01),
                      label="RS10N, 24 DH deviations (rank 23: d2 and d3 cannot be told apart), 30 + 20 random poses, "
                            "σ = 0.01 mm"))
    groups = ("base", "smr", "dh")
    cases.append(Case((CalibrationModel(robot, random_configurations(robot, rng, 40), identify=groups).jacobian(),
                       CalibrationModel(robot, random_configurations(robot, rng, 25), identify=groups).jacobian(), 0.015),
                      label="RS10N, base frame + SMR offset + DH table (33 parameters, rank-deficient), 40 + 25 "
                            "poses, σ = 0.015 mm"))
    ur5 = load_robot("ur5")
    cases.append(Case((CalibrationModel(ur5, random_configurations(ur5, rng, 25), identify=("dh",)).jacobian(),
                       CalibrationModel(ur5, random_configurations(ur5, rng, 60), identify=("dh",)).jacobian(), 0.05),
                      label="UR5 (standard DH), 25 identification and 60 validation poses, σ = 0.05 mm"))
    return cases


@exercise("ex-shop-predicted-rms", 8, "predicted_rms", "How good can the calibration be? The predicted validation error")
def check_predicted_rms(student_function, *, seed: int = 0) -> CheckResult:
    """Check ``predicted_rms(J_id, J_val, sigma) -> float`` against :func:`kincal.analysis.metrics.noise_floor`."""
    floor = _floor_reference
    mistakes = [
        Mistake(lambda J, Jv, s: floor(J, Jv, s) / s, "You forgot the noise: the covariance of the estimate is σ² (Σ Jᵀ J)⁺, so the floor is "
                          "sqrt(σ² trace(Jv F⁺ Jvᵀ) / Mv).", name="forgot σ²"),
        Mistake(lambda J, Jv, s: floor(J, Jv, s) / np.sqrt(s), "σ is a standard deviation [mm]; the covariance of the noise is σ² I [mm²]: "
                                   "multiply the trace by σ², not σ.", name="σ not squared"),
        Mistake(lambda J, Jv, s: floor(J, Jv, s) * np.sqrt(Jv.shape[0] / J.shape[0]), "You divided the trace by the number of identification poses M; the floor "
                                      "is a mean over the Mv *validation* poses.", name="divided by M"),
        Mistake(lambda J, Jv, s: floor(J, J, s), "You predicted the error at the identification poses (the trace of the "
                                      "hat matrix, σ² rank / M). The question is the error at *new* poses: use J_val "
                                      "for Jv.", name="identification poses as validation"),
        Mistake(lambda J, Jv, s: float(np.sqrt(floor(J, Jv, s) ** 2 + 3.0 * s**2)), "You added the measurement noise 3σ² of a validation point: that is the RMS "
                                  "against *measured* positions. Predict the error against the true positions.",
                name="against measured positions"),
        Mistake(lambda J, Jv, s: floor(J, Jv, s) ** 2, "You returned the mean square error; the RMS is its square root.", name="no square root"),
    ]
    hints = {"exception": "F = Σ J_kᵀ J_k is singular when some parameters cannot be identified (on the RS10N d2 "
                          "and d3 move the SMR identically): np.linalg.inv or solve fails. Use the SVD of the "
                          "stacked (3M, p) Jacobian, keep the singular values above 1e-9 × the largest: "
                          "F⁺ = V_r diag(1/s_r²) V_rᵀ.",
             "nan": "A NaN from np.sqrt means a negative trace: the inverse of a singular F (some parameters are "
                    "not identifiable) is numerical garbage. Take the pseudo-inverse on the identifiable subspace "
                    "(SVD of the stacked Jacobian, singular values above 1e-9 × the largest).",
             "value": "If your value is huge, you inverted a singular F (see the docstring: the pseudo-inverse on "
                      "the identifiable subspace). Otherwise: trace(Σ_k Jv_k F⁺ Jv_kᵀ) = |Jv_stacked V_r / s_r|²."}
    return check(student_function, _floor_reference, _floor_cases(seed), rtol=1e-7, atol=1e-12,
                 name="predicted_rms", mistakes=mistakes, hints=hints)


# --------------------------------------------------------------------------- corrected controller targets

#: A calibrated solution must reach its target to within this [mm] (the checker's tolerance).
REACH_TOLERANCE_MM = 1e-6

#: ... and the corrected target equal the nominal tool point at it to within this [mm].
CORRECTED_TOLERANCE_MM = 1e-6


def _random_deviations(robot, rng, length_mm: float, angle_rad: float) -> np.ndarray:
    units = np.array(robot.parameter_units)
    return np.where(units == "rad", rng.normal(0.0, angle_rad, robot.n_parameters),
                    rng.normal(0.0, length_mm, robot.n_parameters))


def _target_cases(seed: int) -> list[Case]:
    rng = np.random.default_rng(seed)
    cases = []
    for name, m, length, angle, what in (("rs10n", 12, 0.5, 1e-3, "deviations ~0.5 mm and 1 mrad"),
                                         ("ur5", 10, 0.5, 1e-3, "deviations ~0.5 mm and 1 mrad"),
                                         ("rs10n", 15, 1.5, 3e-3, "larger deviations, ~1.5 mm and 3 mrad"),
                                         ("ur5", 12, 1.0, 2e-3, "larger deviations, ~1 mm and 2 mrad")):
        robot = load_robot(name)
        deviations = _random_deviations(robot, rng, length, angle)
        # Targets the package compensates without a flag (reached, within limits, on the nominal branch):
        # near a singularity the correction is not small, and no unique right answer exists.
        q = random_configurations(robot, rng, 3 * m, 0.7)
        ok = compensate(robot.with_deviations(deviations), robot, tool_frames(robot, q)[0][:, :3, 3], q_nominal=q).ok
        q_nominal = q[ok][:m]
        target = tool_frames(robot, q_nominal)[0][:, :3, 3]
        cases.append(Case((name, deviations, target, q_nominal),
                          label=f"{name.upper()}, {len(q_nominal)} targets, {what}, seed {seed}"))
    return cases


def _target_reference(robot, deviations, target, q_nominal):
    nominal = load_robot(robot)
    result = compensate(nominal.with_deviations(deviations), nominal, target, q_nominal=q_nominal)
    return result.q_calibrated, result.corrected_world[:, :3, 3]


def _accept_target(got, expected, case):
    """Any calibrated solution on the nominal branch that reaches the target, with its corrected target."""
    name, deviations, target, q_nominal = case.args
    nominal = load_robot(name)
    calibrated = nominal.with_deviations(deviations)
    m, n = q_nominal.shape
    if not isinstance(got, (tuple, list)) or len(got) != 2:
        return ("type", f"Return a tuple (q_calibrated, corrected), shapes ({m}, {n}) and ({m}, 3); got "
                        f"{type(got).__name__}.", "not a pair")
    try:
        q, corrected = (np.asarray(got[0], dtype=float), np.asarray(got[1], dtype=float))
    except (TypeError, ValueError):
        return "type", "q_calibrated and corrected must be numeric arrays.", "not arrays"
    if q.shape != (m, n) or corrected.shape != (m, 3):
        return ("shape", f"Your q_calibrated has shape {q.shape} and corrected {corrected.shape}; expected ({m}, {n}) "
                         f"and ({m}, 3).", "shape")
    if not (np.all(np.isfinite(q)) and np.all(np.isfinite(corrected))):
        return "nan", "Your result has NaN or infinite entries: did the iteration diverge?", "nan"
    reached = tool_frames(calibrated, q)[0][:, :3, 3]
    miss = np.linalg.norm(reached - target, axis=1)
    worst = int(np.argmax(miss))
    if miss[worst] > REACH_TOLERANCE_MM:
        if np.allclose(q, q_nominal, atol=1e-12):
            return ("mistake", "Your q_calibrated is q_nominal: on the *calibrated* arm those joints miss the target by "
                               f"up to {miss.max():.4g} mm. Iterate dls_step on the calibrated arm "
                               "(robot.with_deviations(deviations)), from q_nominal, until the error is below 1e-9 mm.",
                    "no calibrated solution")
        on_nominal = np.linalg.norm(tool_frames(nominal, q)[0][:, :3, 3] - target, axis=1)
        if np.max(on_nominal) <= REACH_TOLERANCE_MM:
            return ("mistake", "Your joints reach the target on the *nominal* arm, not the calibrated one: compute the "
                               "tool frames and Jacobians of load_robot(robot).with_deviations(deviations) in the "
                               "iteration.", "solved on the nominal arm")
        return ("value", f"Your q_calibrated does not reach target {worst} on the calibrated arm: it misses it by "
                         f"{miss[worst]:.4g} mm (tolerance {REACH_TOLERANCE_MM:g} mm). Iterate dls_step with a small "
                         "damping until the largest error is below 1e-9 mm.", "target not reached")
    jump = np.max(np.abs(q - q_nominal))
    if configuration_change(nominal, q_nominal, q).any():
        return ("value", f"Your calibrated solution moves a joint by {np.degrees(jump):.3g}° from the nominal one, "
                         "into another configuration (shoulder, elbow, wrist). A calibration changes joints by tenths of a degree; start the "
                         "iteration at q_nominal.", "branch change")
    exact = tool_frames(nominal, q)[0][:, :3, 3]
    off = np.linalg.norm(corrected - exact, axis=1)
    if off.max() <= CORRECTED_TOLERANCE_MM:
        return None
    close = lambda a: np.max(np.linalg.norm(corrected - a, axis=1)) <= CORRECTED_TOLERANCE_MM  # noqa: E731
    mirror = 2.0 * target - tool_frames(calibrated, q_nominal)[0][:, :3, 3]
    if close(target):
        return ("mistake", "You sent the target itself (or the calibrated tool point, which equals it). The controller "
                           "only knows the nominal model: send the *nominal* tool point at q_calibrated, so that its "
                           "own inverse kinematics returns q_calibrated.", "target itself")
    if close(2.0 * target - exact):
        return ("mistake", "Your correction has the wrong sign: corrected = target + (nominal tool point at "
                           "q_calibrated − target) = the nominal tool point at q_calibrated.", "correction sign flipped")
    if close(mirror):
        return ("mistake", "You mirrored the error, corrected = 2 target − p_calibrated(q_nominal). That is only the "
                           f"first-order correction: here it is off by up to {np.max(np.linalg.norm(mirror - exact, axis=1)) * 1e3:.3g} µm, "
                           "because the nominal and calibrated Jacobians differ. Send the nominal tool point at "
                           "q_calibrated.", "first-order mirror")
    k = int(np.argmax(off))
    return ("value", f"Your corrected target {k} is {off[k]:.4g} mm from the nominal tool point at your q_calibrated "
                     f"(tolerance {CORRECTED_TOLERANCE_MM:g} mm): corrected = tool point of load_robot(robot) at "
                     "q_calibrated.", "corrected target wrong")


@exercise("ex-shop-corrected-target", 8, "corrected_target", "What to send the controller: the corrected target")
def check_corrected_target(student_function, *, seed: int = 0) -> CheckResult:
    """Check ``corrected_target(robot, deviations, target, q_nominal) -> (q_calibrated, corrected)``.

    Any calibrated solution reaching the targets near ``q_nominal`` is accepted (position targets leave the
    three wrist self-motions of a six-axis arm free); its corrected target must be the nominal tool point at it.
    The reference :func:`kincal.arm.compensation.compensate` is shown for comparison.
    """
    hints = {"exception": "load_robot(robot) is the nominal arm, nominal.with_deviations(deviations) the calibrated "
                          "one; tool_frames(arm, q) returns (frames (M, 4, 4), jacobian (M, 6, n)): the tool point is "
                          "frames[:, :3, 3], its position Jacobian jacobian[:, :3]."}
    return check(student_function, _target_reference, _target_cases(seed), name="corrected_target", accept=_accept_target,
                 hints=hints, output_names=("q_calibrated", "corrected"))
