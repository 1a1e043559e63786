"""The stages of :func:`~kincal.arm.workflow.calibrate_arm` up to the identification, in order.

Each takes what the ones before produced and returns a small record: :func:`check_inputs`
(:class:`ArmInputs`), :func:`register_base` (:class:`WorkFrame`), :func:`choose_parameters`
(:class:`Choice`), :func:`identify` (a :class:`~kincal.calibration.base.CalibrationResult`); the
evaluation is :mod:`kincal.arm.evaluation`.  Units: mm and rad.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from kincal.analysis.metrics import delta_e
from kincal.analysis.registration import apply_transform, register_points
from kincal.arm.result import CalibrationFailure
from kincal.calibration import full_pose as fp
from kincal.calibration.base import (CalibrationResult, calibrate, check_options, method_defaults,
                                    method_function, resolve_mask, uses_field)
from kincal.calibration.selection import (ParameterSelection, candidate_selection, parse_groups, priority_tiers,
                                         select_parameters)
from kincal.calibration.spec import spec_options
from kincal.errors import InputError
from kincal.model.dataset import Dataset
from kincal.formats.robots import load_robot
from kincal.model.compliance import actual_joints
from kincal.model.conventions import PARALLEL_AXES_RAD, hayati_description
from kincal.model.error_model import BASE_NAMES, SMR_NAMES, CalibrationModel
from kincal.model.kinematics import smr_positions
from kincal.model.orientation import matrix_to_rpy, rpy_to_matrix
from kincal.model.robot import Robot
from kincal.model.transforms import invert_transform
from kincal.units import DEG


#: Default prior σ of the SMR and base translation parameters [mm] for the methods with the one
#: default prior (``prior_std`` in their signature): a nest and a registered frame are known to millimetres.
FRAME_PRIOR_STD_MM = 10.0


def check_dataset(data, robot: Robot, label: str) -> None:
    """A :class:`~kincal.model.dataset.Dataset` (named ``label``) with one joint column per joint of ``robot``."""
    if not isinstance(data, Dataset):
        raise TypeError(f"{label} must be a kincal Dataset, got {type(data).__name__}")
    if data.joints.shape[1] != robot.n_joints:
        raise ValueError(f"{'' if label == 'data' else label + ' '}dataset {data.source!r} has "
                         f"{data.joints.shape[1]} joint columns; robot {robot.name!r} has {robot.n_joints} joints")


@dataclass
class ArmInputs:
    """The checked inputs: the robot, its description, the groups, the estimator and its options."""

    robot: Robot
    described: Robot
    description: dict | None
    groups: tuple
    compliance: bool
    method: str
    estimator: str
    use_full_pose: bool
    options: dict
    noise_source: str


def check_inputs(robot, identification, validation, method: str, identify, orientation, options: dict) -> ArmInputs:
    """Stage 1: load the robot, check the data and options, choose the estimator (before any computation).

    ``estimator`` is ``method``, or ``"full-pose"`` for data with orientations (``orientation``) or the
    ``compliance`` group.  The noise source is read before the registration re-expresses a file's
    per-point σ as a covariance option.

    Raises
    ------
    ValueError, TypeError
        Unknown group, method or option; data that do not match the robot.
    """
    robot = load_robot(robot)
    groups = parse_groups(identify)
    compliance = "compliance" in groups
    groups = tuple(g for g in groups if g != "compliance")
    if compliance and method != "lm":
        raise ValueError(f"the compliance group is identified by method 'lm' only, not {method!r}")
    if compliance and "dh" not in groups:
        raise ValueError("the compliance group needs the dh group")
    method_function(method)
    options = spec_options(options.pop("spec", None), options)
    if options.get("measurement_covariance") is not None:
        noise_source = "measurement_covariance"
    elif options.get("measurement_std") is not None:
        noise_source = "measurement_std"
    else:
        noise_source = "dataset" if getattr(identification, "position_std", None) is not None else "default"
    check_dataset(identification, robot, "identification")
    if validation is not None:
        check_dataset(validation, robot, "validation")
    use_full_pose = fp.wants_full_pose(orientation, identification, method)
    estimator = "full-pose" if use_full_pose or compliance else method
    if compliance:
        options["compliance_joints"] = tuple(options.get("compliance_joints", fp.DEFAULT_COMPLIANCE_JOINTS))
    elif "compliance_joints" in options:
        raise ValueError("option compliance_joints needs the compliance group (--identify ...,compliance)")
    try:
        check_options(estimator, options)
    except InputError as exc:
        if estimator != "full-pose":
            raise
        raise InputError(f"{exc}; use orientation=off for the positions-only methods and their options") from None
    described, description = describe(robot, groups)
    return ArmInputs(robot=robot, described=described, description=description, groups=groups,
                     compliance=compliance, method=method, estimator=estimator, use_full_pose=use_full_pose,
                     options=options, noise_source=noise_source)


def describe(robot: Robot, groups) -> tuple[Robot, dict | None]:
    """The description calibrated, and what changed (None: the robot as given).

    A standard-DH arm with (nearly) parallel consecutive axes is described in modified DH with
    Hayati's beta at those joints (:func:`kincal.model.conventions.hayati_description`, the same
    SMR positions), since a tilt of a parallel axis has no small standard-DH deviation.  That
    moves ``alpha_n, a_n`` into the flange frame and adds ``alpha0, a0`` at the base, which only
    the identified tool (SMR) and base groups absorb; without them the arm stays as given.
    """
    if robot.convention != "standard":
        return robot, None
    described = hayati_description(robot)
    if not described.hayati:
        return robot, None
    joints = ", ".join(str(i) for i in described.hayati)
    kept = not {"smr", "base"} <= set(groups)
    arm = robot if kept else described
    return arm, {
        "given_convention": robot.convention, "convention": arm.convention,
        "hayati_joints": [] if kept else list(described.hayati), "parallel_tolerance_rad": PARALLEL_AXES_RAD,
        "note": f"kept in standard DH although joints {joints} have parallel axes (a tilt there has no small "
                "standard-DH deviation): Hayati's description, modified DH, needs the base and tool groups "
                f"identified too (alpha{robot.n_joints}, a{robot.n_joints} move into the flange frame)" if kept else
                f"described in modified DH with Hayati at joints {joints} (consecutive axes parallel within "
                f"{PARALLEL_AXES_RAD:g} rad; same SMR positions as the standard-DH table; parameter names are the "
                "modified ones, beta replacing d at those joints)"}


@dataclass
class WorkFrame:
    """The robot and data the solvers see: rigid arm, registered base frame (if any), reached joints."""

    robot: Robot
    identification: Dataset
    validation: Dataset | None
    registration: dict | None
    kept_compliance: dict

    @property
    def rotation(self) -> np.ndarray | None:
        """Tracker-to-working rotation ``R0`` (3, 3) of the registration, or None."""
        return None if self.registration is None else self.registration["tracker_T_base0"][:3, :3]


def register_base(inputs: ArmInputs, identification: Dataset, validation: Dataset | None, register: bool,
                  say) -> WorkFrame:
    """Stage 2: the working frame, the closed-form registration of the base frame when it is identified.

    ``tracker_T_base⁰`` registers the nominal SMR positions onto the measured ones
    (:func:`kincal.analysis.registration.register_points`); the data are expressed in that frame
    (``y' = (tracker_T_base⁰)⁻¹ y``, orientations too), so the six base parameters are a small
    perturbation of it.  A robot file's compliance is kept (the solvers see the rigid arm at the
    joints the compliant arm reaches) unless the compliance group re-identifies it.
    """
    robot = inputs.robot
    kept = {} if inputs.compliance else dict(robot.compliance)

    def reached(data):
        return data if data is None or not kept else data.replace(joints=actual_joints(robot, data.joints))

    ident, valid = reached(identification), reached(validation)
    rigid = inputs.described.replace(compliance={})
    if "base" not in inputs.groups or not register:
        return WorkFrame(robot=rigid, identification=ident, validation=valid, registration=None, kept_compliance=kept)
    say(f"registration: nominal SMR positions onto {identification.n_poses} measured ones (closed form)")
    free = rigid.replace(base=np.eye(4))
    nominal = smr_positions(free, ident.joints)
    T0 = register_points(nominal, identification.positions)
    residual = delta_e(apply_transform(T0, nominal), identification.positions)
    registration = {"tracker_T_base0": T0, "rms_mm": float(np.sqrt(np.mean(residual**2))),
                    "max_mm": float(residual.max())}
    inverse = invert_transform(T0)

    def to_work(data):
        if data is None:
            return None
        true = None if data.true_positions is None else apply_transform(inverse, data.true_positions)
        rpy = None if data.orientations is None else matrix_to_rpy(T0[:3, :3].T @ rpy_to_matrix(data.orientations))
        return data.replace(positions=apply_transform(inverse, data.positions), true_positions=true, orientations=rpy)

    frame = WorkFrame(robot=free, identification=to_work(ident), validation=to_work(valid),
                      registration=registration, kept_compliance=kept)
    if inputs.estimator != "full-pose":  # the full-pose solver weighs per axis as in the file
        noise_to_work_frame(inputs.options, frame.rotation, getattr(identification, "position_std", None),
                            identification.n_poses)
    return frame


def noise_to_work_frame(options: dict, rotation: np.ndarray, position_std, n_poses: int) -> None:
    """Express the measurement-noise options in the registered base frame (in place).

    An isotropic σ is the same in every frame; a per-axis or per-point σ is a diagonal covariance
    in the tracker frame and a full one, ``R0ᵀ C R0``, in the registered frame, handed to the
    method as ``measurement_covariance``.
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
    if cov is not None:
        options["measurement_covariance"] = rotation.T @ np.asarray(cov, dtype=float) @ rotation


