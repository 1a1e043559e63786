"""Calibrate your own arm: tracker frame, tool offset and DH deviations together.

A laser tracker measures in its own frame, the SMR sits in a nest whose
position on the flange is known to a few millimetres, and the DH table is
nominal.  :func:`calibrate_arm` is the whole workflow behind
``kincal calibrate``:

0. **Description**: a standard-DH arm whose consecutive axes are (nearly)
   parallel is described in modified DH with Hayati's beta at those joints
   (:func:`kincal.model.conventions.hayati_description`: the same SMR positions),
   since a tilt of a parallel axis has no small standard-DH deviation; it is
   calibrated and written so, and :attr:`ArmCalibration.description` says so
   (with the base and tool groups identified, which absorb the parameters
   the two conventions do not share; else it stays as given, and says why).
   A modified-DH arm is calibrated as described (its robot file may set
   ``hayati = true`` at a joint).
1. **Initial guess of the base frame** (when ``"base"`` is identified): the
   closed-form registration (:func:`kincal.analysis.registration.register_points`) of
   the nominal SMR positions (robot base frame) onto the measured ones
   (tracker frame) gives ``tracker_T_base⁰``.  The measurements are expressed
   in that registered base frame, ``y' = (tracker_T_base⁰)⁻¹ y`` (a rigid map:
   an isotropic noise covariance is unchanged, a full one is rotated), so the
   six base parameters of the model are a *small* perturbation of the
   registered frame, ``base⁰_T_base = Trans(t) Rz(rz) Ry(ry) Rx(rx)`` about the
   registered base origin, and every solver starts close.  The final frame is
   the composition ``tracker_T_base = tracker_T_base⁰ · base⁰_T_base``.
2. **Identifiable set** (:func:`~kincal.calibration.selection.select_parameters`): QR with column pivoting
   (:func:`scipy.linalg.qr`, ``pivoting=True``) of the column-scaled stacked
   Jacobian (III.7) at the start point, group by group in a priority order —
   base frame first, then the SMR offset, then the DH deviations — so a DH
   parameter whose effect a frame parameter already has is the one fixed
   (``alpha0, a0, d1, theta1`` of a modified-DH arm merge into the base frame,
   ``d6`` and ``theta6`` into the SMR offset, ``d3`` into ``d2`` where axes 2
   and 3 are parallel).  Each fixed parameter keeps its nominal value and is
   reported with the dependent combination that moves no measured point
   (e.g. ``theta1 - base_rz``): its deviation is absorbed by the parameters
   of that combination, which therefore estimate *combinations* of physical
   deviations, not the physical values alone.
3. **Identification** with any registered method
   (:func:`kincal.calibration.calibrate`) on the selected parameters.
4. **Evaluation**: position errors (III.24) in the tracker frame, on the
   identification and validation sets, for the nominal arm as given, the
   nominal arm in the registered frame, and the calibrated arm; the
   validation noise floor (:func:`kincal.analysis.metrics.noise_floor`) of the
   selected set.

**Full pose** (data with orientations, method ``lm``; ``orientation=``):
steps 2–3 use positions and orientations together, the probe's rotation in
the flange frame joins the parameters, and the report adds orientation errors
and the parameters only orientations make identifiable
(:mod:`kincal.calibration.full_pose`).  The ``compliance`` group (gravity-
induced joint deflection) takes the same solver, with or without orientations.

Units: mm and rad.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from kincal.analysis import identifiability
from kincal.calibration.alarms import (FRAME_START_RATIO, outcome, data_noise_alarm, frame_alarm, measurement_alarms, validation_alarms,
                                      validation_error_alarm)
from kincal.calibration import full_pose as fp
from kincal.calibration.spec import measurement_noise
from kincal.calibration.base import (CalibrationResult, Problem, calibrate, method_defaults, method_function, resolve_mask,
                                    uses_field)
from kincal.calibration.selection import (DEFAULT_PRIORITY, FixedParameter, ParameterSelection, parse_groups,
                                         priority_order, select_parameters)
from kincal.calibration.spec import SPEC_FIELDS, is_trivial, spec_options
from kincal.model.compliance import actual_joints
from kincal.model.conventions import PARALLEL_AXES_RAD, hayati_description
from kincal.formats.dataset import Dataset
from kincal.io.json import to_jsonable
from kincal.model.kinematics import smr_positions
from kincal.analysis.metrics import delta_e, error_statistics, noise_floor
from kincal.model.error_model import BASE_NAMES, SMR_NAMES, CalibrationModel
from kincal.analysis.registration import RegistrationError, apply_transform, register_points, rigid_offset
from kincal.model.orientation import matrix_to_rpy
from kincal.model.robot import Robot
from kincal.formats.robots import load_robot
from kincal.model.transforms import invert_transform
from kincal.units import angle_factor

_RAD_PER_DEG = angle_factor("deg")  # deg -> rad; rad / _RAD_PER_DEG -> deg (tables and reports)

__all__ = [
    "ArmCalibration",
    "ArmValidation",
    "CalibrationFailure",
    "calibrate_arm",
    "validate_arm",
]

#: Default prior standard deviations of the frame parameters for the methods
#: that use the one default prior (``prior_std`` in their signature, not
#: ``ekf-memoir``'s or ``ekf+pf``'s memoir settings): an SMR nest and a registered base
#: frame are known to millimetres, not to the tenths a DH length deviates by.
FRAME_PRIOR_STD_MM = 10.0

class CalibrationFailure(RuntimeError):
    """The identification ran but produced no usable result (non-finite estimate...)."""


# ---------------------------------------------------------------------------
# The workflow
# ---------------------------------------------------------------------------


@dataclass(eq=False)
class ArmCalibration:
    """Everything :func:`calibrate_arm` found (see its docstring).

    Attributes
    ----------
    robot : Robot
        The nominal arm as given.
    start_robot : Robot
        The nominal arm in the registered base frame (the solvers' start), tracker frame, in the
        description calibrated (see ``description``).
    calibrated : Robot
        The calibrated arm (same name, DH table, SMR offset and base frame
        updated), tracker frame, in the description calibrated (see
        ``description``); write it with :func:`kincal.formats.robot_file.write_robot_file`.
    result : CalibrationResult
        Of the identification, in the model's frame (parameters relative to
        ``start_robot``; base parameters in the registered base frame).
    selection : ParameterSelection
    groups : tuple of str
    registration : dict or None
        ``tracker_T_base0`` (4, 4) [mm], ``rms_mm`` of the registration residuals.
    base : dict or None
        Final ``tracker_T_base`` and its uncertainty (see :meth:`base_frame`).
    smr : dict or None
        Final SMR offset [mm] and standard deviations.
    errors : dict
        ``{set: {model: {reference: stats}}}`` with set in identification,
        validation; model in nominal, registered, calibrated; reference in
        measured, truth (simulations).
    delta_e : dict
        ``{set: {model: (M,) array}}`` per-pose Δe against the measurements [mm].
    noise_floor : dict or None
        ``measurement_std_mm`` (the σ used: the one estimated from the data),
        ``assumed_std_mm``, ``rms_vs_truth_mm``, ``rms_vs_measured_mm`` on
        validation, and ``at_assumed`` (the same at the assumed σ).
    measurement_std : float
        σ [mm] used for the noise floor (estimated from the identification residuals).
    noise : dict
        ``assumed_std_mm`` (what the method used), ``estimated_std_mm`` (residual
        σ of the least-squares fit of the selected parameters, ``sqrt(RSS / (3M − p))``),
        ``ratio``, ``source`` of the assumed value.
    alarms : list of Alarm
        Failed self-checks (:mod:`kincal.calibration.alarms`), of the method's
        result and of the validation set; empty for a good calibration.
    timings : dict
        Seconds per stage.
    full_pose : dict or None
        When identified from positions and orientations
        (:func:`kincal.calibration.full_pose.identify_full_pose`): the probe
        rotation, the variance components, the parameters identifiable only
        with orientations.
    orientation_errors : dict or None
        When the data have orientations: ``{set: {model: stats}}`` of the
        per-pose orientation error [deg]
        (:func:`kincal.calibration.full_pose.evaluate_orientations`).
    frames : dict
        ``{"validation": offset}`` (and ``"identification"`` when the base
        frame is not identified): the best rigid fit of the calibrated arm's
        predictions onto the measurements
        (:func:`kincal.analysis.registration.rigid_offset`: ``shift_mm``,
        ``rotation_deg``, ``rms_mm``, ``rms_after_fit_mm``, ``ratio``), the
        ``frame-mismatch`` alarm's evidence.
    description : dict or None
        For a standard-DH arm with parallel axes (stage 0): ``convention``
        and ``hayati_joints`` calibrated, ``given_convention``,
        ``parallel_tolerance_rad`` and a one-line ``note``.
    """

    robot: Robot
    start_robot: Robot
    calibrated: Robot
    result: CalibrationResult
    selection: ParameterSelection
    groups: tuple
    registration: dict | None
    base: dict | None
    smr: dict | None
    errors: dict
    delta_e: dict
    noise_floor: dict | None
    measurement_std: float
    noise: dict = field(default_factory=dict)
    alarms: list = field(default_factory=list)
    identification_source: str = ""
    validation_source: str | None = None
    timings: dict = field(default_factory=dict)
    full_pose: dict | None = None
    orientation_errors: dict | None = None
    frames: dict = field(default_factory=dict)
    description: dict | None = None

    def parameter_rows(self) -> list[dict]:
        """One row per model parameter: name, unit, status, estimate, std, reason."""
        std = self.result.std
        rows = []
        for i, (name, unit) in enumerate(zip(self.result.names, self.result.units)):
            identified = bool(self.result.mask[i])
            fixed = None if identified else next(f for f in self.selection.fixed if f.name == name)
            rows.append({
                "name": name,
                "unit": unit,
                "status": "identified" if identified else ("merged" if fixed.kind == "merged" else "fixed"),
                "estimate": float(self.result.estimate[i]),
                "std": float(std[i]) if (std is not None and identified) else None,
                "reason": "" if identified else fixed.reason,
                "merged_into": [] if identified else list(fixed.partners),
            })
        return rows

    def summary(self) -> dict:
        """JSON-ready summary (no per-pose arrays)."""
        res = self.result.summary()
        success, message = outcome(self.alarms)
        return to_jsonable({
            "schema": "kincal-calibration/2",
            "success": success,
            "message": message,
            "robot": self.robot.name,
            "convention": self.calibrated.convention,
            "identification": self.identification_source,
            "validation": self.validation_source,
            "method": self.result.method,
            "options": res["options"],
            "groups": list(self.groups),
            "frame_note": ("parameters are deviations from the start robot; base_* are a perturbation of "
                           "the registered base frame, base0_T_base = Trans(x, y, z) Rz(rz) Ry(ry) Rx(rx)")
            if self.registration else "parameters are deviations from the robot as given",
            "registration": None if self.registration is None else {
                "tracker_T_base0": self.registration["tracker_T_base0"],
                "rms_mm": self.registration["rms_mm"],
                "max_mm": self.registration["max_mm"],
            },
            "selection": self.selection.as_dict(),
            "mask": list(self.selection.selected_names),
            "parameters": self.parameter_rows(),
            "deviations": {r["name"]: {"estimate": r["estimate"], "std": r["std"], "unit": r["unit"],
                                       "identified": r["status"] == "identified"} for r in self.parameter_rows()},
            "base": self.base,
            "smr": self.smr,
            "position_errors_mm": self.errors,
            "noise_floor": self.noise_floor,
            "noise": self.noise,
            "alarms": [alarm.as_dict() for alarm in self.alarms],
            "diagnostics": res["diagnostics"],
            "run_time_s": res["run_time_s"],
            "timings_s": self.timings,
            "full_pose": self.full_pose,
            "orientation_errors_deg": self.orientation_errors,
            "frame_check": self.frames,
            "description": self.description,
        })


def _frame_check(predicted, measured) -> dict:
    """:func:`kincal.analysis.registration.rigid_offset` without its matrix (JSON-ready); ratio 1 when undetermined."""
    try:
        offset = rigid_offset(predicted, measured)
    except RegistrationError as exc:
        return {"note": f"no rigid fit: {exc}", "ratio": 1.0, "shift_mm": float("nan"), "rotation_deg": float("nan"),
                "rms_mm": float("nan"), "rms_after_fit_mm": float("nan")}
    offset.pop("measured_T_predicted")
    return offset


def _stats(predicted, dataset: Dataset) -> dict:
    out = {"measured": error_statistics(delta_e(predicted, dataset.positions))}
    if dataset.true_positions is not None:
        out["truth"] = error_statistics(delta_e(predicted, dataset.true_positions))
    return out


def _diagonal_std(cov3) -> np.ndarray:
    return np.sqrt(np.clip(np.diag(cov3), 0.0, None))


def _base_report(result: CalibrationResult, model: CalibrationModel, calibrated: Robot,
                 registration: dict | None) -> dict:
    """Final tracker_T_base with standard deviations expressed in the tracker frame."""
    est = result.estimate[model.slices["base"]]
    cov = None if result.covariance is None else result.covariance[model.slices["base"], model.slices["base"]]
    T = calibrated.base
    # Small perturbations of the working frame: dp_tracker = R0 dt, dθ_tracker = R0 dθ (first order).
    R0 = np.eye(3) if registration is None else registration["tracker_T_base0"][:3, :3]
    out = {
        "tracker_T_base": T,
        "translation_mm": T[:3, 3],
        "rpy_deg": matrix_to_rpy(T) / _RAD_PER_DEG,
        "rpy_convention": "R = Rz(yaw) Ry(pitch) Rx(roll), angles (roll, pitch, yaw)",
        "perturbation": {n: float(v) for n, v in zip(BASE_NAMES, est)},
        "perturbation_frame": "registered base frame" if registration is not None else "world frame of the robot file",
    }
    if cov is not None:
        out["perturbation_std"] = {n: float(s) for n, s in zip(BASE_NAMES, np.sqrt(np.clip(np.diag(cov), 0, None)))}
        out["translation_std_mm"] = _diagonal_std(R0 @ cov[:3, :3] @ R0.T)
        out["rotation_std_deg"] = _diagonal_std(R0 @ cov[3:, 3:] @ R0.T) / _RAD_PER_DEG
        out["std_note"] = ("first-order standard deviations of the translation and of small rotations about the "
                           "tracker axes; base parameters merged with DH parameters estimate their combination")
    return out


def _noise_to_work_frame(options: dict, rotation: np.ndarray, position_std, n_poses: int) -> None:
    """Express the measurement-noise options in the registered base frame (in place).

    An isotropic σ is the same in every frame; a per-axis or per-point σ is a
    diagonal covariance in the tracker frame and a full one, ``R0ᵀ C R0``, in
    the registered frame, so it is handed to the method as
    ``measurement_covariance``.
    """
    cov = options.get("measurement_covariance")
    std = options.get("measurement_std")
    if cov is None and std is None and position_std is not None:
        std = position_std
    if cov is None and std is not None:
        try:
            std = np.asarray(std, dtype=float)
        except (TypeError, ValueError):
            return  # the method names the bad option
        if std.ndim == 0 or std.shape not in ((3,), (n_poses,), (n_poses, 3)) or np.all(std == std.ravel()[0]):
            return  # isotropic (the same in every frame) or malformed (the method names it)
        if std.shape == (n_poses,) and n_poses != 3:
            std = std[:, None] * np.ones(3)
        cov = np.zeros(std.shape + (3,))
        cov[..., np.arange(3), np.arange(3)] = std**2
        options.pop("measurement_std", None)
    if cov is None:
        return
    cov = np.asarray(cov, dtype=float)
    options["measurement_covariance"] = rotation.T @ cov @ rotation


_NOISE_SOURCE_LABELS = {"default": "no σ given (neither -o measurement_std nor per-point σ in the file)",
                        "measurement_std": "-o measurement_std", "measurement_covariance": "-o measurement_covariance",
                        "dataset": "the file's per-point σ"}


def noise_source_label(source: str) -> str:
    """Where the assumed measurement σ came from, for a person (``ArmCalibration.noise["source"]``)."""
    return _NOISE_SOURCE_LABELS.get(source, source)


def _covariance_scaled(method: str, options: dict, full_pose_info) -> bool:
    """Whether the method's covariance is scaled by the residual variance (least squares, ``sigma="estimate"``,
    or the full-pose solver with its variance components): its estimate and σ's do not hang on the σ assumed."""
    if full_pose_info is not None:
        return bool(options.get("variance_components", True))
    return method in ("lm", "lse") and options.get("sigma", "estimate") == "estimate"


