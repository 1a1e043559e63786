"""The evaluation stage of :func:`~kincal.arm.workflow.calibrate_arm` (and :func:`~kincal.arm.workflow.validate_arm`):
the calibrated arm, its position and orientation errors in the tracker frame, the noise estimate and
floor, the self-checks.  Units: mm and rad (degrees where a key says so).
"""

from __future__ import annotations

import numpy as np

from kincal.analysis.metrics import delta_e, error_statistics, noise_floor
from kincal.analysis.registration import RegistrationError, apply_transform, rigid_offset
from kincal.arm.result import noise_source_label
from kincal.arm.stages import ArmInputs, Choice, WorkFrame
from kincal.calibration.spec import measurement_noise
from kincal.calibration.alarms import (FRAME_START_RATIO, data_noise_alarm, frame_alarm, validation_alarms,
                                      validation_error_alarm)
from kincal.calibration.base import CalibrationResult, Problem, calibrate
from kincal.calibration.full_pose import flange_rotations
from kincal.model.dataset import Dataset
from kincal.model.compliance import actual_joints
from kincal.model.error_model import BASE_NAMES, CalibrationModel
from kincal.model.kinematics import smr_positions
from kincal.model.orientation import angle_between, fit_constant_rotation, matrix_to_rpy, rpy_to_matrix
from kincal.model.robot import Robot
from kincal.model.transforms import invert_transform
from kincal.units import DEG


RPY_CONVENTION = "R = Rz(yaw) Ry(pitch) Rx(roll), angles (roll, pitch, yaw)"


def frame_check(predicted, measured) -> dict:
    """:func:`kincal.analysis.registration.rigid_offset` without its matrix (JSON-ready); ratio 1 when undetermined."""
    try:
        offset = rigid_offset(predicted, measured)
    except RegistrationError as exc:
        return {"note": f"no rigid fit: {exc}", "ratio": 1.0, "shift_mm": float("nan"), "rotation_deg": float("nan"),
                "rms_mm": float("nan"), "rms_after_fit_mm": float("nan")}
    offset.pop("measured_T_predicted")
    return offset


def error_stats(predicted, dataset: Dataset) -> dict:
    """Position-error statistics (III.24) against the measured (and, in simulations, the true) positions [mm]."""
    out = {"measured": error_statistics(delta_e(predicted, dataset.positions))}
    if dataset.true_positions is not None:
        out["truth"] = error_statistics(delta_e(predicted, dataset.true_positions))
    return out


def used_std(noise: dict) -> float:
    """The σ [mm] of the evaluation: the one estimated from the residuals when finite, else the assumed one."""
    return noise["estimated_std_mm"] if np.isfinite(noise["estimated_std_mm"]) else noise["assumed_std_mm"]


def evaluate(inputs: ArmInputs, frame: WorkFrame, choice: Choice, result: CalibrationResult, weighting: dict,
             identification: Dataset, validation: Dataset | None, say) -> dict:
    """Stage 5: everything :class:`~kincal.arm.result.ArmCalibration` holds but the timings.

    The calibrated arm in the tracker frame (:func:`calibrated_robots`), the position errors of
    every arm (III.24), the estimated noise and the validation noise floor, the self-checks, the
    base frame and SMR offset with their σ's, the full-pose facts and the orientation errors.
    """
    say("evaluation: position errors before and after, noise floor")
    source = str(identification.source or "")
    full_pose = full_pose_report(result, choice)
    models = calibrated_robots(inputs, frame, choice, result, source, full_pose)
    calibrated = models["calibrated"]
    sets = {"identification": identification} | ({} if validation is None else {"validation": validation})
    errors, per_pose = position_errors(models, sets)
    rss = None if full_pose is None else float(np.sum(per_pose["identification"]["calibrated"] ** 2))
    noise = estimated_noise(inputs, frame, choice, result, weighting, getattr(identification, "position_std", None),
                            rss)
    floor = noise_floor_report(choice, result, frame, noise)
    noise.pop("covariance")
    alarms, frames = calibration_alarms(inputs, result, noise, errors, floor, models, identification, validation)
    groups, registration = inputs.groups, frame.registration
    return dict(
        robot=inputs.robot, start_robot=models.get("registered", inputs.described), calibrated=calibrated,
        result=result, selection=choice.selection, groups=groups, registration=registration,
        base=base_report(result, choice.model, calibrated, registration) if "base" in groups else None,
        smr=smr_report(result, choice.model, inputs.robot, calibrated) if "smr" in groups else None,
        errors=errors, delta_e=per_pose, noise_floor=floor, measurement_std=used_std(noise), noise=noise,
        alarms=alarms, identification_source=source,
        validation_source=None if validation is None else str(validation.source or ""), full_pose=full_pose,
        orientation_errors=orientation_report(inputs, models, identification, validation, full_pose, say),
        frames=frames, description=inputs.description)


