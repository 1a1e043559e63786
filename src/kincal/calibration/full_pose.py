"""Full-pose identification: measured positions *and* orientations of the tool frame.

A 6D probe (a laser tracker's T-Mac, a camera target) gives, at every pose, the position of a
point and the orientation of a frame on the flange.  The measurement model adds to
:class:`~kincal.model.error_model.CalibrationModel` the constant rotation of the probe frame in the
flange frame,

    R_pred(x) = R_base(x_base) · R_flange(q; X_N + x_dh) · R_tool⁰ · Rz Ry Rx(x_tool)

(``R_tool⁰`` the closed-form start :func:`start_tool_rotation`; ``x_tool = tool_rx, tool_ry,
tool_rz`` [rad]).  The orientation residual is the rotation vector ``e = log(R_pred R_measᵀ)`` in
the world frame [rad], with Jacobian ``J_l(e)^{-1} Ω(x)`` (:meth:`FullPoseModel.angular_jacobian`).

**Weights.**  Position [mm] and orientation [rad] residuals are divided by ``s = sqrt(σ_k² + τ_g²)``:
``σ_k`` the per-point σ (the file's, else ``measurement_std`` / ``orientation_std``) and ``τ_g`` an
extra σ per group estimated from the residuals (variance components: the group's weighted residual
sum of squares equals its share of the degrees of freedom; refitted until ``τ`` settles).  Without
``τ`` the weights would follow the tracker's noise (0.01 mm), not the model's error (tenths of a
millimetre on a real arm), and one group would swamp the other.

The method is registered as ``"full-pose"`` (:func:`identify_full_pose`); its orientations come
in the :class:`~kincal.calibration.base.Problem`.  Units: mm and rad.
"""

from __future__ import annotations

import math

import numpy as np
import scipy.optimize

from kincal.analysis.identifiability import pinv_covariance
from kincal.calibration import diagnostics as D
from kincal.calibration.spec import DEFAULT_MEASUREMENT_STD
from kincal.calibration.base import CalibrationResult, Problem, register_method
from kincal.model.compliance import gravity_levers
from kincal.model.error_model import CalibrationModel
from kincal.model.kinematics import check_deviations, propagate_frames
from kincal.model.orientation import (angle_between, fit_constant_rotation, left_jacobian_inverse, rotation_log,
                                      rpy_to_matrix)
from kincal.units import angle_factor

_RAD_PER_DEG = angle_factor("deg")

__all__ = ["TOOL_ROTATION_NAMES", "FullPoseModel", "flange_rotations", "identify_full_pose", "solve_full_pose",
           "start_tool_rotation"]

TOOL_ROTATION_NAMES = ("tool_rx", "tool_ry", "tool_rz")

#: Assumed orientation standard deviation when the file has none [rad] (0.01 deg).
DEFAULT_ORIENTATION_STD = math.radians(0.01)

#: Options of the full-pose identification that :func:`~kincal.arm.workflow.calibrate_arm` passes on.
FULL_POSE_OPTIONS = ("measurement_std", "orientation_std", "variance_components")

#: Default compliant joints: the shoulder and elbow, which carry the arm's weight.
DEFAULT_COMPLIANCE_JOINTS = (2, 3)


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


def start_tool_rotation(model: CalibrationModel, measured_rotations) -> np.ndarray:
    """Closed-form probe rotation in the flange frame for the model at its start point, (3, 3)."""
    return fit_constant_rotation(flange_rotations(model.robot, model.joints), measured_rotations)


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

    def _compliance_columns(self, J):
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
        return self._compliance_columns(J)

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
            start = model.slices["base"].start + 3
            W[:, :, start: start + 3] = _rpy_axes(base[3:])
        x, y, z, _ = frame
        R_last = np.stack([_columns(x, m), _columns(y, m), _columns(z, m)], axis=-1)
        P = Rb @ R_last @ robot.flange[:3, :3] @ self.tool_rotation  # (M, 3, 3)
        k = self.n_geometric
        W[:, :, k: k + 3] = P @ _rpy_axes(x_tool)
        return self._compliance_columns(W[..., : k + 3])

    def orientation_residuals(self, x, R_measured) -> np.ndarray:
        """``e = log(R_pred R_measᵀ)`` (M, 3) [rad], world frame."""
        return rotation_log(self.rotations(x) @ np.swapaxes(R_measured, -1, -2))

    def orientation_jacobian(self, x, R_measured) -> np.ndarray:
        """``∂e/∂x = J_l(e)^{-1} Ω(x)`` (M, 3, P) [rad/rad, rad/mm]."""
        e = self.orientation_residuals(x, R_measured)
        return left_jacobian_inverse(e) @ self.angular_jacobian(x)