def _scaled_noise_note(method: str, noise: dict, full_pose_info) -> str:
    how = ("the full-pose solver adds an estimated model-error σ (τ) to every point's σ" if full_pose_info is not None
           else f"{method} scales its covariance by the residual variance")
    return (f"σ estimated from the residuals: {noise['estimated_std_mm']:.3g} mm against {noise['assumed_std_mm']:.3g} mm "
            f"assumed ({noise_source_label(noise['source'])}); {how}, so the estimate, its reported σ's and the noise "
            "floor hold at the estimated level whatever was assumed (the assumed σ only weighs the poses against "
            "each other). A residual far above the tracker's noise is what the geometric model leaves (joint "
            "offsets, compliance, temperature), not a failed fit.")


def _model_error_std(robot: Robot, data: Dataset, groups, mask, position_std, rotation, *, rounds: int = 10,
                     tol: float = 1e-3) -> float:
    """Model-error σ τ [mm] added to the file's per-point σ: ``Σ r²/(σ_k² + τ²) = 3M − p`` at the ``lm`` fit.

    The variance-component estimate of the full-pose path
    (:mod:`kincal.calibration.full_pose`) for positions: ``lm`` with weights
    ``1 / (σ_k² + τ²)``, τ re-estimated from its residuals until it settles.

    Parameters
    ----------
    robot, data
        The working robot and data (registered base frame when ``rotation`` is given).
    groups, mask
        The identified groups and the selected parameters.
    position_std : ndarray, shape (M, 3)
        The file's σ per tracker axis [mm].
    rotation : ndarray, shape (3, 3) or None
        Tracker-to-working rotation ``R0`` of the registration (σ is per tracker axis).
    """

    model = CalibrationModel(robot, data.joints, identify=groups)
    s2 = np.asarray(position_std, dtype=float) ** 2
    dof = data.positions.size - int(np.sum(mask))
    tau2 = 0.0
    for _ in range(rounds):
        std = np.sqrt(s2 + tau2)
        options: dict = {}
        if rotation is not None:
            _noise_to_work_frame(options, rotation, std, data.n_poses)
        fit = calibrate(robot, data.replace(position_std=std), "lm", identify=groups, mask=mask, **options)
        r = data.positions - model.positions(fit.estimate)
        if rotation is not None:
            r = r @ rotation.T  # back to the tracker axes, where σ is diagonal
        new = fp.variance_component((r ** 2).ravel(), s2.ravel(), dof)
        settled = abs(np.sqrt(new) - np.sqrt(tau2)) <= tol * max(np.sqrt(new), 1e-300)
        tau2 = new
        if settled:
            break
    return float(np.sqrt(tau2))