def full_pose_report(result: CalibrationResult, choice: Choice) -> dict | None:
    """``ArmCalibration.full_pose``: probe rotation, compliance, variance components, selection facts."""
    fmodel = choice.full_model
    if fmodel is None:
        return None
    used, x, p = bool(result.options["full_pose"]), result.estimate, fmodel.n_geometric
    tool = fmodel.tool_rotation_at(x)
    joints = fmodel.compliance_joints
    k, k_std = x[p + 3:], np.sqrt(np.clip(np.diag(result.covariance)[p + 3:], 0, None))
    deflections = fmodel.deflections(x)
    tau_p, tau_o = result.history["tau"][-1]
    return {
        "used": used,
        "compliance": None if not joints else {
            "joints": list(joints),
            "k_rad_per_m": {f"q{j}": float(v) for j, v in zip(joints, k)},
            "k_std_rad_per_m": {f"q{j}": float(v) for j, v in zip(joints, k_std)},
            "max_deflection_deg": {f"q{j}": float(np.abs(deflections[:, i]).max() / DEG)
                                   for i, j in enumerate(joints)},
            "model": "dq_j = k_j g_j(q), g_j the lever [m] of a unit weight at the flange about joint j "
                     "(kincal.model.compliance); stored in robot.toml ([compliance]) and applied by every command"},
        "tool_rotation": tool,
        "tool_rpy_deg": matrix_to_rpy(tool) / DEG,
        "tool_rotation_frame": "probe frame in the flange frame, R = Rz(yaw) Ry(pitch) Rx(roll)",
        **choice.facts,
        "variance_components": {
            "estimated": bool(result.options["variance_components"]), "position_only": not used,
            "tau_position_mm": float(tau_p), "tau_orientation_deg": float(tau_o) / DEG if used else None,
            "note": "extra standard deviation per group added to the per-point σ (s² = σ² + τ²), estimated "
                    "from the residuals; it weighs positions [mm] against orientations [rad]"},
        "weighted_rss": float(result.history["weighted_rss"][-1]),
        "dof": int(fmodel.n_poses * 3 * (2 if used else 1) - int(result.mask.sum())),
    }


def calibrated_robots(inputs: ArmInputs, frame: WorkFrame, choice: Choice, result: CalibrationResult,
                      identification_source: str, full_pose: dict | None) -> dict:
    """The arms evaluated, in the tracker frame: ``nominal`` (as given), ``registered`` (when the base frame
    was registered: the start) and ``calibrated`` (DH, SMR, base frame, compliance and notes updated)."""
    robot, groups, selection, description = inputs.robot, inputs.groups, choice.selection, inputs.description
    work_calibrated = choice.model.robot_at(result.estimate[: choice.model.n_params])
    registration = frame.registration
    base = work_calibrated.base if registration is None else registration["tracker_T_base0"] @ work_calibrated.base
    note = (f"calibrated by kincal ({inputs.method}, groups {', '.join(groups)}) from "
            f"{identification_source or 'a dataset'}; {len(selection.fixed)} parameter(s) fixed at nominal: "
            f"{', '.join(selection.fixed_names) or 'none'}")
    notes = dict(robot.notes)
    notes["calibration"] = note if description is None else f"{note}; {description['note']}"
    compliance = frame.kept_compliance
    if (full_pose or {}).get("compliance"):
        identified = full_pose["compliance"]
        compliance = {j: identified["k_rad_per_m"][f"q{j}"] for j in identified["joints"]}
    models = {"nominal": robot}
    if registration is not None:
        models["registered"] = inputs.described.replace(base=registration["tracker_T_base0"])
    models["calibrated"] = work_calibrated.replace(name=robot.name, base=base, notes=notes, compliance=compliance)
    return models