@dataclass
class Choice:
    """The identifiable set: ``selection`` over the estimator's parameters, the model and, for full pose,
    its :class:`~kincal.calibration.full_pose.FullPoseModel` and selection facts."""

    selection: ParameterSelection
    model: CalibrationModel
    full_model: fp.FullPoseModel | None = None
    facts: dict = field(default_factory=dict)


def choose_parameters(inputs: ArmInputs, frame: WorkFrame, mask, select: bool, priority, rtol: float,
                      say) -> Choice:
    """Stage 3: the identifiable set, by QR with column pivoting of the column-scaled Jacobian (III.7).

    Group by group in the priority order (base frame, SMR offset, DH table by default), so a DH
    parameter whose effect a frame parameter already has is the one fixed, and reported with the
    dependent combination that moves no measured point
    (:func:`~kincal.calibration.selection.select_parameters`).  For full pose the Jacobian stacks
    positions and orientations (rows weighted by the median per-point σ of each), the tool angles
    and compliance parameters forming the last tiers.
    """
    model = CalibrationModel(frame.robot, frame.identification.joints, identify=inputs.groups)
    try:
        candidates = resolve_mask(model, mask)
    except KeyError as exc:
        if inputs.description is None:
            raise
        raise KeyError(f"{exc.args[0]} ({inputs.description['note']})") from None
    say(f"selection: {int(candidates.sum())} candidate parameters, pivoted QR of the scaled Jacobian "
        f"({model.n_poses} poses)")
    tiers = priority_tiers(model, priority)
    J0 = model.jacobian()
    positions = (select_parameters(J0, model.names, candidates=candidates, tiers=tiers, rtol=rtol) if select
                 else candidate_selection(J0, model.names, candidates, rtol))
    if inputs.estimator != "full-pose":
        if not positions.selected.any():
            raise ValueError("no identifiable parameter among the candidates")
        say(f"selection: {int(positions.selected.sum())} identified, {len(positions.fixed)} fixed "
            f"({', '.join(positions.fixed_names) or 'none'})")
        return Choice(selection=positions, model=model)
    return _choose_full_pose(inputs, frame, model, candidates, tiers, positions if select else None, rtol, say)


