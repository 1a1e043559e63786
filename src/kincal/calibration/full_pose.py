"""Full-pose identification: measured positions *and* orientations of the tool frame.

A 6D probe (a laser tracker's T-Mac, a camera target) gives, at every pose,
the position of a point and the orientation of a frame on the flange.  The
measurement model adds to :class:`~kincal.model.error_model.CalibrationModel` (DH
deviations, SMR/probe offset, base frame) the constant rotation of the probe
frame in the flange frame,

    R_pred(x) = R_base(x_base) · R_flange(q; X_N + x_dh) · R_tool⁰ · Rz Ry Rx(x_tool)

(``R_tool⁰`` a closed-form start, :func:`kincal.model.orientation.fit_constant_rotation`;
``x_tool = tool_rx, tool_ry, tool_rz`` [rad]).  The orientation residual is the
rotation vector ``e = log(R_pred R_measᵀ)`` in the tracker (world) frame
[rad]; its Jacobian is ``J_l(e)^{-1} Ω(x)`` with ``Ω`` the world-frame
angular-velocity Jacobian of the chain (:meth:`FullPoseModel.angular_jacobian`):
θ_i and α_i rotate about their joint's z and x axes, a and d do not rotate,
the base angles about the tracker axes, the tool angles about the probe's.

**Weights, units made commensurate.**  Position residuals [mm] and orientation
residuals [rad] are divided by their standard deviations,
``s² = σ_k² + τ_g²``: ``σ_k`` the per-point uncertainty of the measurement
(from the file, else the assumed ``measurement_std`` / ``orientation_std``)
and ``τ_g`` an extra standard deviation per group (position, orientation)
estimated from the residuals (variance-component estimation: ``τ_g`` is set so
that the group's weighted residual sum of squares equals its share of the
degrees of freedom, then the fit is repeated until ``τ`` settles).  The
tracker's own σ (0.01 mm) is far below what a geometric model leaves on a real
arm (tenths of a millimetre); without ``τ`` the weights would follow the
tracker's noise, not the model's error, and one group would swamp the other.

Units: mm and rad.
"""

from __future__ import annotations

import math
import time

import numpy as np
import scipy.optimize

from kincal.analysis import identifiability
from kincal.model.compliance import gravity_levers
from kincal.model.kinematics import check_deviations
from kincal.model.kinematics import propagate_frames
from kincal.model.error_model import CalibrationModel
from kincal.model.orientation import (
    angle_between,
    fit_constant_rotation,
    left_jacobian_inverse,
    matrix_to_rpy,
    rotation_log,
    rpy_to_matrix,
)
from kincal.units import angle_factor

_RAD_PER_DEG = angle_factor("deg")  # deg -> rad; rad / _RAD_PER_DEG -> deg (tables and reports)

__all__ = [
    "TOOL_ROTATION_NAMES",
    "FullPoseModel",
    "flange_rotations",
    "orientation_errors",
    "solve_full_pose",
    "start_tool_rotation",
]

TOOL_ROTATION_NAMES = ("tool_rx", "tool_ry", "tool_rz")

#: Assumed orientation standard deviation when the file has none [rad] (0.01 deg).
DEFAULT_ORIENTATION_STD = math.radians(0.01)


def _columns(v, m):
    """Components-first (3, M) or broadcastable (3, 1) to (M, 3)."""
    return np.broadcast_to(v, (3, m)).T


def flange_rotations(robot, joints, dh=None) -> np.ndarray:
    """World-to-flange rotations (M, 3, 3) of ``robot`` (base and flange frames applied)."""
    dh = np.zeros(robot.n_parameters) if dh is None else dh
    x, y, z, _ = propagate_frames(robot, joints, check_deviations(robot, dh))
    m = joints.shape[0]
    R = np.stack([_columns(x, m), _columns(y, m), _columns(z, m)], axis=-1)
    return R @ robot.flange[:3, :3]


def orientation_errors(R_predicted, R_measured) -> np.ndarray:
    """Per-pose orientation errors, the rotation angle between predicted and measured frames (M,) [rad]."""
    return angle_between(R_predicted, R_measured)