def _estimated_noise(result: CalibrationResult, robot: Robot, data: Dataset, groups, selection, options: dict,
                     method: str, residual_sum_of_squares: float | None = None) -> dict:
    """Assumed and estimated measurement σ [mm] (see :attr:`ArmCalibration.noise`).

    The estimate is the residual σ of the least-squares fit of the selected
    parameters (the method's own result for ``lm`` with the plain loss; else
    ``lm`` started from the method's estimate, so a failed method does not
    inflate it), ``sqrt(RSS / (3M − p))``.  ``residual_sum_of_squares`` [mm²]:
    the position RSS of a model that the positions-only ``lm`` cannot refit
    (full pose, compliance), used as it is.
    """

    model = CalibrationModel(robot, data.joints, identify=groups)
    problem = Problem(model=model, measured=data.positions, mask=selection.selected[: model.n_params],
                      rng=np.random.default_rng(0),
                      position_std=getattr(data, "position_std", None))
    noise = measurement_noise(problem, options.get("measurement_std"), options.get("measurement_covariance"))
    assumed = float(np.sqrt(np.mean(noise.std**2)))
    fit = result
    if residual_sum_of_squares is not None:
        rss = float(residual_sum_of_squares)
    elif method != "lm" or options.get("loss", "linear") != "linear":
        keep = {k: options[k] for k in ("measurement_std", "measurement_covariance") if k in options}
        try:
            fit = calibrate(robot, data, "lm", identify=groups, mask=selection.selected, start=result.estimate, **keep)
        except (ValueError, ArithmeticError, np.linalg.LinAlgError):
            fit = result
    if residual_sum_of_squares is None:
        rss = float(np.sum((data.positions - model.positions(fit.estimate)) ** 2))
    dof = data.positions.size - int(selection.selected.sum())
    estimated = float(np.sqrt(rss / dof)) if dof > 0 else float("nan")
    return {"assumed_std_mm": assumed, "estimated_std_mm": estimated,
            "ratio": estimated / assumed if np.isfinite(estimated) else None,
            "source": noise.source, "per_point": noise.per_point,
            "note": "estimated = sqrt(RSS / (3M - p)) of the least-squares fit of the selected parameters",
            "covariance": noise.covariance}