def position_errors(models: dict, sets: dict) -> tuple[dict, dict]:
    """``({set: {model: stats}}, {set: {model: Δe (M,)}})`` of every arm at the joints it reaches [mm]."""
    errors, per_pose = {}, {}
    for label, data in sets.items():
        errors[label], per_pose[label] = {}, {}
        for key, arm in models.items():
            predicted = smr_positions(arm, actual_joints(arm, data.joints))
            errors[label][key] = error_stats(predicted, data)
            per_pose[label][key] = delta_e(predicted, data.positions)
    return errors, per_pose


def estimated_noise(inputs: ArmInputs, frame: WorkFrame, choice: Choice, result: CalibrationResult,
                    weighting: dict, position_std, residual_sum_of_squares: float | None) -> dict:
    """Assumed and estimated measurement σ [mm] (:attr:`~kincal.arm.result.ArmCalibration.noise`).

    The estimate is the residual σ ``sqrt(RSS / (3M − p))`` of the least-squares fit of the
    selected parameters: the method's own for ``lm`` with the plain loss, else ``lm`` started from
    the method's estimate (so a failed method does not inflate it).  ``residual_sum_of_squares``
    [mm²]: the position RSS of a model positions-only ``lm`` cannot refit (full pose, compliance).
    """
    options, method, groups = weighting["noise_options"], inputs.method, inputs.groups
    data = frame.identification.replace(position_std=position_std)
    model, selected = choice.model, choice.selection.selected[: choice.model.n_params]
    problem = Problem(model=model, measured=data.positions, mask=selected, rng=np.random.default_rng(0),
                      position_std=position_std)
    noise = measurement_noise(problem, options.get("measurement_std"), options.get("measurement_covariance"))
    rss = residual_sum_of_squares
    if rss is None:
        fit = result
        if method != "lm" or options.get("loss", "linear") != "linear":
            keep = {k: options[k] for k in ("measurement_std", "measurement_covariance") if k in options}
            try:
                fit = calibrate(frame.robot, data, "lm", identify=groups, mask=selected, start=result.estimate, **keep)
            except (ValueError, ArithmeticError, np.linalg.LinAlgError):
                fit = result
        rss = float(np.sum((data.positions - model.positions(fit.estimate)) ** 2))
    dof = data.positions.size - int(choice.selection.selected.sum())
    estimated = float(np.sqrt(rss / dof)) if dof > 0 else float("nan")
    assumed = float(np.sqrt(np.mean(noise.std**2)))
    out = {"assumed_std_mm": assumed, "estimated_std_mm": estimated,
           "ratio": estimated / assumed if np.isfinite(estimated) else None,
           "source": inputs.noise_source, "per_point": noise.per_point,
           "note": "estimated = sqrt(RSS / (3M - p)) of the least-squares fit of the selected parameters",
           "covariance": noise.covariance}
    if weighting["model_error_std_mm"] is not None:
        out["model_error_std_mm"] = weighting["model_error_std_mm"]
        out["weights"] = ("each point weighted by sqrt(σ_point² + τ²), σ_point the file's, τ the model-error σ "
                          "estimated from the residuals (Σ r²/(σ² + τ²) = 3M − p, refitted until τ settles)")
    return out


def noise_floor_report(choice: Choice, result: CalibrationResult, frame: WorkFrame, noise: dict) -> dict | None:
    """Validation noise floor of the selected set (:func:`kincal.analysis.metrics.noise_floor`) at the σ
    estimated from the identification residuals, and ``at_assumed`` [mm]; None without validation."""
    if frame.validation is None:
        return None
    model = choice.model
    sigma = used_std(noise)
    x, selected = result.estimate[: model.n_params], choice.selection.selected[: model.n_params]
    J = model.jacobian(x)[..., selected]
    Jv = model.for_joints(frame.validation.joints).jacobian(x)[..., selected]
    R_assumed = noise["covariance"]
    R_used = (sigma / noise["assumed_std_mm"]) ** 2 * R_assumed

    def floor(R):
        return noise_floor(J, Jv, R, R_validation=R.mean(axis=0) if R.ndim == 3 else R)

    used, assumed = floor(R_used), floor(R_assumed)
    return {"measurement_std_mm": sigma, "assumed_std_mm": noise["assumed_std_mm"],
            "rms_vs_truth_mm": used["rms_vs_truth"], "rms_vs_measured_mm": used["rms_vs_measured"],
            "at_assumed": {"rms_vs_truth_mm": assumed["rms_vs_truth"], "rms_vs_measured_mm": assumed["rms_vs_measured"]},
            "note": "validation RMS of an efficient estimator of the selected parameters at the noise level "
                    "estimated from the identification residuals (Fisher information at the estimate, "
                    "kincal.analysis.metrics.noise_floor); at_assumed: the same at the assumed noise"}