class FullPoseModel:
    """Predicted positions and orientations at fixed joint configurations.

    Parameters
    ----------
    model : CalibrationModel
        Positions part (groups dh, smr, base); its parameters come first.
    tool_rotation : array_like, shape (3, 3)
        Start value ``R_tool⁰`` of the probe frame in the flange frame.
    compliance_joints : sequence of int, optional
        Joints (numbered from 1) with a gravity-compliance parameter (see
        :func:`kincal.model.compliance.gravity_levers`): the model then evaluates the arm at the
        deflected joints ``q + k_j g_j(q)``.  Needs the ``dh`` group.

    Attributes
    ----------
    names, units : tuple of str
        ``model.names + TOOL_ROTATION_NAMES`` (+ ``compliance_qJ``, rad/m) and their units.
    """

    def __init__(self, model: CalibrationModel, tool_rotation, compliance_joints=()):
        self._base_model = model
        self.model = model
        self.tool_rotation = np.asarray(tool_rotation, dtype=float)
        if self.tool_rotation.shape != (3, 3):
            raise ValueError(f"tool_rotation must be (3, 3), got {self.tool_rotation.shape}")
        self.compliance_joints = tuple(int(j) for j in compliance_joints)
        if self.compliance_joints and "dh" not in model.groups:
            raise ValueError("the compliance group needs the dh group (its Jacobian uses the theta columns)")
        bad = [j for j in self.compliance_joints if not 1 <= j <= model.robot.n_joints
               or model.robot.joint_types[j - 1] != "R"]
        if bad:
            raise ValueError(f"compliance joints must be revolute joints 1..{model.robot.n_joints}, got {bad}")
        self.levers = gravity_levers(model.robot, model.joints, self.compliance_joints)  # (M, c) [m]
        self.names = (tuple(model.names) + TOOL_ROTATION_NAMES
                      + tuple(f"compliance_q{j}" for j in self.compliance_joints))
        self.units = tuple(model.units) + ("rad",) * 3 + ("rad/m",) * len(self.compliance_joints)
        self.n_geometric = model.n_params
        self._cache_key = None

    @property
    def n_params(self) -> int:
        return len(self.names)

    @property
    def n_poses(self) -> int:
        return self.model.n_poses

    def _parts(self, x):
        x = np.asarray(x, dtype=float)
        if x.shape != (self.n_params,):
            raise ValueError(f"full-pose parameter vector must have shape ({self.n_params},), got {x.shape}")
        self._deflect(x[self.n_geometric + 3:])
        return x[: self.n_geometric], x[self.n_geometric: self.n_geometric + 3]

    def _deflect(self, k) -> None:
        """Bind ``self.model`` to the joints deflected by the compliance parameters ``k`` [rad/m]."""
        if not self.compliance_joints:
            return
        key = tuple(np.asarray(k, dtype=float).tolist())
        if key == self._cache_key:
            return
        joints = self._base_model.joints.copy()
        joints[:, [j - 1 for j in self.compliance_joints]] += self.levers * np.asarray(k)
        self.model = CalibrationModel(self._base_model.robot, joints, identify=self._base_model.groups)
        self._cache_key = key

    def deflections(self, x) -> np.ndarray:
        """Joint deflections ``k_j g_j(q)`` (M, c) [rad] at ``x``."""
        return self.levers * np.asarray(x, dtype=float)[self.n_geometric + 3:]

    def _compliance_columns(self, J, x_geo):
        """∂/∂k_j = (∂/∂θ_j) g_j(q): a joint deflection acts like a theta offset, scaled by the lever."""
        if not self.compliance_joints:
            return J
        n = self.model.robot.n_joints
        theta = self.model.slices["dh"].start + 3 * n
        cols = [J[..., theta + j - 1] * self.levers[:, None, k] for k, j in enumerate(self.compliance_joints)]
        return np.concatenate([J, np.stack(cols, axis=-1)], axis=-1)

    def _base_rotation(self, x_geo):
        base = self.model.group(x_geo, "base")
        return np.eye(3) if base is None else rpy_to_matrix(base[3:])

    def positions(self, x) -> np.ndarray:
        """Predicted probe positions (M, 3) [mm]."""
        x_geo = self._parts(x)[0]  # binds self.model to the deflected joints first
        return self.model.positions(x_geo)

    def rotations(self, x) -> np.ndarray:
        """Predicted probe-frame rotations in the world frame, (M, 3, 3)."""
        x_geo, x_tool = self._parts(x)
        dh, _, _ = self.model.split(x_geo)
        R = flange_rotations(self.model.robot, self.model.joints, dh)
        return self._base_rotation(x_geo) @ R @ self.tool_rotation @ rpy_to_matrix(x_tool)

    def tool_rotation_at(self, x) -> np.ndarray:
        """The probe frame's rotation in the flange frame at ``x``, (3, 3)."""
        return self.tool_rotation @ rpy_to_matrix(self._parts(x)[1])

    def position_jacobian(self, x) -> np.ndarray:
        """``∂p/∂x`` (M, 3, P) [mm/rad, mm/mm]; the tool angles move no point."""
        x_geo = self._parts(x)[0]
        J = self.model.jacobian(x_geo)
        J = np.concatenate([J, np.zeros(J.shape[:2] + (3,))], axis=-1)
        return self._compliance_columns(J, x_geo)

    def angular_jacobian(self, x) -> np.ndarray:
        """World-frame angular-velocity Jacobian ``Ω`` (M, 3, P): ``δR = [Ω δx]× R_pred``.

        DH: θ_i about its joint axis, α about the link's x axis (Hayati's β
        about its y axis); a and d do not rotate.  Base ``rx, ry, rz``: about
        ``Rz Ry x̂``, ``Rz ŷ``, ``ẑ``.  Tool: the same rule in the probe frame.
        """
        x_geo, x_tool = self._parts(x)
        model, robot = self.model, self.model.robot
        m, n = model.n_poses, robot.n_joints
        dh, _, base = model.split(x_geo)
        frame, links = propagate_frames(robot, model.joints, check_deviations(robot, dh), record=True)
        Rb = self._base_rotation(x_geo)
        W = np.zeros((m, 3, self.n_geometric + 3))
        if "dh" in model.groups:
            start = model.slices["dh"].start
            modified = robot.convention == "modified"
            for i, link in enumerate(links):
                if modified:
                    W[:, :, start + i] = _columns(link["x_before"], m)
                    W[:, :, start + 3 * n + i] = _columns(link["z_after"], m)
                    if robot.hayati_mask[i]:
                        W[:, :, start + 2 * n + i] = _columns(link["y_beta"], m)
                else:
                    W[:, :, start + i] = _columns(link["x_after"], m)
                    W[:, :, start + 3 * n + i] = _columns(link["z_before"], m)
            W = np.einsum("ij,mjp->mip", Rb, W)
        if base is not None:
            s = model.slices["base"]
            rx, ry, rz = base[3:]
            Rz = rpy_to_matrix([0.0, 0.0, rz])
            Ry = rpy_to_matrix([0.0, ry, 0.0])
            W[:, :, s.start + 3] = Rz @ Ry @ np.array([1.0, 0.0, 0.0])
            W[:, :, s.start + 4] = Rz @ np.array([0.0, 1.0, 0.0])
            W[:, :, s.start + 5] = np.array([0.0, 0.0, 1.0])
        x, y, z, _ = frame
        R_last = np.stack([_columns(x, m), _columns(y, m), _columns(z, m)], axis=-1)
        P = Rb @ R_last @ robot.flange[:3, :3] @ self.tool_rotation  # (M, 3, 3)
        tz = rpy_to_matrix([0.0, 0.0, x_tool[2]])
        ty = rpy_to_matrix([0.0, x_tool[1], 0.0])
        k = self.n_geometric
        W[:, :, k] = P @ (tz @ ty @ np.array([1.0, 0.0, 0.0]))
        W[:, :, k + 1] = P @ (tz @ np.array([0.0, 1.0, 0.0]))
        W[:, :, k + 2] = P @ np.array([0.0, 0.0, 1.0])
        return self._compliance_columns(W[..., : k + 3], x_geo)

    def orientation_residuals(self, x, R_measured) -> np.ndarray:
        """``e = log(R_pred R_measᵀ)`` (M, 3) [rad], world frame."""
        return rotation_log(self.rotations(x) @ np.swapaxes(R_measured, -1, -2))

    def orientation_jacobian(self, x, R_measured) -> np.ndarray:
        """``∂e/∂x = J_l(e)^{-1} Ω(x)`` (M, 3, P) [rad/rad, rad/mm]."""
        e = self.orientation_residuals(x, R_measured)
        return left_jacobian_inverse(e) @ self.angular_jacobian(x)