def calibrate_arm(robot, identification: Dataset, *, method: str = "lm", validation: Dataset | None = None,
                  identify=("dh", "smr", "base"), mask=None, select: bool = True, register: bool = True,
                  priority=DEFAULT_PRIORITY, rtol: float = identifiability.DEFAULT_RTOL,
                  rng: np.random.Generator | int | None = None, progress=None, orientation="auto",
                  **options) -> ArmCalibration:
    """Calibrate an arm from tracker measurements: base frame, SMR offset and DH deviations.

    Parameters
    ----------
    robot : Robot or str
        The nominal arm (built-in name or robot file); its ``base`` is ignored
        when the base frame is identified with ``register=True``.
    identification : Dataset
        Joint values and measured SMR positions in the tracker frame [rad, mm].
    method : str
        Identification method (:func:`kincal.calibration.available_methods`).
    validation : Dataset, optional
        Measurements not used for identification: the honest error statistics.
    identify : str or sequence of {"dh", "smr" (alias "tool"), "base"}
        Parameter groups.
    mask : None, bool array (p,) or parameter names
        Candidate parameters (default all of the groups).
    select : bool
        Choose the identifiable set automatically (:func:`~kincal.calibration.selection.select_parameters`);
        ``False`` hands every candidate to the method (rank-deficient
        directions are then handled by the method's own policy).
    register : bool
        With ``"base"`` in ``identify``: start from the closed-form
        registration of the nominal positions onto the measured ones.
    priority : sequence of group names
        Order in which the groups claim identifiable directions.
    rtol : float
        Rank tolerance of the selection.
    rng : numpy.random.Generator or int, optional
        For stochastic methods.
    progress : callable(str), optional
        Called with a one-line message at the start of every stage.
    orientation : {"auto", "on", "off"} or bool
        Full-pose identification (positions and orientations, weighted by
        their uncertainties; :mod:`kincal.calibration.full_pose`): ``"auto"``
        when the identification data have orientations and the method is
        ``lm``.  Its options are ``measurement_std``, ``orientation_std``
        [rad] (used where the file has no per-point σ) and
        ``variance_components``.  Orientation errors are reported whenever
        the data have orientations.
    **options
        Spec fields (:class:`~kincal.calibration.spec.IdentificationSpec`,
        or ``spec=`` one) and method options (e.g. ``measurement_std=0.01``).
        For the methods that use a prior (``prior_std`` in their signature)
        the SMR and base translation priors default to :data:`FRAME_PRIOR_STD_MM`.

    Returns
    -------
    ArmCalibration

    Raises
    ------
    ValueError
        Bad input (unknown group/method/option, data that do not match the robot,
        degenerate registration), before any identification.
    CalibrationFailure
        The method returned a non-finite estimate.
    """
    say = progress if progress is not None else (lambda message: None)
    timings: dict[str, float] = {}
    clock = time.perf_counter()

    def stage(name):
        nonlocal clock
        now = time.perf_counter()
        if timings:
            last = next(reversed(timings))
            timings[last] = now - clock
        timings[name] = 0.0
        clock = now

    robot = load_robot(robot)
    groups = parse_groups(identify)
    compliance = "compliance" in groups
    groups = tuple(g for g in groups if g != "compliance")
    described, description = _described(robot, groups)
    if compliance and method != "lm":
        raise ValueError(f"the compliance group is identified by method 'lm' only, not {method!r}")
    if compliance and "dh" not in groups:
        raise ValueError("the compliance group needs the dh group")
    method_function(method)  # unknown method: ValueError before anything runs
    options = spec_options(options.pop("spec", None), options)  # one flat set of options
    # Where the σ comes from, before the registration re-expresses a file's per-point σ as a covariance option.
    if options.get("measurement_covariance") is not None:
        noise_source = "measurement_covariance"
    elif options.get("measurement_std") is not None:
        noise_source = "measurement_std"
    else:
        noise_source = "dataset" if getattr(identification, "position_std", None) is not None else "default"
    for data, label in ((identification, "identification"), (validation, "validation")):
        if data is None:
            continue
        if not isinstance(data, Dataset):
            raise TypeError(f"{label} must be a kincal Dataset, got {type(data).__name__}")
        if data.joints.shape[1] != robot.n_joints:
            raise ValueError(f"{label} dataset {data.source!r} has {data.joints.shape[1]} joint columns; "
                             f"robot {robot.name!r} has {robot.n_joints} joints")
    order = priority_order(priority, groups)

    use_full_pose = fp.wants_full_pose(orientation, identification, method)
    compliance_joints = tuple(options.pop("compliance_joints", fp.DEFAULT_COMPLIANCE_JOINTS)) if compliance else ()
    full_pose_not_used = {}
    if use_full_pose or compliance:
        # the spec fields full-pose least squares has no use for: recorded, not refused
        for key in [k for k in options if k in SPEC_FIELDS and k not in fp.FULL_POSE_OPTIONS]:
            value = options.pop(key)
            if value is not None and not is_trivial(key, value):
                full_pose_not_used[key] = "full-pose least squares has no prior, start or process noise"
        unknown = [k for k in options if k not in fp.FULL_POSE_OPTIONS]
        if unknown:
            raise ValueError(f"full-pose identification has no option(s) {', '.join(unknown)} "
                             f"(its options: {', '.join(fp.FULL_POSE_OPTIONS)}); use orientation=off for "
                             "the positions-only methods and their options")

    # A robot file's compliance: re-identified from zero with the compliance group, else kept as it is
    # (the solvers see the rigid arm at the joints the compliant arm reaches).
    kept_compliance = {} if compliance else dict(robot.compliance)
    rigid = described.replace(compliance={})

    def reached(data):
        return data if data is None or not kept_compliance else data.replace(joints=actual_joints(robot, data.joints))

    # 1. Initial guess of the base frame.
    registration = None
    work_robot = rigid
    work_ident, work_valid = reached(identification), reached(validation)
    if "base" in groups and register:
        stage("registration")
        say(f"registration: nominal SMR positions onto {identification.n_poses} measured ones (closed form)")
        free = rigid.replace(base=np.eye(4))
        nominal = smr_positions(free, work_ident.joints)
        T0 = register_points(nominal, identification.positions)
        residual = delta_e(apply_transform(T0, nominal), identification.positions)
        registration = {"tracker_T_base0": T0, "rms_mm": float(np.sqrt(np.mean(residual**2))),
                        "max_mm": float(residual.max())}
        inverse = invert_transform(T0)

        def to_work(data):
            if data is None:
                return None
            true = None if data.true_positions is None else apply_transform(inverse, data.true_positions)
            return data.replace(positions=apply_transform(inverse, data.positions), true_positions=true)

        work_robot, work_ident, work_valid = free, to_work(work_ident), to_work(work_valid)
        if not (use_full_pose or compliance):  # the full-pose solver weights per axis as in the file
            _noise_to_work_frame(options, T0[:3, :3], getattr(identification, "position_std", None),
                                 identification.n_poses)

    # 2. Identifiable set.
    stage("selection")
    model = CalibrationModel(work_robot, work_ident.joints, identify=groups)
    try:
        candidates = resolve_mask(model, mask)
    except KeyError as exc:
        if description is None:
            raise
        raise KeyError(f"{exc.args[0]} ({description['note']})") from None
    say(f"selection: {int(candidates.sum())} candidate parameters, pivoted QR of the scaled Jacobian "
        f"({model.n_poses} poses)")
    J0 = model.jacobian()
    if select:
        tiers = [list(range(model.n_params)[model.slices[g]]) for g in order]
        selection = select_parameters(J0, model.names, candidates=candidates, tiers=tiers, rtol=rtol)
    else:
        fixed = tuple(FixedParameter(n, "excluded") for n, c in zip(model.names, candidates) if not c)
        selection = ParameterSelection(names=model.names, selected=candidates.copy(), fixed=fixed,
                                       rank=identifiability.analyse(J0[..., candidates],
                                                                    [n for n, c in zip(model.names, candidates) if c],
                                                                    rtol=rtol).rank,
                                       pivots={}, rtol=float(rtol))
    if use_full_pose or compliance:
        R_work = None if not use_full_pose else fp.dataset_rotations(
            identification, None if registration is None else registration["tracker_T_base0"][:3, :3])
        tiers = [list(range(model.n_params)[model.slices[g]]) for g in order]
        stage("identification")
        selection, result, full_pose_info = fp.identify_full_pose(
            model, work_ident, R_work, candidates, tiers, rtol=rtol, select=select, say=say,
            use_orientation=use_full_pose, compliance_joints=compliance_joints,
            positions_selection=selection if select else None, **options)
    elif not selection.selected.any():
        raise ValueError("no identifiable parameter among the candidates")
    if not (use_full_pose or compliance):
        full_pose_info = None
        say(f"selection: {int(selection.selected.sum())} identified, {len(selection.fixed)} fixed "
            f"({', '.join(selection.fixed_names) or 'none'})")

    # 3. Identification.
    if not (use_full_pose or compliance):
        # (not for a method with its own prior, ekf-memoir's MEMOIR: its P0 is the memoir's tuning)
        if uses_field(method, "prior_std") and method_defaults(method).prior_std is None \
                and options.get("prior_std") is None and options.get("prior_covariance") is None:
            frame_names = [n for n in model.names if n in SMR_NAMES or n in BASE_NAMES[:3]]
            if frame_names:
                options["prior_std"] = {n: FRAME_PRIOR_STD_MM for n in frame_names}
        stage("identification")
        noise_options = dict(options)  # the σ as given (the noise report compares the residual with it)
        weigh_model_error = noise_source == "dataset" and method_defaults(method).measurement_std is None
        if weigh_model_error:  # (not for a method with its own noise setting: the memoir's R is the memoir's)
            # The file's σ is the tracker's; the model leaves more. Weigh each point by σ ⊕ τ, τ estimated.
            rotation = None if registration is None else registration["tracker_T_base0"][:3, :3]
            model_error = _model_error_std(work_robot, work_ident, groups, selection.selected,
                                           identification.position_std, rotation)
            say(f"weights: the file's per-point σ plus a model-error σ τ = {model_error:.3g} mm estimated from the "
                "residuals")
            combined = np.sqrt(identification.position_std ** 2 + model_error ** 2)
            options.pop("measurement_covariance", None)
            work_ident = work_ident.replace(position_std=combined)
            if rotation is not None:
                _noise_to_work_frame(options, rotation, combined, identification.n_poses)
        say(f"identification: method {method} on {work_ident.n_poses} measurements, "
            f"{int(selection.selected.sum())} parameters")
        result = calibrate(work_robot, work_ident, method, identify=groups, mask=selection.selected, rng=rng, **options)
    else:
        noise_options, weigh_model_error = options, False
    if full_pose_not_used:
        result.options = {**result.options, "not_used": {**result.options.get("not_used", {}), **full_pose_not_used}}
    if not np.all(np.isfinite(result.estimate)):
        raise CalibrationFailure(f"method {method!r} returned a non-finite estimate")
    if result.covariance is not None and not np.all(np.isfinite(result.covariance)):
        raise CalibrationFailure(f"method {method!r} returned a non-finite covariance")

    # 4. The calibrated arm, in the tracker frame.
    stage("evaluation")
    say("evaluation: position errors before and after, noise floor")
    x_model = result.estimate[: model.n_params]  # full pose: the tool angles come after
    work_calibrated = model.robot_at(x_model)
    base = work_calibrated.base if registration is None else registration["tracker_T_base0"] @ work_calibrated.base
    note = (f"calibrated by kincal ({method}, groups {', '.join(groups)}) from {identification.source or 'a dataset'}; "
            f"{len(selection.fixed)} parameter(s) fixed at nominal: {', '.join(selection.fixed_names) or 'none'}")
    notes = dict(robot.notes)
    notes["calibration"] = note if description is None else f"{note}; {description['note']}"
    identified_compliance = (full_pose_info or {}).get("compliance")
    if identified_compliance:
        kept_compliance = {j: identified_compliance["k_rad_per_m"][f"q{j}"] for j in identified_compliance["joints"]}
    calibrated = work_calibrated.replace(name=robot.name, base=base, notes=notes, compliance=kept_compliance)
    start_robot = described if registration is None else described.replace(base=registration["tracker_T_base0"])
    models = {"nominal": robot, "registered": start_robot, "calibrated": calibrated}
    if registration is None:
        models.pop("registered")

    def joints_for(key, joints):
        """Every arm is evaluated at the joints it reaches (its compliance, if any: :mod:`kincal.model.compliance`)."""
        return actual_joints(models[key], joints)

    errors: dict = {}
    per_pose: dict = {}
    for label, data in (("identification", identification), ("validation", validation)):
        if data is None:
            continue
        errors[label] = {}
        per_pose[label] = {}
        for key, arm in models.items():
            predicted = smr_positions(arm, joints_for(key, data.joints))
            errors[label][key] = _stats(predicted, data)
            per_pose[label][key] = delta_e(predicted, data.positions)

    rss = None if full_pose_info is None else float(np.sum(per_pose["identification"]["calibrated"] ** 2))
    noise = _estimated_noise(result, work_robot,
                             work_ident.replace(position_std=getattr(identification, "position_std", None)), groups,
                             selection, noise_options, method, residual_sum_of_squares=rss)
    if not (use_full_pose or compliance) and weigh_model_error:
        noise["model_error_std_mm"] = model_error
        noise["weights"] = ("each point weighted by sqrt(σ_point² + τ²), σ_point the file's, τ the model-error σ "
                            "estimated from the residuals (Σ r²/(σ² + τ²) = 3M − p, refitted until τ settles)")
    sigma = noise["estimated_std_mm"] if np.isfinite(noise["estimated_std_mm"]) else noise["assumed_std_mm"]
    floor = None
    if validation is not None:
        sel = selection.selected[: model.n_params]
        J = model.jacobian(x_model)[..., sel]
        Jv = model.for_joints(work_valid.joints).jacobian(x_model)[..., sel]
        R_assumed = noise["covariance"]
        R_used = (sigma / noise["assumed_std_mm"]) ** 2 * R_assumed
        def mean_R(R):
            return R.mean(axis=0) if R.ndim == 3 else R

        f = noise_floor(J, Jv, R_used, R_validation=mean_R(R_used))
        f_assumed = noise_floor(J, Jv, R_assumed, R_validation=mean_R(R_assumed))
        floor = {"measurement_std_mm": sigma, "assumed_std_mm": noise["assumed_std_mm"],
                 "rms_vs_truth_mm": f["rms_vs_truth"], "rms_vs_measured_mm": f["rms_vs_measured"],
                 "at_assumed": {"rms_vs_truth_mm": f_assumed["rms_vs_truth"],
                                "rms_vs_measured_mm": f_assumed["rms_vs_measured"]},
                 "note": "validation RMS of an efficient estimator of the selected parameters at the noise level "
                         "estimated from the identification residuals (Fisher information at the estimate, "
                         "kincal.analysis.metrics.noise_floor); at_assumed: the same at the assumed noise"}
    noise.pop("covariance")
    # The method's residual against the noise and the data's own σ are one question for the user:
    # the data's alarm (with the σ to use) replaces the method's when both fire.
    noise["source"] = noise_source
    data_alarm = data_noise_alarm(noise)
    alarms = [a for a in result.alarms if not (data_alarm is not None and a.code == "noise-mismatch"
                                                and (a.value > 1) == (data_alarm.value > 1))]
    alarms += ([data_alarm] if data_alarm is not None else []) + validation_alarms(errors)
    if _covariance_scaled(method, result.options, full_pose_info):
        # Least squares scales its covariance by the residual variance: a residual above the σ assumed changes
        # neither the estimate nor the reported σ's; it is reported, not an alarm.
        high = [a for a in alarms if a.code == "noise-mismatch" and a.value is not None and a.value > 1]
        alarms = [a for a in alarms if a not in high]
        noise["consequence"] = _scaled_noise_note(method, noise, full_pose_info) if high or noise_source == "default" \
            else None
    else:
        noise["consequence"] = None
    frames = {}
    if validation is not None:
        frames["validation"] = _frame_check(smr_positions(calibrated, joints_for("calibrated", validation.joints)),
                                            validation.positions)
        frame = frame_alarm(frames["validation"], data=f"validation set {validation.source or ''}".strip(),
                            command=f"kincal validate DIR/robot.toml {validation.source or 'VALIDATION.csv'} "
                                    "--identify base --out DIR2")
        alarm = validation_error_alarm(errors, None if floor is None else floor["rms_vs_measured_mm"])
        alarms += [a for a in (frame, alarm) if a is not None]
    if "base" not in groups:
        # The robot file's base frame is trusted: do the identification data agree? The start model (its DH
        # errors included) against a rigid fit of itself; the fitted model would absorb part of a frame offset.
        frames["identification"] = _frame_check(smr_positions(robot, actual_joints(robot, identification.joints)),
                                                identification.positions)
        frame = frame_alarm(frames["identification"], threshold=FRAME_START_RATIO,
                            data=f"identification set {identification.source or ''}".strip(),
                            command="identify the base frame too (kincal calibrate ... --identify base,"
                                    + ",".join(g if g != "smr" else "tool" for g in groups) + ")")
        alarms += [frame] if frame is not None else []
    base_info = _base_report(result, model, calibrated, registration) if "base" in groups else None
    smr_info = None
    if "smr" in groups:
        part = model.slices["smr"]
        std = result.std
        smr_info = {"nominal_mm": robot.smr, "calibrated_mm": calibrated.smr,
                    "deviation_mm": result.estimate[part],
                    "std_mm": None if std is None else std[part]}
    orientation_errors = None
    if identification.orientations is not None:
        known = {"calibrated": full_pose_info["tool_rotation"]} if (full_pose_info or {}).get("used") else None
        sets = {"identification": identification}
        if validation is not None and validation.orientations is not None:
            sets["validation"] = validation
        orientation_errors = fp.evaluate_orientations(models, sets, "identification", known, joints_for)
        if not use_full_pose:
            why = "orientation=off" if method == "lm" else f"full-pose identification is lm only, not {method}"
            orientation_errors["note"] = (f"the data have orientations but the identification used positions only "
                                          f"({why})")
            say(f"note: {orientation_errors['note']}")
    stage("done")
    timings.pop("done")
    return ArmCalibration(
        robot=robot, start_robot=start_robot, calibrated=calibrated, result=result, selection=selection,
        groups=groups, registration=registration, base=base_info, smr=smr_info, errors=errors,
        delta_e=per_pose, noise_floor=floor, measurement_std=sigma, noise=noise, alarms=alarms,
        identification_source=str(identification.source or ""),
        validation_source=None if validation is None else str(validation.source or ""),
        timings=timings, full_pose=full_pose_info, orientation_errors=orientation_errors, frames=frames,
        description=description,
    )