def calibration_alarms(inputs: ArmInputs, result: CalibrationResult, noise: dict, errors: dict, floor,
                       models: dict, identification: Dataset, validation: Dataset | None) -> tuple[list, dict]:
    """The method's alarms, the data's noise alarm, the validation and frame checks; and the frame fits.

    The method's residual against the noise and the data's own σ are one question: the data's alarm
    replaces the method's when both fire.  A method whose covariance scales with the residual
    variance (least squares with ``sigma="estimate"``, full pose with its variance components) does
    not hang on the σ assumed: a residual above it is reported (``noise["consequence"]``), not an alarm.
    """
    data_alarm = data_noise_alarm(noise)
    alarms = [a for a in result.alarms if not (data_alarm is not None and a.code == "noise-mismatch"
                                                and (a.value > 1) == (data_alarm.value > 1))]
    alarms += ([data_alarm] if data_alarm is not None else []) + validation_alarms(errors)
    noise["consequence"] = None
    full_pose = inputs.estimator == "full-pose"
    if (result.options.get("variance_components", True) if full_pose
            else inputs.method in ("lm", "lse") and result.options.get("sigma", "estimate") == "estimate"):
        high = [a for a in alarms if a.code == "noise-mismatch" and a.value is not None and a.value > 1]
        alarms = [a for a in alarms if a not in high]
        if high or inputs.noise_source == "default":
            how = ("the full-pose solver adds an estimated model-error σ (τ) to every point's σ" if full_pose
                   else f"{inputs.method} scales its covariance by the residual variance")
            noise["consequence"] = (
                f"σ estimated from the residuals: {noise['estimated_std_mm']:.3g} mm against "
                f"{noise['assumed_std_mm']:.3g} mm assumed ({noise_source_label(noise['source'])}); {how}, so the "
                "estimate, its reported σ's and the noise floor hold at the estimated level whatever was assumed "
                "(the assumed σ only weighs the poses against each other). A residual far above the tracker's "
                "noise is what the geometric model leaves (joint offsets, compliance, temperature), not a failed fit.")
    frames = {}
    calibrated = models["calibrated"]
    if validation is not None:
        frames["validation"] = frame_check(smr_positions(calibrated, actual_joints(calibrated, validation.joints)),
                                           validation.positions)
        frame = frame_alarm(frames["validation"], data=f"validation set {validation.source or ''}".strip(),
                            command=f"kincal validate DIR/robot.toml {validation.source or 'VALIDATION.csv'} "
                                    "--identify base --out DIR2")
        alarm = validation_error_alarm(errors, None if floor is None else floor["rms_vs_measured_mm"])
        alarms += [a for a in (frame, alarm) if a is not None]
    if "base" not in inputs.groups:
        # The robot file's base frame is trusted: do the identification data agree? The start model against
        # a rigid fit of itself (the fitted model would absorb part of a frame offset).
        robot = inputs.robot
        frames["identification"] = frame_check(smr_positions(robot, actual_joints(robot, identification.joints)),
                                               identification.positions)
        frame = frame_alarm(frames["identification"], threshold=FRAME_START_RATIO,
                            data=f"identification set {identification.source or ''}".strip(),
                            command="identify the base frame too (kincal calibrate ... --identify base,"
                                    + ",".join(g if g != "smr" else "tool" for g in inputs.groups) + ")")
        alarms += [frame] if frame is not None else []
    return alarms, frames


def _base_frame(T: np.ndarray) -> dict:
    """``tracker_T_base`` (4, 4), its translation [mm] and roll, pitch, yaw [deg] with their convention."""
    return {"tracker_T_base": T, "translation_mm": T[:3, 3], "rpy_deg": matrix_to_rpy(T) / DEG,
            "rpy_convention": RPY_CONVENTION}