def _choose_full_pose(inputs, frame, model, candidates, tiers, positions, rtol, say) -> Choice:
    """The full-pose selection over ``model.names + TOOL_ROTATION_NAMES`` (+ compliance)."""
    data, options = frame.identification, inputs.options
    rotations = rpy_to_matrix(data.orientations) if inputs.use_full_pose else None
    fmodel = fp.full_pose_model(model, rotations, options.get("compliance_joints", ()))
    sp, so = fp.per_point_std(data.n_poses, data.position_std, data.orientation_std,
                              measurement_std=options.get("measurement_std"),
                              assumed_orientation_std=options.get("orientation_std"))
    sigma_p, sigma_o = float(np.median(sp)), float(np.median(so))
    assumed = fp.assumed_std(options.get("measurement_std"), options.get("orientation_std"))
    x0 = np.zeros(fmodel.n_params)
    stacked = fmodel.position_jacobian(x0) / sigma_p
    if rotations is not None:
        stacked = np.concatenate([stacked, fmodel.orientation_jacobian(x0, rotations) / sigma_o], axis=1)
    p, n_c = model.n_params, len(fmodel.compliance_joints)
    cand = np.concatenate([candidates, np.full(3, rotations is not None), np.ones(n_c, bool)])
    if positions is None:  # no selection
        selection, gained = candidate_selection(stacked, fmodel.names, cand, rtol), []
    else:
        all_tiers = [list(t) for t in tiers] + [list(range(p, p + 3)), list(range(p + 3, p + 3 + n_c))]
        selection = select_parameters(stacked, fmodel.names, candidates=cand, tiers=all_tiers, rtol=rtol)
        gained = [n for n in selection.selected_names if n in model.names and n not in positions.selected_names]
    if not selection.selected.any():
        raise ValueError("no identifiable parameter among the candidates")
    say(f"selection (full pose): {int(selection.selected.sum())} identified"
        + (f"; identifiable only with orientations: {', '.join(gained)}" if gained else ""))
    facts = {"identifiable_only_with_orientations": gained,
             "positions_only_selection": None if positions is None else list(positions.selected_names),
             "per_point_std_from_file": {"position": data.position_std is not None,
                                         "orientation": data.orientation_std is not None},
             "assumed_std": {"position_mm": assumed[0], "orientation_deg": assumed[1] / DEG},
             "median_point_std": {"position_mm": sigma_p, "orientation_deg": sigma_o / DEG}}
    return Choice(selection=selection, model=model, full_model=fmodel, facts=facts)