def variance_component(r2, s2, target) -> float:
    """τ² ≥ 0 with ``Σ r²/(s² + τ²) = target`` (0 if already below), by bisection."""
    if target <= 0 or np.sum(r2 / s2) <= target:
        return 0.0
    lo, hi = 0.0, float(np.max(r2)) * len(r2) / max(target, 1e-12) + float(np.max(s2))
    for _ in range(100):
        mid = 0.5 * (lo + hi)
        if np.sum(r2 / (s2 + mid)) > target:
            lo = mid
        else:
            hi = mid
        if hi - lo <= 1e-12 * max(hi, 1e-300):
            break
    return 0.5 * (lo + hi)


def solve_full_pose(fmodel: FullPoseModel, measured_positions, measured_rotations, mask, *,
                    position_std, orientation_std, use_orientation: bool = True,
                    variance_components: bool = True, max_rounds: int = 12, tol: float = 1e-3,
                    xtol: float = 1e-12, ftol: float = 1e-12, gtol: float = 1e-12) -> dict:
    """Weighted nonlinear least squares on positions and orientations (Levenberg–Marquardt).

    Parameters
    ----------
    fmodel : FullPoseModel
    measured_positions : array_like, shape (M, 3)
        [mm], the model's (working) frame.
    measured_rotations : array_like, shape (M, 3, 3)
        Measured probe-frame rotations in the same frame.
    mask : array_like of bool, shape (P,)
        Identified parameters (a full-rank set, e.g. from the selection).
    position_std : array_like, shape (M, 3)
        Per-point position standard deviations σ_k [mm].
    orientation_std : array_like, shape (M, 3)
        Per-point orientation standard deviations [rad].
    use_orientation : bool
        ``False``: positions only (the same weighting, for comparisons).
    variance_components : bool
        Estimate the extra per-group standard deviations τ (see the module
        docstring); ``False`` trusts σ_k.
    max_rounds, tol
        Refits until τ changes by less than ``tol`` (relative).
    xtol, ftol, gtol
        :func:`scipy.optimize.least_squares` tolerances.

    Returns
    -------
    dict
        ``estimate`` (P,), ``covariance`` (P, P) (zero rows for fixed
        parameters; first order, at the solution, with the final weights),
        ``tau_position_mm``, ``tau_orientation_rad``, ``rounds``,
        ``converged``, ``nfev``, ``position_rms_mm``, ``orientation_rms_rad``
        (identification residuals), ``weighted_rss``, ``dof``.
    """
    mask = np.asarray(mask, bool)
    P = fmodel.n_params
    y_pos = np.asarray(measured_positions, dtype=float)
    R_meas = np.asarray(measured_rotations, dtype=float)
    sp2 = np.asarray(position_std, dtype=float) ** 2
    so2 = np.asarray(orientation_std, dtype=float) ** 2
    m = fmodel.n_poses
    x = np.zeros(P)
    idx = np.flatnonzero(mask)
    n_obs = 3 * m * (2 if use_orientation else 1)
    dof = n_obs - idx.size
    tau_p2 = tau_o2 = 0.0
    if variance_components:  # start from the residuals at the start point
        r0 = fmodel.positions(x) - y_pos
        tau_p2 = float(np.mean(r0**2))
        if use_orientation:
            tau_o2 = float(np.mean(fmodel.orientation_residuals(x, R_meas) ** 2))
    J0 = fmodel.position_jacobian(x)[..., idx].reshape(-1, idx.size)
    if use_orientation:
        J0 = np.vstack([J0 / math.sqrt(np.mean(sp2) + tau_p2),
                        fmodel.orientation_jacobian(x, R_meas)[..., idx].reshape(-1, idx.size)
                        / math.sqrt(np.mean(so2) + tau_o2)])
    scale = 1.0 / np.where(np.linalg.norm(J0, axis=0) > 0, np.linalg.norm(J0, axis=0), 1.0)
    nfev = 0
    converged = False
    rounds = 0
    solution = None
    for rounds in range(1, max_rounds + 1):  # noqa: B007 - the count is reported after the loop
        wp = 1.0 / np.sqrt(sp2 + tau_p2)
        wo = 1.0 / np.sqrt(so2 + tau_o2)

        def full(y):
            out = x.copy()
            out[idx] = x[idx] + scale * y
            return out

        def residual(y):
            xf = full(y)
            r = ((fmodel.positions(xf) - y_pos) * wp).ravel()
            if use_orientation:
                r = np.concatenate([r, (fmodel.orientation_residuals(xf, R_meas) * wo).ravel()])
            return r

        def jacobian(y):
            xf = full(y)
            J = (fmodel.position_jacobian(xf)[..., idx] * wp[..., None]).reshape(-1, idx.size)
            if use_orientation:
                Jo = (fmodel.orientation_jacobian(xf, R_meas)[..., idx] * wo[..., None]).reshape(-1, idx.size)
                J = np.vstack([J, Jo])
            return J * scale

        solution = scipy.optimize.least_squares(residual, np.zeros(idx.size), jac=jacobian, method="lm",
                                                xtol=xtol, ftol=ftol, gtol=gtol)
        nfev += int(solution.nfev)
        x = full(solution.x)
        if not variance_components:
            converged = bool(solution.success)
            break
        rp2 = (fmodel.positions(x) - y_pos) ** 2
        share = dof / n_obs
        new_p2 = variance_component(rp2.ravel(), sp2.ravel(), share * rp2.size)
        new_o2 = 0.0
        if use_orientation:
            ro2 = fmodel.orientation_residuals(x, R_meas) ** 2
            new_o2 = variance_component(ro2.ravel(), so2.ravel(), share * ro2.size)
        change = max(abs(math.sqrt(new_p2) - math.sqrt(tau_p2)) / max(math.sqrt(new_p2), 1e-300),
                     abs(math.sqrt(new_o2) - math.sqrt(tau_o2)) / max(math.sqrt(new_o2), 1e-300) if use_orientation else 0.0)
        tau_p2, tau_o2 = new_p2, new_o2
        if change < tol:
            converged = bool(solution.success)
            break
    wp = 1.0 / np.sqrt(sp2 + tau_p2)
    wo = 1.0 / np.sqrt(so2 + tau_o2)
    J = (fmodel.position_jacobian(x)[..., idx] * wp[..., None]).reshape(-1, idx.size)
    rp = fmodel.positions(x) - y_pos
    rss = float(np.sum((rp * wp) ** 2))
    if use_orientation:
        Jo = (fmodel.orientation_jacobian(x, R_meas)[..., idx] * wo[..., None]).reshape(-1, idx.size)
        J = np.vstack([J, Jo])
        ro = fmodel.orientation_residuals(x, R_meas)
        rss += float(np.sum((ro * wo) ** 2))
    info = identifiability.analyse(J, [str(i) for i in range(idx.size)])
    _, sv, vt = np.linalg.svd(J * info.scale, full_matrices=False)
    V = vt[: info.rank].T
    cov_i = info.scale[:, None] * ((V / sv[: info.rank] ** 2) @ V.T) * info.scale[None, :]
    covariance = np.zeros((P, P))
    covariance[np.ix_(idx, idx)] = cov_i
    rotations = fmodel.rotations(x)
    return {
        "estimate": x,
        "covariance": covariance,
        "tau_position_mm": math.sqrt(tau_p2),
        "tau_orientation_rad": math.sqrt(tau_o2) if use_orientation else None,
        "rounds": rounds,
        "converged": converged,
        "nfev": nfev,
        "message": None if solution is None else str(solution.message),
        "position_rms_mm": float(np.sqrt(np.mean(np.sum(rp**2, -1)))),
        "orientation_rms_rad": float(np.sqrt(np.mean(orientation_errors(rotations, R_meas) ** 2))),
        "weighted_rss": rss,
        "dof": int(dof),
        "rank": int(info.rank),
    }