def _rpy_axes(rpy) -> np.ndarray:
    """Axes (3, 3), as columns, about which ``rx, ry, rz`` of ``Rz(rz) Ry(ry) Rx(rx)`` rotate: ``Rz Ry x̂, Rz ŷ, ẑ``."""
    Rz = rpy_to_matrix([0.0, 0.0, rpy[2]])
    return np.stack([Rz @ rpy_to_matrix([0.0, rpy[1], 0.0])[:, 0], Rz[:, 1], np.array([0.0, 0.0, 1.0])], axis=-1)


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


class _WeightedProblem:
    """Whitened residuals and Jacobian of the identified entries ``idx`` at weights ``1 / s``."""

    def __init__(self, fmodel, y_pos, R_meas, idx, use_orientation):
        self.fmodel, self.y_pos, self.R_meas, self.idx, self.use_orientation = fmodel, y_pos, R_meas, idx, use_orientation

    def residual(self, x, wp, wo) -> np.ndarray:
        r = ((self.fmodel.positions(x) - self.y_pos) * wp).ravel()
        if self.use_orientation:
            r = np.concatenate([r, (self.fmodel.orientation_residuals(x, self.R_meas) * wo).ravel()])
        return r

    def jacobian(self, x, wp, wo) -> np.ndarray:
        J = (self.fmodel.position_jacobian(x)[..., self.idx] * wp[..., None]).reshape(-1, self.idx.size)
        if self.use_orientation:
            Jo = self.fmodel.orientation_jacobian(x, self.R_meas)[..., self.idx] * wo[..., None]
            J = np.vstack([J, Jo.reshape(-1, self.idx.size)])
        return J


