"""Calibrate your own arm: tracker frame, tool offset and DH deviations together.

A laser tracker measures in its own frame, the SMR sits in a nest whose position on the flange
is known to a few millimetres, and the DH table is nominal.  :func:`calibrate_arm`, the workflow
behind ``kincal calibrate``, runs the stages of :mod:`kincal.arm.stages` in order (each one's
docstring says what it does): :func:`~kincal.arm.stages.check_inputs` and
:func:`~kincal.arm.stages.describe`, :func:`~kincal.arm.stages.register_base` (the working frame),
:func:`~kincal.arm.stages.choose_parameters` (the identifiable set), :func:`~kincal.arm.stages.identify`
and :func:`~kincal.arm.evaluation.evaluate` (position errors (III.24), noise, alarms).

:func:`validate_arm` (``kincal validate``) evaluates a saved robot on new measurements.  Units: mm and rad.
"""

from __future__ import annotations

import time

import numpy as np

from kincal.analysis import identifiability
from kincal.analysis.registration import RegistrationError, register_points
from kincal.arm import evaluation, stages
from kincal.arm.result import ArmCalibration, ArmValidation, CalibrationFailure, noise_source_label
from kincal.calibration.alarms import frame_alarm, measurement_alarms
from kincal.calibration.selection import DEFAULT_PRIORITY, parse_groups
from kincal.model.dataset import Dataset
from kincal.formats.robots import load_robot
from kincal.model.compliance import actual_joints
from kincal.model.kinematics import smr_positions

__all__ = ["ArmCalibration", "ArmValidation", "CalibrationFailure", "calibrate_arm", "noise_source_label",
           "parse_groups", "validate_arm"]


class _Timings(dict):
    """Seconds per stage: ``timings.start(name)`` closes the running stage and opens ``name``."""

    def start(self, name: str | None) -> None:
        now = time.perf_counter()
        if self:
            self[next(reversed(self))] = now - self._clock
        if name is not None:
            self[name] = 0.0
        self._clock = now


def calibrate_arm(robot, identification: Dataset, *, method: str = "lm", validation: Dataset | None = None,
                  identify=("dh", "smr", "base"), mask=None, select: bool = True, register: bool = True,
                  priority=DEFAULT_PRIORITY, rtol: float = identifiability.DEFAULT_RTOL,
                  rng: np.random.Generator | int | None = None, progress=None, orientation="auto",
                  **options) -> ArmCalibration:
    """Calibrate an arm from tracker measurements: base frame, SMR offset and DH deviations.

    Parameters
    ----------
    robot : Robot or str
        The nominal arm (built-in name or robot file); its ``base`` is ignored when the base frame
        is identified with ``register=True``.
    identification : Dataset
        Joint values and measured SMR positions in the tracker frame [rad, mm].
    method : str
        Identification method (:func:`kincal.calibration.available_methods`).
    validation : Dataset, optional
        Measurements not used for identification: the honest error statistics.
    identify : str or sequence of {"dh", "smr" (alias "tool"), "base", "compliance"}
        Parameter groups.
    mask : None, bool array (p,) or parameter names
        Candidate parameters (default all of the groups).
    select : bool
        Choose the identifiable set automatically; ``False`` hands every candidate to the method
        (rank-deficient directions are then handled by the method's own policy).
    register : bool
        With ``"base"`` in ``identify``: start from the closed-form registration.
    priority : sequence of group names
        Order in which the groups claim identifiable directions.
    rtol : float
        Rank tolerance of the selection.
    rng : numpy.random.Generator or int, optional
        For stochastic methods.
    progress : callable(str), optional
        Called with a one-line message at the start of every stage.
    orientation : {"auto", "on", "off"} or bool
        Full-pose identification from positions and orientations (``"auto"``: when the data have
        orientations and the method is ``lm``); its options are ``measurement_std``,
        ``orientation_std`` [rad] (where the file has no per-point σ) and ``variance_components``.
        Orientation errors are reported whenever the data have orientations.
    **options
        Spec fields (:class:`~kincal.calibration.spec.IdentificationSpec`, or ``spec=`` one) and
        method options.  For the methods with a prior the SMR and base translation priors default
        to :data:`~kincal.arm.stages.FRAME_PRIOR_STD_MM`.

    Returns
    -------
    ArmCalibration

    Raises
    ------
    ValueError
        Bad input (unknown group, method or option, data that do not match the robot, degenerate
        registration), before any identification.
    CalibrationFailure
        The method returned a non-finite estimate.
    """
    say = progress if progress is not None else (lambda message: None)
    timings = _Timings()
    inputs = stages.check_inputs(robot, identification, validation, method, identify, orientation, options)
    if "base" in inputs.groups and register:
        timings.start("registration")
    frame = stages.register_base(inputs, identification, validation, register, say)
    timings.start("selection")
    choice = stages.choose_parameters(inputs, frame, mask, select, priority, rtol, say)
    timings.start("identification")
    result, weighting = stages.identify(inputs, frame, choice, rng, say)
    timings.start("evaluation")
    fields = evaluation.evaluate(inputs, frame, choice, result, weighting, identification, validation, say)
    timings.start(None)
    return ArmCalibration(**fields, timings=dict(timings))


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
        ``"base"``: re-fit the base frame to these data (another tracker placement) by the
        closed-form rigid fit of the robot's SMR positions onto the measurements, which is the
        least-squares base frame exactly (the six base parameters move every point rigidly).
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
    stages.check_dataset(data, robot, "data")
    reached = actual_joints(robot, data.joints)
    predicted = smr_positions(robot, reached)
    models = {"calibrated": robot}
    base = None
    frame = evaluation.frame_check(predicted, data.positions)
    if groups:
        try:
            T = register_points(smr_positions(robot.replace(base=np.eye(4)), reached), data.positions)
        except RegistrationError as exc:
            raise ValueError(f"dataset {data.source!r}: cannot re-fit the base frame: {exc}") from None
        models["base_refitted"] = robot.replace(base=T)
        base = evaluation.refitted_base_report(robot, T, predicted, frame)
    errors, per_pose = evaluation.position_errors(models, {"validation": data})
    alarms = measurement_alarms(data.positions, predicted)
    if not groups:
        alarm = frame_alarm(frame, data=f"data set {data.source or ''}".strip(),
                            command=f"kincal validate {robot_label} {data.source or 'DATA.csv'} --identify base "
                                    "--out DIR")
        alarms += [alarm] if alarm is not None else []
    orientation_errors = None
    if data.orientations is not None:
        orientation_errors = evaluation.evaluate_orientations(models, {"validation": data}, "validation")
        orientation_errors["note"] = ("a robot file holds no probe rotation: it is fitted in closed form on these "
                                      "poses, so the orientation errors are a lower bound")
    return ArmValidation(robot=robot, evaluated=models.get("base_refitted", robot), groups=groups,
                         source=str(data.source or ""), errors=errors, delta_e=per_pose, frame=frame, base=base,
                         orientation_errors=orientation_errors, alarms=alarms)