def identify(inputs: ArmInputs, frame: WorkFrame, choice: Choice, rng, say) -> tuple[CalibrationResult, dict]:
    """Stage 4: :func:`kincal.calibration.calibrate` on the selected parameters, in the working frame.

    For the methods with the one default prior the frame parameters get :data:`FRAME_PRIOR_STD_MM`.
    With the file's per-point σ (and a method without its own noise setting) each point is
    weighted by ``sqrt(σ_k² + τ²)``, τ the model-error σ (:func:`model_error_std`).

    Returns
    -------
    result : CalibrationResult
    weighting : dict
        ``noise_options`` (the σ as given, for the noise report) and ``model_error_std_mm`` (or None).

    Raises
    ------
    CalibrationFailure
        A non-finite estimate or covariance.
    """
    options, model, selected = dict(inputs.options), choice.model, choice.selection.selected
    noise_options, model_error, data = dict(options), None, frame.identification
    if inputs.estimator == "full-pose":
        noise_options = {k: options[k] for k in fp.FULL_POSE_OPTIONS if k in options}  # what the method uses
        p = model.n_params
        options["fixed_extra"] = [n for n, s in zip(choice.selection.names[p:], selected[p:]) if not s]
        say(f"identification: Levenberg-Marquardt on {data.n_poses} poses ("
            + ("positions and orientations" if inputs.use_full_pose else "positions")
            + (f", compliance of joints {', '.join(map(str, options['compliance_joints']))}"
               if options.get("compliance_joints") else "") + ")")
        selected = selected[:p]
    else:
        method = inputs.method
        if uses_field(method, "prior_std") and method_defaults(method).prior_std is None \
                and options.get("prior_std") is None and options.get("prior_covariance") is None:
            frame_names = [n for n in model.names if n in SMR_NAMES or n in BASE_NAMES[:3]]
            if frame_names:
                options["prior_std"] = {n: FRAME_PRIOR_STD_MM for n in frame_names}
        if inputs.noise_source == "dataset" and method_defaults(method).measurement_std is None:
            model_error = model_error_std(frame, inputs.groups, selected, data.position_std)
            say(f"weights: the file's per-point σ plus a model-error σ τ = {model_error:.3g} mm estimated from the "
                "residuals")
            combined = np.sqrt(data.position_std ** 2 + model_error ** 2)
            options.pop("measurement_covariance", None)
            data = data.replace(position_std=combined)
            if frame.rotation is not None:
                noise_to_work_frame(options, frame.rotation, combined, data.n_poses)
        say(f"identification: method {method} on {data.n_poses} measurements, {int(selected.sum())} parameters")
    if not inputs.use_full_pose and data.orientations is not None:  # positions only
        data = data.replace(orientations=None, orientation_std=None)
    result = calibrate(frame.robot, data, inputs.estimator, identify=inputs.groups, mask=selected, rng=rng,
                       **options)
    if not np.all(np.isfinite(result.estimate)):
        raise CalibrationFailure(f"method {inputs.method!r} returned a non-finite estimate")
    if result.covariance is not None and not np.all(np.isfinite(result.covariance)):
        raise CalibrationFailure(f"method {inputs.method!r} returned a non-finite covariance")
    return result, {"noise_options": noise_options, "model_error_std_mm": model_error}