def start_tool_rotation(model: CalibrationModel, measured_rotations) -> np.ndarray:
    """Closed-form probe rotation in the flange frame for the model at its start point, (3, 3)."""
    return fit_constant_rotation(flange_rotations(model.robot, model.joints), measured_rotations)


# ---------------------------------------------------------------------------
# The own-arm workflow's full-pose stage (called by calibrate_arm)
# ---------------------------------------------------------------------------

#: Options of the full-pose identification (calibrate_arm passes them here).
FULL_POSE_OPTIONS = ("measurement_std", "orientation_std", "variance_components")


def wants_full_pose(orientation, dataset, method: str) -> bool:
    """Whether :func:`~kincal.arm.workflow.calibrate_arm` identifies from full poses.

    ``orientation`` ``"auto"`` (default): when the dataset has orientations and
    the method is ``lm``; ``True``: required (error otherwise); ``False``: positions only.

    Raises
    ------
    ValueError
        ``orientation=True`` without orientations in the data or with another method.
    """
    if isinstance(orientation, str):
        key = orientation.strip().lower()
        if key not in ("auto", "on", "off", "true", "false"):
            raise ValueError(f"orientation must be 'auto', 'on' or 'off' (or a bool), got {orientation!r}")
        orientation = "auto" if key == "auto" else key in ("on", "true")
    has = getattr(dataset, "orientations", None) is not None
    if orientation == "auto":
        return has and method == "lm"
    if not orientation:
        return False
    if not has:
        raise ValueError(f"orientation=on but dataset {dataset.source!r} has no orientation columns (rx_…, ry_…, rz_…)")
    if method != "lm":
        raise ValueError(f"full-pose identification is implemented for method 'lm' only, not {method!r}; "
                         "use orientation=off for the other methods (positions only)")
    return True