def _described(robot: Robot, groups) -> tuple[Robot, dict | None]:
    """Stage 0: the description calibrated, and what changed (None: the robot as given).

    The modified description moves the last standard link's ``alpha_n, a_n`` into the flange frame and
    adds ``alpha0, a0`` at the base: the same deviations are identifiable only when the tool (SMR) and the
    base frame are identified too, which absorb both pairs.
    """
    if robot.convention != "standard":
        return robot, None
    described = hayati_description(robot)
    if not described.hayati:
        return robot, None
    joints = ", ".join(str(i) for i in described.hayati)
    if not {"smr", "base"} <= set(groups):
        return robot, {
            "given_convention": robot.convention, "convention": robot.convention, "hayati_joints": [],
            "parallel_tolerance_rad": PARALLEL_AXES_RAD,
            "note": f"kept in standard DH although joints {joints} have parallel axes (a tilt there has no small "
                    "standard-DH deviation): Hayati's description, modified DH, needs the base and tool groups "
                    f"identified too (alpha{robot.n_joints}, a{robot.n_joints} move into the flange frame)"}
    return described, {
        "given_convention": robot.convention, "convention": described.convention,
        "hayati_joints": list(described.hayati), "parallel_tolerance_rad": PARALLEL_AXES_RAD,
        "note": f"described in modified DH with Hayati at joints {joints} (consecutive axes parallel within "
                f"{PARALLEL_AXES_RAD:g} rad; same SMR positions as the standard-DH table; parameter names are the "
                "modified ones, beta replacing d at those joints)"}