def base_report(result: CalibrationResult, model: CalibrationModel, calibrated: Robot,
                registration: dict | None) -> dict:
    """Final ``tracker_T_base`` with first-order standard deviations in the tracker frame."""
    part = model.slices["base"]
    est = result.estimate[part]
    cov = None if result.covariance is None else result.covariance[part, part]
    out = {**_base_frame(calibrated.base), "perturbation": {n: float(v) for n, v in zip(BASE_NAMES, est)},
           "perturbation_frame": "registered base frame" if registration is not None else "world frame of the robot file"}
    if cov is not None:
        # Small perturbations of the working frame: dp_tracker = R0 dt, dθ_tracker = R0 dθ (first order).
        R0 = np.eye(3) if registration is None else registration["tracker_T_base0"][:3, :3]

        def diagonal_std(c):
            return np.sqrt(np.clip(np.diag(c), 0.0, None))

        out["perturbation_std"] = {n: float(s) for n, s in zip(BASE_NAMES, diagonal_std(cov))}
        out["translation_std_mm"] = diagonal_std(R0 @ cov[:3, :3] @ R0.T)
        out["rotation_std_deg"] = diagonal_std(R0 @ cov[3:, 3:] @ R0.T) / DEG
        out["std_note"] = ("first-order standard deviations of the translation and of small rotations about the "
                           "tracker axes; base parameters merged with DH parameters estimate their combination")
    return out


def refitted_base_report(robot: Robot, tracker_T_base: np.ndarray, predicted, frame: dict) -> dict:
    """``ArmValidation.base``: the re-fitted base frame and its change from the saved one."""
    change = tracker_T_base @ invert_transform(robot.base)
    centroid = predicted.mean(axis=0)
    return {**_base_frame(tracker_T_base), "saved_tracker_T_base": robot.base,
            "shift_at_centroid_mm": float(np.linalg.norm(apply_transform(change, centroid) - centroid)),
            "rotation_change_deg": frame["rotation_deg"],
            "method": "closed-form rigid fit (Kabsch) of the robot's SMR positions in its base frame onto the "
                      "measurements: the least-squares base frame"}


def smr_report(result: CalibrationResult, model: CalibrationModel, robot: Robot, calibrated: Robot) -> dict:
    """Nominal, calibrated and deviation of the SMR offset, with σ [mm]."""
    part, std = model.slices["smr"], result.std
    return {"nominal_mm": robot.smr, "calibrated_mm": calibrated.smr, "deviation_mm": result.estimate[part],
            "std_mm": None if std is None else std[part]}


def evaluate_orientations(models: dict, sets: dict, fit_set: str, tool_rotations: dict | None = None) -> dict:
    """Orientation errors [deg] of several arms (tracker frame) on full-pose datasets, at the joints they reach.

    A model whose tool rotation ``tool_rotations`` does not give (positions-only models do not
    identify the probe's orientation) has it fitted in closed form on ``sets[fit_set]``.

    Returns
    -------
    dict
        ``{set: {model: stats}}`` (:func:`kincal.analysis.metrics.error_statistics` of the per-pose
        angle [deg]) and ``"tool_rotation_source"``.
    """
    tool_rotations, source = dict(tool_rotations or {}), {}
    fit = sets[fit_set]
    for name, robot in models.items():
        if name not in tool_rotations:
            tool_rotations[name] = fit_constant_rotation(
                flange_rotations(robot, actual_joints(robot, fit.joints)), rpy_to_matrix(fit.orientations))
            source[name] = f"fitted in closed form on the {fit_set} poses"
        else:
            source[name] = "identified"
    out: dict = {"tool_rotation_source": source}
    for label, data in sets.items():
        out[label] = {}
        for name, robot in models.items():
            predicted = flange_rotations(robot, actual_joints(robot, data.joints)) @ tool_rotations[name]
            out[label][name] = error_statistics(angle_between(predicted, rpy_to_matrix(data.orientations))
                                                / DEG)
    return out


def orientation_report(inputs: ArmInputs, models: dict, identification: Dataset, validation: Dataset | None,
                       full_pose: dict | None, say) -> dict | None:
    """Orientation errors of every arm when the data have orientations (None otherwise)."""
    if identification.orientations is None:
        return None
    known = {"calibrated": full_pose["tool_rotation"]} if (full_pose or {}).get("used") else None
    sets = {"identification": identification}
    if validation is not None and validation.orientations is not None:
        sets["validation"] = validation
    out = evaluate_orientations(models, sets, "identification", known)
    if not inputs.use_full_pose:
        why = "orientation=off" if inputs.method == "lm" else f"full-pose identification is lm only, not {inputs.method}"
        out["note"] = f"the data have orientations but the identification used positions only ({why})"
        say(f"note: {out['note']}")
    return out