def dataset_rotations(dataset, frame_rotation=None) -> np.ndarray:
    """Measured probe rotations (M, 3, 3) of a full-pose dataset, optionally pre-multiplied by the transpose of ``frame_rotation``."""
    R = rpy_to_matrix(dataset.orientations)
    return R if frame_rotation is None else np.einsum("ji,mjk->mik", frame_rotation, R)


def per_point_std(dataset, *, measurement_std: float, orientation_std: float) -> tuple[np.ndarray, np.ndarray]:
    """Per-point standard deviations (M, 3) [mm] and (M, 3) [rad]: the file's, else the assumed ones."""
    m = dataset.n_poses
    sp = dataset.position_std if dataset.position_std is not None else np.full((m, 3), float(measurement_std))
    so = dataset.orientation_std if dataset.orientation_std is not None else np.full((m, 3), float(orientation_std))
    return sp, so


def identify_full_pose(model: CalibrationModel, dataset, rotations, candidates, tiers, *, rtol, select=True,
                       measurement_std=None, orientation_std=None, variance_components=True, say=None,
                       use_orientation=True, compliance_joints=(), positions_selection=None):
    """Selection and identification from positions and orientations (the workflow's steps 2–3).

    Parameters
    ----------
    model : CalibrationModel
        In the working (registered) frame.
    dataset : Dataset
        Identification data, positions in the working frame.
    rotations : ndarray, shape (M, 3, 3)
        Measured probe rotations in the working frame.
    candidates : ndarray of bool, shape (p,)
        Candidate geometric parameters (the tool angles are always candidates).
    tiers : list of lists of int
        Priority tiers of the geometric columns; the tool angles form the last tier.
    rtol : float
        Rank tolerance.
    select : bool
        Pivoted-QR selection (as for positions); ``False`` identifies all candidates.
    measurement_std, orientation_std : float, optional
        Assumed σ where the file has no per-point values [mm], [rad].
    variance_components : bool
        Estimate the extra σ per group (module docstring).
    use_orientation : bool
        ``False``: positions only (the compliance group needs this solver
        even without orientations).
    compliance_joints : sequence of int
        Joints with a gravity-compliance parameter (:func:`kincal.model.compliance.gravity_levers`).
    positions_selection : ParameterSelection, optional
        The positions-only selection of the same candidates, if already made (else computed).

    Returns
    -------
    selection : ParameterSelection
        Over ``model.names + TOOL_ROTATION_NAMES``.
    result : CalibrationResult
        ``names`` include the tool angles (last three).
    info : dict
        ``tool_rotation`` (3, 3) and rpy [deg] in the flange frame, the
        variance components, the parameters identifiable only with
        orientations, per-point weighting facts.
    """
    from kincal.calibration.spec import DEFAULT_MEASUREMENT_STD
    from kincal.calibration import diagnostics as D
    from kincal.calibration.base import CalibrationResult
    from kincal.calibration.selection import FixedParameter, ParameterSelection, select_parameters

    say = say or (lambda message: None)
    measurement_std = DEFAULT_MEASUREMENT_STD if measurement_std is None else float(measurement_std)
    orientation_std = DEFAULT_ORIENTATION_STD if orientation_std is None else float(orientation_std)
    for name, value in (("measurement_std", measurement_std), ("orientation_std", orientation_std)):
        if not (np.isfinite(value) and value > 0):
            raise ValueError(f"{name} must be positive and finite, got {value}")
    sp, so = per_point_std(dataset, measurement_std=measurement_std, orientation_std=orientation_std)
    if rotations is None:
        use_orientation = False
        rotations = np.broadcast_to(np.eye(3), (dataset.n_poses, 3, 3))
    tool0 = start_tool_rotation(model, rotations) if use_orientation else np.eye(3)
    fmodel = FullPoseModel(model, tool0, compliance_joints=compliance_joints)
    p = model.n_params
    n_c = len(fmodel.compliance_joints)
    x0 = np.zeros(fmodel.n_params)
    Jp = fmodel.position_jacobian(x0)
    # Rows weighted by the typical per-point σ of each group: the units made commensurate for the rank test.
    sigma_p, sigma_o = float(np.median(sp)), float(np.median(so))
    if use_orientation:
        Jo = fmodel.orientation_jacobian(x0, rotations)
        stacked = np.concatenate([Jp / sigma_p, Jo / sigma_o], axis=1)  # (M, 6, P)
    else:
        stacked = Jp / sigma_p
    cand = np.concatenate([np.asarray(candidates, bool), np.full(3, bool(use_orientation)), np.ones(n_c, bool)])
    all_tiers = [list(t) for t in tiers] + [list(range(p, p + 3)), list(range(p + 3, p + 3 + n_c))]
    if select:
        selection = select_parameters(stacked, fmodel.names, candidates=cand, tiers=all_tiers, rtol=rtol)
        positions_only = positions_selection if positions_selection is not None else select_parameters(
            Jp[..., :p], model.names, candidates=np.asarray(candidates, bool), tiers=tiers, rtol=rtol)
        gained = [n for n in selection.selected_names if n in model.names and n not in positions_only.selected_names]
    else:
        fixed = tuple(FixedParameter(n, "excluded") for n, c in zip(fmodel.names, cand) if not c)
        selection = ParameterSelection(names=fmodel.names, selected=cand.copy(), fixed=fixed,
                                       rank=identifiability.analyse(identifiability.stack(stacked)[:, cand],
                                                                    [n for n, c in zip(fmodel.names, cand) if c],
                                                                    rtol=rtol).rank,
                                       pivots={}, rtol=float(rtol))
        positions_only, gained = None, []
    if not selection.selected.any():
        raise ValueError("no identifiable parameter among the candidates")
    say(f"selection (full pose): {int(selection.selected.sum())} identified"
        + (f"; identifiable only with orientations: {', '.join(gained)}" if gained else ""))
    say(f"identification: Levenberg-Marquardt on {dataset.n_poses} poses ("
        + ("positions and orientations" if use_orientation else "positions")
        + (f", compliance of joints {', '.join(map(str, fmodel.compliance_joints))}" if n_c else "") + ")")
    started = time.perf_counter()
    solved = solve_full_pose(fmodel, dataset.positions, rotations, selection.selected, position_std=sp,
                             orientation_std=so, variance_components=bool(variance_components),
                             use_orientation=use_orientation)
    diagnostics = D.Diagnostics(family=D.FullPoseDiagnostics(
        convergence=D.FullPoseConvergence(converged=bool(solved["converged"]), nfev=int(solved["nfev"]),
                                          rounds=int(solved["rounds"]), message=solved["message"]),
        residual_rms_mm=solved["position_rms_mm"],
        orientation_residual_rms_deg=solved["orientation_rms_rad"] / _RAD_PER_DEG if use_orientation else None,
        full_pose=bool(use_orientation),
        deficiency_policy="fixed parameters keep their nominal value (pivoted-QR selection on positions "
                          "and orientations)",
    ))
    result = CalibrationResult(
        method="lm", names=fmodel.names, units=fmodel.units, estimate=solved["estimate"],
        covariance=solved["covariance"], mask=selection.selected.copy(), diagnostics=diagnostics,
        options={"measurement_std": measurement_std, "orientation_std": orientation_std,
                 "variance_components": bool(variance_components), "full_pose": bool(use_orientation),
                 "compliance_joints": list(fmodel.compliance_joints)},
        groups=model.groups, run_time_s=time.perf_counter() - started,
    )
    tool = fmodel.tool_rotation_at(solved["estimate"])
    T = np.eye(4)
    T[:3, :3] = tool
    k = solved["estimate"][p + 3:]
    kstd = np.sqrt(np.clip(np.diag(solved["covariance"])[p + 3:], 0, None))
    info = {
        "used": bool(use_orientation),
        "compliance": None if not n_c else {
            "joints": list(fmodel.compliance_joints),
            "k_rad_per_m": {f"q{j}": float(v) for j, v in zip(fmodel.compliance_joints, k)},
            "k_std_rad_per_m": {f"q{j}": float(v) for j, v in zip(fmodel.compliance_joints, kstd)},
            "max_deflection_deg": {f"q{j}": float(np.abs(fmodel.deflections(solved["estimate"])[:, i]).max() / _RAD_PER_DEG)
                                   for i, j in enumerate(fmodel.compliance_joints)},
            "model": "dq_j = k_j g_j(q), g_j the lever [m] of a unit weight at the flange about joint j "
                     "(kincal.model.compliance); stored in robot.toml ([compliance]) and applied by every command",
        },
        "tool_rotation": tool,
        "tool_rpy_deg": matrix_to_rpy(T) / _RAD_PER_DEG,
        "tool_rotation_frame": "probe frame in the flange frame, R = Rz(yaw) Ry(pitch) Rx(roll)",
        "identifiable_only_with_orientations": gained,
        "positions_only_selection": None if positions_only is None else list(positions_only.selected_names),
        "per_point_std_from_file": {"position": dataset.position_std is not None,
                                    "orientation": dataset.orientation_std is not None},
        "assumed_std": {"position_mm": measurement_std, "orientation_deg": orientation_std / _RAD_PER_DEG},
        "median_point_std": {"position_mm": sigma_p, "orientation_deg": sigma_o / _RAD_PER_DEG},
        "variance_components": {
            "estimated": bool(variance_components),
            "position_only": not use_orientation,
            "tau_position_mm": solved["tau_position_mm"],
            "tau_orientation_deg": None if solved["tau_orientation_rad"] is None
            else solved["tau_orientation_rad"] / _RAD_PER_DEG,
            "note": "extra standard deviation per group added to the per-point σ (s² = σ² + τ²), estimated "
                    "from the residuals; it weighs positions [mm] against orientations [rad]",
        },
        "weighted_rss": solved["weighted_rss"],
        "dof": solved["dof"],
    }
    return selection, result, info