# ---------------------------------------------------------------------------
# Validation of a saved robot (kincal validate)
# ---------------------------------------------------------------------------


@dataclass(eq=False)
class ArmValidation:
    """What :func:`validate_arm` found.

    Attributes
    ----------
    robot : Robot
        The saved robot as read (its compliance included).
    evaluated : Robot
        The robot evaluated: ``robot`` itself, or with its base frame re-fitted.
    groups : tuple of str
        ``()`` or ``("base",)``.
    source : str
        The measurement file.
    errors : dict
        ``{"validation": {model: {reference: stats}}}``, the block of
        :attr:`ArmCalibration.errors`; model ``calibrated`` (the robot as saved)
        and, with ``--identify base``, ``base_refitted``.
    delta_e : dict
        ``{"validation": {model: (M,) array}}`` [mm].
    frame : dict
        The best rigid fit of the saved robot's predictions onto the data
        (:func:`kincal.analysis.registration.rigid_offset`, without its matrix).
    base : dict or None
        With ``--identify base``: the re-fitted ``tracker_T_base`` (4, 4),
        its translation [mm] and rpy [deg], and the change from the saved one.
    orientation_errors : dict or None
        When the data have orientations (the probe rotation in the flange
        frame fitted in closed form on these poses: a robot file holds no probe
        rotation).
    alarms : list of Alarm
    """

    robot: Robot
    evaluated: Robot
    groups: tuple
    source: str
    errors: dict
    delta_e: dict
    frame: dict
    base: dict | None = None
    orientation_errors: dict | None = None
    alarms: list = field(default_factory=list)

    def summary(self) -> dict:
        """JSON-ready summary (no per-pose arrays)."""
        success, message = outcome(self.alarms)
        return to_jsonable({
            "schema": "kincal-validation/1",
            "success": success,
            "message": message,
            "robot": self.robot.name,
            "validation": self.source,
            "groups": list(self.groups),
            "compliance": {f"q{j}": k for j, k in self.robot.compliance.items()},
            "position_errors_mm": self.errors,
            "frame_check": self.frame,
            "base": self.base,
            "orientation_errors_deg": self.orientation_errors,
            "alarms": [alarm.as_dict() for alarm in self.alarms],
        })