def model_error_std(frame: WorkFrame, groups, mask, position_std, *, rounds: int = 10, tol: float = 1e-3) -> float:
    """Model-error σ τ [mm] added to the file's per-point σ: ``Σ r²/(σ_k² + τ²) = 3M − p`` at the ``lm`` fit.

    ``lm`` with weights ``1 / (σ_k² + τ²)``, τ re-estimated from its residuals (per tracker axis,
    where σ is diagonal) until it settles: the variance component of the full-pose solver for positions.

    Parameters
    ----------
    frame : WorkFrame
    groups, mask
        The identified groups and the selected parameters, shape (p,).
    position_std : ndarray, shape (M, 3)
        The file's σ per tracker axis [mm].
    """
    data, rotation = frame.identification, frame.rotation
    model = CalibrationModel(frame.robot, data.joints, identify=groups)
    s2 = np.asarray(position_std, dtype=float) ** 2
    dof = data.positions.size - int(np.sum(mask))
    tau2 = 0.0
    for _ in range(rounds):
        std = np.sqrt(s2 + tau2)
        options: dict = {}
        if rotation is not None:
            noise_to_work_frame(options, rotation, std, data.n_poses)
        fit = calibrate(frame.robot, data.replace(position_std=std), "lm", identify=groups, mask=mask, **options)
        r = data.positions - model.positions(fit.estimate)
        if rotation is not None:
            r = r @ rotation.T  # back to the tracker axes
        new = fp.variance_component((r ** 2).ravel(), s2.ravel(), dof)
        settled = abs(np.sqrt(new) - np.sqrt(tau2)) <= tol * max(np.sqrt(new), 1e-300)
        tau2 = new
        if settled:
            break
    return float(np.sqrt(tau2))