def solve_full_pose(fmodel: FullPoseModel, measured_positions, measured_rotations, mask, *,
                    position_std, orientation_std, use_orientation: bool = True,
                    variance_components: bool = True, max_rounds: int = 12, tol: float = 1e-3,
                    xtol: float = 1e-12, ftol: float = 1e-12, gtol: float = 1e-12) -> dict:
    """Weighted nonlinear least squares on positions and orientations (Levenberg–Marquardt).

    Parameters
    ----------
    fmodel : FullPoseModel
    measured_positions : array_like, shape (M, 3)
        [mm], the model's frame.
    measured_rotations : array_like, shape (M, 3, 3)
        Measured probe-frame rotations in the same frame.
    mask : array_like of bool, shape (P,)
        Identified parameters (a full-rank set, e.g. from the selection).
    position_std, orientation_std : array_like, shape (M, 3)
        Per-point standard deviations σ_k [mm], [rad].
    use_orientation : bool
        ``False``: positions only (the same weighting).
    variance_components : bool
        Estimate the extra per-group σ τ (module docstring); ``False`` trusts σ_k.
    max_rounds, tol
        Refits until τ changes by less than ``tol`` (relative).
    xtol, ftol, gtol
        :func:`scipy.optimize.least_squares` tolerances.

    Returns
    -------
    dict
        ``estimate`` (P,), ``covariance`` (P, P) (zero rows for fixed parameters; first order, final
        weights), ``tau_position_mm``, ``tau_orientation_rad``, ``rounds``, ``converged``, ``nfev``,
        ``message``, ``position_rms_mm``, ``orientation_rms_rad``, ``weighted_rss``, ``dof``, ``rank``,
        ``tau_history`` (rounds, 2) [mm, rad] (τ after each round).
    """
    idx = np.flatnonzero(np.asarray(mask, bool))
    y_pos = np.asarray(measured_positions, dtype=float)
    R_meas = np.asarray(measured_rotations, dtype=float)
    sp2, so2 = np.asarray(position_std, dtype=float) ** 2, np.asarray(orientation_std, dtype=float) ** 2
    weighted = _WeightedProblem(fmodel, y_pos, R_meas, idx, use_orientation)
    x = np.zeros(fmodel.n_params)
    n_obs = 3 * fmodel.n_poses * (2 if use_orientation else 1)
    dof = n_obs - idx.size
    tau_p2 = tau_o2 = 0.0
    if variance_components:  # start from the residuals at the start point
        tau_p2 = float(np.mean((fmodel.positions(x) - y_pos) ** 2))
        tau_o2 = float(np.mean(fmodel.orientation_residuals(x, R_meas) ** 2)) if use_orientation else 0.0
    # column scale at the start, each group weighted by its mean σ (positions only: unweighted)
    w0 = 1 / math.sqrt(np.mean(sp2) + tau_p2) if use_orientation else 1.0
    J0 = weighted.jacobian(x, np.full_like(sp2, w0), np.full_like(so2, 1 / math.sqrt(np.mean(so2) + tau_o2)))
    norms = np.linalg.norm(J0, axis=0)
    scale = 1.0 / np.where(norms > 0, norms, 1.0)
    nfev, converged, solution, taus = 0, False, None, []
    for _ in range(max_rounds):
        wp, wo = 1.0 / np.sqrt(sp2 + tau_p2), 1.0 / np.sqrt(so2 + tau_o2)
        x_round = x.copy()

        def full(y, x_round=x_round):
            out = x_round.copy()
            out[idx] += scale * y
            return out

        solution = scipy.optimize.least_squares(lambda y: weighted.residual(full(y), wp, wo), np.zeros(idx.size),
                                                jac=lambda y: weighted.jacobian(full(y), wp, wo) * scale,
                                                method="lm", xtol=xtol, ftol=ftol, gtol=gtol)
        nfev += int(solution.nfev)
        x = full(solution.x)
        if not variance_components:
            converged = bool(solution.success)
            taus.append((0.0, 0.0))
            break
        share = dof / n_obs
        rp2 = (fmodel.positions(x) - y_pos) ** 2
        new_p2 = variance_component(rp2.ravel(), sp2.ravel(), share * rp2.size)
        new_o2 = 0.0
        if use_orientation:
            ro2 = fmodel.orientation_residuals(x, R_meas) ** 2
            new_o2 = variance_component(ro2.ravel(), so2.ravel(), share * ro2.size)
        change = max(abs(math.sqrt(new_p2) - math.sqrt(tau_p2)) / max(math.sqrt(new_p2), 1e-300),
                     abs(math.sqrt(new_o2) - math.sqrt(tau_o2)) / max(math.sqrt(new_o2), 1e-300) if use_orientation
                     else 0.0)
        tau_p2, tau_o2 = new_p2, new_o2
        taus.append((math.sqrt(tau_p2), math.sqrt(tau_o2)))
        if change < tol:
            converged = bool(solution.success)
            break
    wp, wo = 1.0 / np.sqrt(sp2 + tau_p2), 1.0 / np.sqrt(so2 + tau_o2)
    block, rank = pinv_covariance(weighted.jacobian(x, wp, wo))
    covariance = np.zeros((fmodel.n_params, fmodel.n_params))
    covariance[np.ix_(idx, idx)] = block
    rp = fmodel.positions(x) - y_pos
    return {
        "estimate": x, "covariance": covariance,
        "tau_position_mm": math.sqrt(tau_p2), "tau_orientation_rad": math.sqrt(tau_o2) if use_orientation else None,
        "rounds": len(taus), "converged": converged, "nfev": nfev,
        "message": None if solution is None else str(solution.message),
        "position_rms_mm": float(np.sqrt(np.mean(np.sum(rp**2, -1)))),
        "orientation_rms_rad": float(np.sqrt(np.mean(angle_between(fmodel.rotations(x), R_meas) ** 2))),
        "weighted_rss": float(np.sum(weighted.residual(x, wp, wo) ** 2)), "dof": int(dof), "rank": rank,
        "tau_history": np.array(taus),
    }


_NO_PRIOR = "full-pose least squares has no prior, start or process noise"


@register_method("full-pose", not_used={
    **dict.fromkeys(("start", "prior_mean", "prior_std", "prior_covariance", "process_std", "process_covariance"),
                    _NO_PRIOR),
    "measurement_covariance": "full-pose least squares weighs per point and axis (measurement_std or the file's σ)"})