def evaluate_orientations(models: dict, sets: dict, fit_set: str, tool_rotations: dict | None = None,
                          joints_for=None) -> dict:
    """Orientation errors of several arms on several full-pose datasets.

    Parameters
    ----------
    models : dict of str to Robot
        Arms in the tracker frame (e.g. nominal, registered, calibrated).
    sets : dict of str to Dataset
        Data sets with orientations (tracker frame).
    fit_set : str
        Set on which a model's tool rotation is fitted in closed form when
        ``tool_rotations`` does not give it (positions-only models do not
        identify the probe's orientation).
    tool_rotations : dict of str to ndarray (3, 3), optional
        Known tool rotations (the full-pose calibrated arm).
    joints_for : callable(name, joints) -> joints, optional
        The joints at which model ``name`` is evaluated (compliance deflection).

    Returns
    -------
    dict
        ``{set: {model: stats}}`` with :func:`kincal.analysis.metrics.error_statistics`
        of the per-pose angle [deg], plus ``"tool_rotation_source"``.
    """
    from kincal.analysis.metrics import error_statistics

    tool_rotations = dict(tool_rotations or {})
    joints_for = joints_for or (lambda name, joints: joints)
    source = {}
    fit = sets[fit_set]
    for name, robot in models.items():
        if name not in tool_rotations:
            tool_rotations[name] = fit_constant_rotation(flange_rotations(robot, joints_for(name, fit.joints)),
                                                         dataset_rotations(fit))
            source[name] = f"fitted in closed form on the {fit_set} poses"
        else:
            source.setdefault(name, "identified")
    out: dict = {"tool_rotation_source": source}
    for label, data in sets.items():
        if data is None:
            continue
        R_meas = dataset_rotations(data)
        out[label] = {}
        for name, robot in models.items():
            angles = orientation_errors(flange_rotations(robot, joints_for(name, data.joints)) @ tool_rotations[name],
                                        R_meas)
            out[label][name] = error_statistics(angles / _RAD_PER_DEG)
    return out


#: Default compliant joints: the shoulder and elbow, which carry the arm's weight.
DEFAULT_COMPLIANCE_JOINTS = (2, 3)