def validate_arm(robot, data: Dataset, *, identify=(), robot_label: str = "ROBOT") -> ArmValidation:
    """Evaluate a saved (calibrated) robot on measurements, optionally re-fitting only its base frame.

    Parameters
    ----------
    robot : Robot or str
        The robot, as written by ``kincal calibrate`` (its compliance is applied:
        :func:`kincal.model.compliance.actual_joints`).
    data : Dataset
        Joints and measured SMR positions in the tracker frame [rad, mm].
    identify : str or sequence, ``()`` or ``("base",)``
        ``"base"``: re-fit the base frame (tracker to robot base) to these data, for
        another tracker placement: the closed-form rigid fit
        (:func:`kincal.analysis.registration.register_points`) of the robot's SMR positions
        in its base frame onto the measurements, which is the least-squares base
        frame exactly (the six base parameters move every point rigidly).
    robot_label : str
        How the robot is named in the alarm's command (the file the user gave).

    Returns
    -------
    ArmValidation

    Raises
    ------
    ValueError
        A group other than base, data that do not match the robot, a degenerate rigid fit.
    """
    robot = load_robot(robot)
    groups = parse_groups(identify) if (identify if isinstance(identify, str) else tuple(identify)) else ()
    if set(groups) - {"base"}:
        raise ValueError(f"validate re-fits the base frame only (--identify base), not {', '.join(groups)}")
    if not isinstance(data, Dataset):
        raise TypeError(f"data must be a kincal Dataset, got {type(data).__name__}")
    if data.joints.shape[1] != robot.n_joints:
        raise ValueError(f"dataset {data.source!r} has {data.joints.shape[1]} joint columns; "
                         f"robot {robot.name!r} has {robot.n_joints} joints")
    reached = actual_joints(robot, data.joints)
    predicted = smr_positions(robot, reached)
    models = {"calibrated": robot}
    base = None
    frame = _frame_check(predicted, data.positions)
    if groups:
        local = smr_positions(robot.replace(base=np.eye(4)), reached)
        try:
            T = register_points(local, data.positions)
        except RegistrationError as exc:
            raise ValueError(f"dataset {data.source!r}: cannot re-fit the base frame: {exc}") from None
        models["base_refitted"] = robot.replace(base=T)
        change = T @ invert_transform(robot.base)
        centroid = predicted.mean(axis=0)
        base = {"tracker_T_base": T, "translation_mm": T[:3, 3], "rpy_deg": matrix_to_rpy(T) / _RAD_PER_DEG,
                "rpy_convention": "R = Rz(yaw) Ry(pitch) Rx(roll), angles (roll, pitch, yaw)",
                "saved_tracker_T_base": robot.base,
                "shift_at_centroid_mm": float(np.linalg.norm(apply_transform(change, centroid) - centroid)),
                "rotation_change_deg": frame["rotation_deg"],
                "method": "closed-form rigid fit (Kabsch) of the robot's SMR positions in its base frame onto the "
                          "measurements: the least-squares base frame"}
    errors, per_pose = {"validation": {}}, {"validation": {}}
    for key, arm in models.items():
        p = predicted if key == "calibrated" else smr_positions(arm, reached)
        errors["validation"][key] = _stats(p, data)
        per_pose["validation"][key] = delta_e(p, data.positions)
    alarms = measurement_alarms(data.positions, predicted)
    if not groups:
        alarm = frame_alarm(frame, data=f"data set {data.source or ''}".strip(),
                            command=f"kincal validate {robot_label} {data.source or 'DATA.csv'} --identify base "
                                    "--out DIR")
        alarms += [alarm] if alarm is not None else []
    orientation_errors = None
    if data.orientations is not None:

        orientation_errors = fp.evaluate_orientations(models, {"validation": data}, "validation",
                                                      joints_for=lambda name, joints: actual_joints(robot, joints))
        orientation_errors["note"] = ("a robot file holds no probe rotation: it is fitted in closed form on these "
                                      "poses, so the orientation errors are a lower bound")
    return ArmValidation(robot=robot, evaluated=models.get("base_refitted", robot), groups=groups,
                         source=str(data.source or ""), errors=errors, delta_e=per_pose, frame=frame, base=base,
                         orientation_errors=orientation_errors, alarms=alarms)