def identify_full_pose(problem: Problem, measurement_std=None, orientation_std=None, variance_components: bool = True,
                       compliance_joints=(), fixed_extra=()) -> CalibrationResult:
    """Weighted least squares on positions and, when the problem has them, orientations (module docstring).

    Parameters
    ----------
    problem : Problem
        ``problem.mask`` selects the geometric parameters; ``problem.orientations`` (M, 3, 3) adds the
        orientation residuals and the three tool angles (else they stay fixed).
    measurement_std, orientation_std : float, optional
        σ [mm], [rad] where the problem has no per-point values (default 0.01 mm, 0.01 deg).
    variance_components : bool
        Estimate the extra σ τ per group.
    compliance_joints : sequence of int
        Joints with a gravity-compliance parameter ``compliance_qJ`` [rad/m]
        (:func:`kincal.model.compliance.gravity_levers`); needs the ``dh`` group.
    fixed_extra : sequence of str
        Tool angles or compliance parameters kept at their start (e.g. merged by a selection).

    Returns
    -------
    CalibrationResult
        Parameters ``model.names + TOOL_ROTATION_NAMES`` (+ compliance); ``history`` holds the
        ``tau`` after each round (rounds, 2) [mm, rad] (the last one weighs the result) and the final
        ``weighted_rss`` (1,).
    """
    measurement_std, orientation_std = assumed_std(measurement_std, orientation_std)
    sp, so = per_point_std(problem.model.n_poses, problem.position_std, problem.orientation_std,
                           measurement_std=measurement_std, assumed_orientation_std=orientation_std)
    rotations = problem.orientations
    use_orientation = rotations is not None
    fmodel = full_pose_model(problem.model, rotations, compliance_joints)
    if not use_orientation:
        rotations = np.broadcast_to(np.eye(3), (problem.model.n_poses, 3, 3))
    unknown = sorted(set(fixed_extra) - set(fmodel.names[fmodel.n_geometric:]))
    if unknown:
        raise ValueError(f"fixed_extra names no tool or compliance parameter: {', '.join(unknown)}")
    mask = np.concatenate([problem.mask, np.full(3, use_orientation), np.ones(len(fmodel.compliance_joints), bool)])
    mask &= ~np.isin(np.array(fmodel.names), list(fixed_extra))
    solved = solve_full_pose(fmodel, problem.measured, rotations, mask, position_std=sp, orientation_std=so,
                             variance_components=bool(variance_components), use_orientation=use_orientation)
    diagnostics = D.Diagnostics(family=D.FullPoseDiagnostics(
        convergence=D.FullPoseConvergence(converged=solved["converged"], nfev=solved["nfev"],
                                          rounds=solved["rounds"], message=solved["message"]),
        residual_rms_mm=solved["position_rms_mm"],
        orientation_residual_rms_deg=solved["orientation_rms_rad"] / _RAD_PER_DEG if use_orientation else None,
        full_pose=use_orientation,
        deficiency_policy="fixed parameters keep their nominal value (pivoted-QR selection on positions "
                          "and orientations)"))
    return CalibrationResult(
        method="full-pose", names=fmodel.names, units=fmodel.units, estimate=solved["estimate"],
        covariance=solved["covariance"], mask=mask, diagnostics=diagnostics,
        history={"estimate": solved["estimate"][None], "tau": solved["tau_history"],
                 "weighted_rss": np.array([solved["weighted_rss"]])},
        options={"measurement_std": measurement_std, "orientation_std": orientation_std,
                 "variance_components": bool(variance_components), "full_pose": use_orientation,
                 "compliance_joints": list(fmodel.compliance_joints)})


def full_pose_model(model: CalibrationModel, rotations=None, compliance_joints=()) -> FullPoseModel:
    """The :class:`FullPoseModel` of ``model``, its tool rotation started in closed form on ``rotations``
    (M, 3, 3) (the identity without orientations)."""
    tool0 = np.eye(3) if rotations is None else start_tool_rotation(model, rotations)
    return FullPoseModel(model, tool0, compliance_joints)


def assumed_std(measurement_std=None, orientation_std=None) -> tuple[float, float]:
    """The assumed σ where the data have no per-point values [mm], [rad]: the given ones (checked), else the
    defaults (0.01 mm, :data:`DEFAULT_ORIENTATION_STD`)."""
    out = (DEFAULT_MEASUREMENT_STD if measurement_std is None else float(measurement_std),
           DEFAULT_ORIENTATION_STD if orientation_std is None else float(orientation_std))
    for name, value in zip(("measurement_std", "orientation_std"), out):
        if not (np.isfinite(value) and value > 0):
            raise ValueError(f"{name} must be positive and finite, got {value}")
    return out


def per_point_std(n_poses: int, position_std=None, orientation_std=None, *, measurement_std=None,
                  assumed_orientation_std=None) -> tuple[np.ndarray, np.ndarray]:
    """Per-point σ (M, 3) [mm] and (M, 3) [rad]: the data's, else the assumed ones (:func:`assumed_std`)."""
    sp0, so0 = assumed_std(measurement_std, assumed_orientation_std)
    sp = np.full((n_poses, 3), sp0) if position_std is None else position_std
    so = np.full((n_poses, 3), so0) if orientation_std is None else orientation_std
    return sp, so


def wants_full_pose(orientation, dataset, method: str) -> bool:
    """Whether :func:`~kincal.arm.workflow.calibrate_arm` identifies from full poses.

    ``orientation`` ``"auto"``: when the dataset has orientations and the method is ``lm``;
    ``True`` (``"on"``): required; ``False`` (``"off"``): positions only.

    Raises
    ------
    ValueError
        An unknown ``orientation``; ``"on"`` without orientations in the data or with another method.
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
