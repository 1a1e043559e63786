"""What the own-arm workflow returns: :class:`ArmCalibration` (``kincal calibrate``) and
:class:`ArmValidation` (``kincal validate``), with their JSON summaries.  Units: mm and rad
(degrees where a key says so)."""

from __future__ import annotations

from dataclasses import dataclass, field

from kincal.calibration.alarms import outcome
from kincal.calibration.base import CalibrationResult
from kincal.calibration.selection import ParameterSelection
from kincal.io.json import to_jsonable
from kincal.model.robot import Robot

__all__ = ["ArmCalibration", "ArmValidation", "CalibrationFailure", "noise_source_label"]


class CalibrationFailure(RuntimeError):
    """The identification ran but produced no usable result (non-finite estimate...)."""


_NOISE_SOURCE_LABELS = {"default": "no σ given (neither -o measurement_std nor per-point σ in the file)",
                        "measurement_std": "-o measurement_std", "measurement_covariance": "-o measurement_covariance",
                        "dataset": "the file's per-point σ"}


def noise_source_label(source: str) -> str:
    """Where the assumed measurement σ came from, for a person (``ArmCalibration.noise["source"]``)."""
    return _NOISE_SOURCE_LABELS.get(source, source)


@dataclass(eq=False)
class ArmCalibration:
    """Everything :func:`~kincal.arm.workflow.calibrate_arm` found.

    Attributes
    ----------
    robot : Robot
        The nominal arm as given.
    start_robot : Robot
        The nominal arm in the registered base frame (the solvers' start), in the description calibrated.
    calibrated : Robot
        The calibrated arm (DH table, SMR offset, base frame and compliance updated), tracker frame;
        write it with :func:`kincal.formats.robot_file.write_robot_file`.
    result : CalibrationResult
        Of the identification, relative to ``start_robot`` (base parameters in the registered frame).
    selection : ParameterSelection
    groups : tuple of str
    registration : dict or None
        ``tracker_T_base0`` (4, 4) [mm], ``rms_mm``, ``max_mm`` of the registration residuals.
    base, smr : dict or None
        Final ``tracker_T_base`` and its σ's; final SMR offset [mm] and σ's.
    errors : dict
        ``{set: {model: {reference: stats}}}``: set identification or validation; model nominal,
        registered or calibrated; reference measured or truth (simulations).
    delta_e : dict
        ``{set: {model: (M,) array}}`` per-pose Δe against the measurements [mm].
    noise_floor : dict or None
        Validation RMS of an efficient estimator at the estimated σ (and ``at_assumed``) [mm].
    measurement_std : float
        σ [mm] used for the noise floor (estimated from the identification residuals).
    noise : dict
        ``assumed_std_mm``, ``estimated_std_mm`` (``sqrt(RSS / (3M − p))``), ``ratio``, ``source``.
    alarms : list of Alarm
        Failed self-checks (:mod:`kincal.calibration.alarms`); empty for a good calibration.
    timings : dict
        Seconds per stage.
    full_pose : dict or None
        Full-pose or compliance identification: the probe rotation, the variance components, the
        parameters identifiable only with orientations, the compliance.
    orientation_errors : dict or None
        ``{set: {model: stats}}`` of the per-pose orientation error [deg] when the data have orientations.
    frames : dict
        ``{"validation": offset}`` (and ``"identification"`` when the base frame is not identified):
        the best rigid fit of the predictions onto the measurements, the ``frame-mismatch`` evidence.
    description : dict or None
        For a standard-DH arm with parallel axes: the convention calibrated and a one-line ``note``.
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
        """One row per model parameter: name, unit, status, estimate, std, reason, merged_into."""
        std = self.result.std
        fixed = {f.name: f for f in self.selection.fixed}
        rows = []
        for i, (name, unit) in enumerate(zip(self.result.names, self.result.units)):
            identified = bool(self.result.mask[i])
            rows.append({
                "name": name, "unit": unit,
                "status": "identified" if identified else ("merged" if fixed[name].kind == "merged" else "fixed"),
                "estimate": float(self.result.estimate[i]),
                "std": float(std[i]) if (std is not None and identified) else None,
                "reason": "" if identified else fixed[name].reason,
                "merged_into": [] if identified else list(fixed[name].partners),
            })
        return rows

    def summary(self) -> dict:
        """JSON-ready summary (no per-pose arrays)."""
        res = self.result.summary()
        success, message = outcome(self.alarms)
        rows = self.parameter_rows()
        registration = self.registration
        return to_jsonable({
            "schema": "kincal-calibration/2", "success": success, "message": message,
            "robot": self.robot.name, "convention": self.calibrated.convention,
            "identification": self.identification_source, "validation": self.validation_source,
            "method": self.result.method, "options": res["options"], "groups": list(self.groups),
            "frame_note": ("parameters are deviations from the start robot; base_* are a perturbation of "
                           "the registered base frame, base0_T_base = Trans(x, y, z) Rz(rz) Ry(ry) Rx(rx)")
            if registration else "parameters are deviations from the robot as given",
            "registration": None if registration is None else {
                k: registration[k] for k in ("tracker_T_base0", "rms_mm", "max_mm")},
            "selection": self.selection.as_dict(),
            "mask": list(self.selection.selected_names),
            "parameters": rows,
            "deviations": {r["name"]: {"estimate": r["estimate"], "std": r["std"], "unit": r["unit"],
                                       "identified": r["status"] == "identified"} for r in rows},
            "base": self.base, "smr": self.smr,
            "position_errors_mm": self.errors, "noise_floor": self.noise_floor, "noise": self.noise,
            "alarms": [alarm.as_dict() for alarm in self.alarms],
            "diagnostics": res["diagnostics"], "run_time_s": res["run_time_s"], "timings_s": self.timings,
            "full_pose": self.full_pose, "orientation_errors_deg": self.orientation_errors,
            "frame_check": self.frames, "description": self.description,
        })


@dataclass(eq=False)
class ArmValidation:
    """What :func:`~kincal.arm.workflow.validate_arm` found.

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
        ``{"validation": {model: {reference: stats}}}``; model ``calibrated`` (the robot as saved)
        and, with ``--identify base``, ``base_refitted``.
    delta_e : dict
        ``{"validation": {model: (M,) array}}`` [mm].
    frame : dict
        The best rigid fit of the saved robot's predictions onto the data (without its matrix).
    base : dict or None
        With ``--identify base``: the re-fitted ``tracker_T_base`` (4, 4), translation [mm], rpy [deg],
        and the change from the saved one.
    orientation_errors : dict or None
        When the data have orientations (the probe rotation fitted in closed form on these poses).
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
            "schema": "kincal-validation/1", "success": success, "message": message,
            "robot": self.robot.name, "validation": self.source, "groups": list(self.groups),
            "compliance": {f"q{j}": k for j, k in self.robot.compliance.items()},
            "position_errors_mm": self.errors, "frame_check": self.frame, "base": self.base,
            "orientation_errors_deg": self.orientation_errors,
            "alarms": [alarm.as_dict() for alarm in self.alarms],
        })
