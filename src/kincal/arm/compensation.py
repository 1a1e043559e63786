"""Compensate Cartesian targets: joints that reach them on the calibrated arm, and the corrected
targets to send to a controller that only knows the nominal model.

1. **Nominal solution** ``q_nom``, the joints the controller itself would use: given (``q1_deg…``
   in the targets file), or damped least squares on the nominal arm within the joint limits from
   the nearest few of a seeded sample of configurations, the best start kept (or from ``reference``).
2. **Calibrated solution** ``q_cal``, reaching the target on the calibrated arm by damped least
   squares started at ``q_nom``: the correction is small, so it stays in the nominal solution's
   shoulder/elbow/wrist configuration (:func:`arm_configuration`); where it does not,
   ``configuration_change`` is flagged.  The joint motion ``max |q_cal − q_nom|`` is reported.
3. **Corrected target**, the nominal forward kinematics of ``q_cal``: the pose the nominal
   controller must be sent so that its inverse kinematics returns ``q_cal``.

Targets are tool-point positions (the SMR / TCP) in the calibrated arm's world frame, or full
poses (position and flange orientation at the tool point).  For a position target the calibrated
solution is the smallest joint change from the nominal one (minimum-norm steps), so the tool
orientation changes only by what the calibration requires.  The nominal model is placed in the
calibrated arm's base frame (the controller's user frame set from the measured base).  Everything
is batched over targets, with a damping factor per target.  Units: mm and rad.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation

from kincal.model.compliance import actual_joints
from kincal.errors import InputError
from kincal.model.kinematics import check_joints, joint_axes
from kincal.model.robot import Robot
from kincal.formats.robots import load_robot
from kincal.simulation.configurations import reach
from kincal.model.transforms import invert_transform

#: Angular errors are weighted as the displacement they cause at this lever arm [mm].
LEVER_ARM_MM = 1000.0

#: Converged when the position error is below this [mm] and the rotation below it / lever arm.
TOLERANCE_MM = 1e-7

#: A target whose best residual stays above this is out of reach [mm].
REACH_TOLERANCE_MM = 1e-3

#: Near-singular: smallest / largest singular value of the weighted task Jacobian below this.
SINGULAR_RATIO = 1e-3

#: Nominal solutions tried per position target (nearest seeds), the best kept.
N_STARTS = 8

#: Seeded joint configurations a position target's nominal solutions start from (:func:`seed_configurations`).
N_SEED_SAMPLES = 4096


#: The per-target flags, in the order of the CSV's ``flags`` column and of ``summary.json``.
FLAGS = ("out_of_reach", "outside_limits", "configuration_change", "near_singular", "nominal_failed")


class CompensationError(InputError):
    """Targets that cannot be compensated as asked (shape, values, robots that do not match)."""


def tool_frames(robot: Robot, q) -> tuple[np.ndarray, np.ndarray]:
    """World tool frames (flange orientation at the tool point) and their joint Jacobian.

    Parameters
    ----------
    robot : Robot
        A compliant robot (``robot.compliance``) is evaluated at the joints it reaches,
        ``q + k g(q)`` (:func:`kincal.model.compliance.actual_joints`); the Jacobian leaves out
        ``k ∂g/∂q`` (~1e-4 of the identity), which the damped least squares of :func:`solve_ik` absorbs.
    q : array_like, shape (M, n)
        Joint values [rad, mm].

    Returns
    -------
    world_T_tool : ndarray, shape (M, 4, 4)
        Lengths in mm.
    jacobian : ndarray, shape (M, 6, n)
        Rows 0–2: d(position)/dq [mm/rad, mm/mm]; rows 3–5: angular velocity (world frame) per
        unit joint rate [rad/rad, rad/mm].
    """
    q = check_joints(robot, q)
    frames, axes, origins = joint_axes(robot, actual_joints(robot, q))
    tool = frames[:, -1] @ robot.flange
    tool[:, :3, 3] = tool[:, :3, :3] @ robot.smr + tool[:, :3, 3]
    point = tool[:, :3, 3]
    revolute = np.array([t == "R" for t in robot.joint_types])
    linear = np.where(revolute[None, :, None], np.cross(axes, point[:, None, :] - origins), axes)
    angular = np.where(revolute[None, :, None], axes, 0.0)
    jacobian = np.concatenate([np.swapaxes(linear, 1, 2), np.swapaxes(angular, 1, 2)], axis=1)
    return tool, jacobian


def arm_configuration(robot: Robot, q) -> np.ndarray | None:
    """Shoulder, elbow and wrist configuration of a 6R arm, from its geometry, shape (M, 3), values ±1 (0 on a boundary).

    The up to eight inverse-kinematics solutions of one pose are told apart by three signs, each
    changing exactly at its singularity: shoulder ``sign((c − o1) · (z1 × z2))`` (the wrist point
    ``c`` in front of or behind the plane of axes 1 and 2), elbow ``sign(((o3 − o2) × (c − o2)) · z2)``
    (the elbow above or below the line from axis 2 to the wrist point), wrist ``sign((z4 × z6) · z5)``
    (the side of axis 4 that axis 6 lies on).  ``z_i``, ``o_i``: direction of joint axis i and a
    point on it (world frame); ``c`` the point of axis 4 nearest to axis 5 (the wrist centre).

    Parameters
    ----------
    robot : Robot
        Six revolute joints with axes 2 and 3 parallel (RS10N, UR); else None is returned.
    q : array_like, shape (M, 6)
        Joint values [rad].

    Returns
    -------
    ndarray of int, shape (M, 3), or None
    """
    if robot.n_joints != 6 or robot.joint_types != ("R",) * 6:
        return None
    _, axes, points = joint_axes(robot, actual_joints(robot, check_joints(robot, q)))
    z = [axes[:, i] for i in range(6)]
    o = [points[:, i] for i in range(6)]

    def dot(a, b):
        return np.einsum("mi,mi->m", a, b)

    if np.any(np.abs(np.abs(dot(z[1], z[2])) - 1.0) > 1e-6) or np.any(np.abs(dot(z[3], z[4])) > 1.0 - 1e-6):
        return None
    # c: the point o4 + s z4 nearest to the line (o5, z5)
    b, w0 = dot(z[3], z[4]), o[3] - o[4]
    s = (b * dot(z[4], w0) - dot(z[3], w0)) / (1.0 - b**2)
    c = o[3] + s[:, None] * z[3]
    shoulder = np.sign(dot(c - o[0], np.cross(z[0], z[1])))
    elbow = np.sign(dot(np.cross(o[2] - o[1], c - o[1]), z[1]))
    wrist = np.sign(dot(np.cross(z[3], z[5]), z[4]))
    return np.stack([shoulder, elbow, wrist], axis=-1).astype(int)


def configuration_change(robot: Robot, q_from, q_to) -> np.ndarray:
    """Whether ``q_to`` lies in another configuration (:func:`arm_configuration`) than ``q_from``, shape (M,).

    All False for an arm without such configurations (not 6R with axes 2 and 3 parallel).
    """
    before, after = arm_configuration(robot, q_from), arm_configuration(robot, q_to)
    if before is None:
        return np.zeros(np.asarray(q_from).shape[0], dtype=bool)
    return np.any(before != after, axis=-1)


def _errors(tool, target_position, target_rotation):
    """Task errors (M, 6): position [mm], then rotation vector of R_target R_toolᵀ [rad] (or zeros)."""
    e_p = target_position - tool[:, :3, 3]
    if target_rotation is None:
        return np.concatenate([e_p, np.zeros_like(e_p)], axis=1)
    e_r = Rotation.from_matrix(target_rotation @ np.swapaxes(tool[:, :3, :3], 1, 2)).as_rotvec()
    return np.concatenate([e_p, e_r], axis=1)


@dataclass(frozen=True, eq=False)
class IKResult:
    """Batched inverse-kinematics result.

    Attributes
    ----------
    q : ndarray, shape (M, n)
        Joint values [rad, mm].
    position_residual : ndarray, shape (M,)
        ``|p_target − p(q)|`` [mm].
    rotation_residual : ndarray, shape (M,)
        Angle of ``R_target R(q)ᵀ`` [rad] (0 for position targets).
    iterations : ndarray of int, shape (M,)
    converged : ndarray of bool, shape (M,)
    singular_ratio : ndarray, shape (M,)
        Smallest / largest singular value of the weighted task Jacobian at ``q``.
    """

    q: np.ndarray
    position_residual: np.ndarray
    rotation_residual: np.ndarray
    iterations: np.ndarray
    converged: np.ndarray
    singular_ratio: np.ndarray


def solve_ik(robot, target_position, q_start, *, target_rotation=None, max_iterations: int = 200,
             tolerance_mm: float = TOLERANCE_MM, lever_arm: float = LEVER_ARM_MM,
             within_limits: bool = False) -> IKResult:
    """Damped least squares (Levenberg–Marquardt) inverse kinematics, batched over targets.

    Minimises ``|e_p|² + lever_arm² |e_R|²`` per target, where ``e_p`` is the tool-point
    position error and ``e_R`` the rotation vector of ``R_target R(q)ᵀ`` (full-pose
    targets only).  Each target has its own damping ``λ``: a step that lowers its error
    is taken and ``λ`` shrinks (Gauss–Newton near the solution, quadratic convergence);
    one that does not is refused and ``λ`` grows (a shorter, gradient-like step).

    Parameters
    ----------
    robot : Robot or str
    target_position : array_like, shape (M, 3)
        Tool-point positions in the world frame [mm].
    q_start : array_like, shape (M, n)
        Start configurations [rad, mm]; the solution stays on their branch.
    target_rotation : array_like, shape (M, 3, 3), optional
        Tool orientations (world frame); position-only if omitted.
    max_iterations : int
    tolerance_mm : float
        Stop when the weighted error is below this [mm].
    lever_arm : float
        Weight of the rotation error [mm per rad].
    within_limits : bool
        Clip every step to the joint limits (projected steps), for searches that start
        far from the solution.

    Returns
    -------
    IKResult
    """
    robot = load_robot(robot)
    p_target = np.asarray(target_position, dtype=float)
    q = check_joints(robot, q_start, name="q_start").copy()
    m = q.shape[0]
    if p_target.shape != (m, 3):
        raise CompensationError(f"target positions must have shape ({m}, 3), got {p_target.shape}")
    r_target = None if target_rotation is None else np.asarray(target_rotation, dtype=float)
    rows = slice(0, 6) if r_target is not None else slice(0, 3)
    weights = np.array([1.0, 1.0, 1.0, lever_arm, lever_arm, lever_arm])[rows]
    tool, jac = tool_frames(robot, q)
    error = _errors(tool, p_target, r_target)[:, rows] * weights
    cost = np.einsum("mi,mi->m", error, error)
    scale = reach(robot)
    damping = np.full(m, 1e-6 * scale)  # λ [mm per rad]
    iterations = np.zeros(m, dtype=int)
    active = np.sqrt(cost) > tolerance_mm
    for _ in range(max_iterations):
        if not active.any():
            break
        idx = np.flatnonzero(active)
        J = jac[idx][:, rows] * weights[None, :, None]  # (k, r, n)
        e = error[idx]
        # Δq = Jᵀ (J Jᵀ + λ² I)⁻¹ e  (minimum-norm step: redundant joints stay where they are)
        gram = J @ np.swapaxes(J, 1, 2) + (damping[idx] ** 2)[:, None, None] * np.eye(J.shape[1])
        step = np.einsum("kri,kr->ki", J, np.linalg.solve(gram, e[..., None])[..., 0])
        q_new = q[idx] + step
        if within_limits:
            q_new = np.clip(q_new, robot.joint_limits[:, 0], robot.joint_limits[:, 1])
        tool_new, jac_new = tool_frames(robot, q_new)
        err_new = _errors(tool_new, p_target[idx], None if r_target is None else r_target[idx])[:, rows] * weights
        cost_new = np.einsum("mi,mi->m", err_new, err_new)
        better = cost_new < cost[idx]
        take = idx[better]
        q[take], error[take], cost[take], jac[take] = q_new[better], err_new[better], cost_new[better], jac_new[better]
        tool[take] = tool_new[better]
        damping[take] *= 0.3
        damping[idx[~better]] *= 10.0
        iterations[idx] += 1
        stuck = damping > 1e6 * scale
        active = (np.sqrt(cost) > tolerance_mm) & ~stuck
    full = _errors(tool, p_target, r_target)
    return IKResult(q=q, position_residual=np.linalg.norm(full[:, :3], axis=1),
                    rotation_residual=np.linalg.norm(full[:, 3:], axis=1), iterations=iterations,
                    converged=np.sqrt(cost) <= tolerance_mm, singular_ratio=_singular_ratio(jac[:, rows], weights))


def _singular_ratio(jacobian: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """σ_min/σ_max (M,) of the task Jacobians (M, r, n) with their rows weighted by ``weights`` (r,)."""
    s = np.linalg.svd(jacobian * weights[None, :, None], compute_uv=False)
    return s[:, -1] / np.where(s[:, 0] > 0, s[:, 0], 1.0)


def _wrap_into_limits(robot: Robot, q: np.ndarray) -> np.ndarray:
    """Revolute joints outside their limits moved by ±2π where that brings them inside."""
    q = q.copy()
    low, high = robot.joint_limits[:, 0], robot.joint_limits[:, 1]
    revolute = np.array([t == "R" for t in robot.joint_types])
    for shift in (2 * np.pi, -2 * np.pi):
        moved = q + shift
        fix = revolute & (q < low if shift > 0 else q > high) & (moved >= low) & (moved <= high)
        q = np.where(fix, moved, q)
    return q


@dataclass(frozen=True, eq=False)
class Compensation:
    """Result of :func:`compensate` (M targets, n joints; mm, rad).

    Attributes
    ----------
    target_position : ndarray, shape (M, 3)
        Targets, world frame [mm].
    target_rotation : ndarray, shape (M, 3, 3) or None
        Given tool orientations (None for position targets).
    q_nominal : ndarray, shape (M, n)
        The nominal controller's solution [rad, mm].
    q_calibrated : ndarray, shape (M, n)
        Joints that reach the target on the calibrated arm [rad, mm].
    corrected_world : ndarray, shape (M, 4, 4)
        Pose to send to the nominal controller, world frame [mm]: nominal FK of ``q_calibrated``.
    corrected_base : ndarray, shape (M, 4, 4)
        The same in the robot base frame [mm].
    residual_mm : ndarray, shape (M,)
        Calibrated arm at ``q_calibrated`` minus target, position [mm].
    rotation_residual_rad : ndarray, shape (M,)
    correction_mm : ndarray, shape (M,)
        ``|corrected − target|`` (position) [mm]: how far the controller's target moves.
    joint_change : ndarray, shape (M,)
        ``max_i |q_cal − q_nom|`` [rad or mm]: the joint motion, reported, never a flag by itself.
    out_of_reach, outside_limits, near_singular, configuration_change, nominal_failed : ndarray of bool, shape (M,)
        Flags (see :func:`compensate`).
    singular_ratio : ndarray, shape (M,)
    iterations : ndarray of int, shape (M,)
    settings : dict
    """

    target_position: np.ndarray
    target_rotation: np.ndarray | None
    q_nominal: np.ndarray
    q_calibrated: np.ndarray
    corrected_world: np.ndarray
    corrected_base: np.ndarray
    residual_mm: np.ndarray
    rotation_residual_rad: np.ndarray
    correction_mm: np.ndarray
    joint_change: np.ndarray
    out_of_reach: np.ndarray
    outside_limits: np.ndarray
    near_singular: np.ndarray
    configuration_change: np.ndarray
    nominal_failed: np.ndarray
    singular_ratio: np.ndarray
    iterations: np.ndarray
    settings: dict = field(default_factory=dict)

    @property
    def n_targets(self) -> int:
        return self.target_position.shape[0]

    @property
    def ok(self) -> np.ndarray:
        """Targets reached on the calibrated arm within limits in the program's configuration, shape (M,)."""
        return ~(self.out_of_reach | self.outside_limits | self.configuration_change | self.nominal_failed)

    def summary(self) -> dict:
        """JSON-ready counts and statistics."""
        ok = self.ok

        def stats(values):
            values = values[ok]
            if values.size == 0:
                return None
            return {"mean": float(values.mean()), "rms": float(np.sqrt(np.mean(values**2))),
                    "max": float(values.max())}

        return {
            "n_targets": self.n_targets,
            "n_compensated": int(ok.sum()),
            "flags": {name: int(getattr(self, name).sum()) for name in
                      FLAGS},
            "correction_mm": stats(self.correction_mm),
            "residual_mm": stats(self.residual_mm),
            "rotation_residual_rad": stats(self.rotation_residual_rad),
            "joint_change_max": float(self.joint_change[ok].max()) if ok.any() else None,
            "settings": self.settings,
        }


def seed_configurations(robot: Robot, target_position, *, rng: np.random.Generator, n_samples: int = N_SEED_SAMPLES,
                        reference=None, n_starts: int = 1) -> np.ndarray:
    """Start configurations for the nominal solution, ``n_starts`` per target, shape (M, n_starts, n).

    With ``reference`` (n,) every target starts there (once); otherwise each starts at the
    ``n_starts`` configurations of a seeded uniform sample within the joint limits whose tool
    points are nearest to it (one batched distance computation).
    """
    p = np.asarray(target_position, dtype=float)
    if reference is not None:
        reference = check_joints(robot, reference, name="reference")[0]
        return np.broadcast_to(reference, (p.shape[0], 1, robot.n_joints)).copy()
    low = np.maximum(robot.joint_limits[:, 0], -np.pi)
    high = np.minimum(robot.joint_limits[:, 1], np.pi)
    samples = rng.uniform(low, high, size=(n_samples, robot.n_joints))
    tool, _ = tool_frames(robot, samples)
    points = tool[:, :3, 3]
    distance = (np.einsum("mi,mi->m", p, p)[:, None] - 2 * p @ points.T
                + np.einsum("ki,ki->k", points, points)[None, :])
    k = min(int(n_starts), n_samples)
    nearest = np.argpartition(distance, k - 1, axis=1)[:, :k] if k < n_samples else np.argsort(distance, axis=1)
    order = np.take_along_axis(distance, nearest, axis=1).argsort(axis=1)
    return samples[np.take_along_axis(nearest, order, axis=1)]


def _nominal_candidates(controller: Robot, p, seeds, *, max_iterations) -> tuple[np.ndarray, np.ndarray]:
    """Nominal solutions of position targets from several starts, (M, K, n), and their preference (M, K).

    The preference is the regularity σ_min/σ_max of the full-pose (6-row) tool Jacobian
    (in [0, 1], larger is better): it keeps the choice away from every configuration
    boundary (shoulder, elbow and wrist singularities), which a position target's 3-row
    Jacobian does not see.  Each step is kept within the joint limits.
    """
    m, k, n = seeds.shape
    ik = solve_ik(controller, np.repeat(p, k, axis=0), seeds.reshape(m * k, n), max_iterations=max_iterations,
                  within_limits=True)
    q = _wrap_into_limits(controller, ik.q)
    _, jac = tool_frames(controller, q)
    regularity = _singular_ratio(jac, np.array([1.0, 1.0, 1.0, LEVER_ARM_MM, LEVER_ARM_MM, LEVER_ARM_MM]))
    return q.reshape(m, k, n), regularity.reshape(m, k)


def _solve(controller: Robot, calibrated: Robot, p, rotation, q_start, *, max_iterations, reach_tolerance_mm):
    """Steps 1 (refined nominal solution) and 2 (calibrated solution) for a batch; a dict of (M, ...) arrays."""
    def missed(ik):  # the rotation residual is 0 for position targets
        return (ik.position_residual > reach_tolerance_mm) | (ik.rotation_residual * LEVER_ARM_MM > reach_tolerance_mm)

    nominal_ik = solve_ik(controller, p, q_start, target_rotation=rotation, max_iterations=max_iterations)
    q_nom = _wrap_into_limits(controller, nominal_ik.q)
    # the calibrated arm, from the nominal solution (minimum-norm steps for position targets)
    ik = solve_ik(calibrated, p, q_nom, target_rotation=rotation, max_iterations=max_iterations)
    return {"q_nominal": q_nom, "q_calibrated": ik.q, "nominal_failed": missed(nominal_ik),
            "out_of_reach": missed(ik) | missed(nominal_ik), "outside_limits": ~calibrated.within_limits(ik.q),
            "configuration_change": configuration_change(controller, q_nom, ik.q),
            "residual_mm": ik.position_residual, "rotation_residual_rad": ik.rotation_residual,
            "singular_ratio": ik.singular_ratio, "iterations": ik.iterations}


def compensate(calibrated, nominal, target_position, *, target_rotation=None, q_nominal=None, reference=None,
               rng: np.random.Generator | None = None, reach_tolerance_mm: float = REACH_TOLERANCE_MM,
               singular_ratio: float = SINGULAR_RATIO, max_iterations: int = 200) -> Compensation:
    """Joints and corrected controller targets for Cartesian targets (module notes).

    Parameters
    ----------
    calibrated, nominal : Robot or str
        The calibrated arm (its base frame defines the world frame) and the controller's
        nominal model (same joints; it is placed in the calibrated base frame).
    target_position : array_like, shape (M, 3)
        Tool-point targets in the world frame [mm].
    target_rotation : array_like, shape (M, 3, 3), optional
        Tool orientations in the world frame; position targets if omitted.
    q_nominal : array_like, shape (M, n), optional
        The controller's own solutions (e.g. from the robot program); refined on the
        nominal model.  Found from seeds otherwise.
    reference : array_like, shape (n,), optional
        Start configuration of every nominal solution when ``q_nominal`` is not given
        (e.g. the program's home pose: all solutions then on its branch).
    rng : numpy.random.Generator, optional
        For the seed sample (default ``default_rng(0)``: fixed, reproducible).
    reach_tolerance_mm : float
        Flag ``out_of_reach`` where the calibrated residual is above this [mm].
    singular_ratio : float
        Flag ``near_singular`` where σ_min/σ_max of the task Jacobian is below this.
    max_iterations : int

    Returns
    -------
    Compensation
        Flags: ``nominal_failed`` (the nominal model cannot reach the target),
        ``out_of_reach`` (the calibrated arm cannot), ``outside_limits`` (the calibrated
        solution leaves the joint limits), ``configuration_change`` (the calibrated joints
        lie in another shoulder/elbow/wrist configuration than the program's,
        :func:`arm_configuration` of the nominal arm; a large joint motion alone is
        reported as ``joint_change``, never flagged), ``near_singular`` (reached, but close to a singularity: small target
        errors mean large joint motions).
    """
    calibrated = load_robot(calibrated)
    nominal = load_robot(nominal)
    if calibrated.n_joints != nominal.n_joints or calibrated.joint_types != nominal.joint_types:
        raise CompensationError(f"the calibrated arm {calibrated.name!r} ({''.join(calibrated.joint_types)}) and the "
                                f"nominal arm {nominal.name!r} ({''.join(nominal.joint_types)}) have different joints")
    controller = nominal.replace(base=calibrated.base)
    p = np.asarray(target_position, dtype=float)
    if p.ndim != 2 or p.shape[1] != 3 or p.shape[0] == 0:
        raise CompensationError(f"target positions must have shape (M, 3) with M >= 1, got {p.shape}")
    if not np.all(np.isfinite(p)):
        row = int(np.argwhere(~np.isfinite(p))[0, 0])
        raise CompensationError(f"target {row} has a non-finite position")
    rotation = None if target_rotation is None else np.asarray(target_rotation, dtype=float)
    if rotation is not None and rotation.shape != (p.shape[0], 3, 3):
        raise CompensationError(f"target rotations must have shape ({p.shape[0]}, 3, 3), got {rotation.shape}")
    # 1.-2. The nominal controller's solution and the calibrated one.
    options = {"max_iterations": max_iterations, "reach_tolerance_mm": reach_tolerance_mm}
    if q_nominal is None and reference is None:
        # Position targets from several seeds: every candidate is carried through, and per target the first
        # compensated one (reached by both arms, within limits, same configuration) of largest regularity is kept.
        seeds = seed_configurations(controller, p, rng=rng or np.random.default_rng(0), n_starts=N_STARTS)
        candidates, regularity = _nominal_candidates(controller, p, seeds, max_iterations=max_iterations)
        m, k, n = candidates.shape
        batch = _solve(controller, calibrated, np.repeat(p, k, axis=0),
                       None if rotation is None else np.repeat(rotation, k, axis=0),
                       candidates.reshape(m * k, n), **options)
        refused = (batch["out_of_reach"] | batch["outside_limits"] | batch["configuration_change"]).reshape(m, k)
        score = np.where(refused, 2.0 + np.minimum(batch["residual_mm"].reshape(m, k), 1e9) / 1e9, 1.0 - regularity)
        rows = np.arange(m) * k + np.argmin(score, axis=1)
        solved = {key: value[rows] for key, value in batch.items()}
    else:
        if q_nominal is None:
            q_start = seed_configurations(controller, p, rng=np.random.default_rng(0), reference=reference)[:, 0]
            q_start = solve_ik(controller, p, q_start, max_iterations=max_iterations, within_limits=True).q
        else:
            q_start = check_joints(controller, q_nominal, name="q_nominal")
            if q_start.shape[0] != p.shape[0]:
                raise CompensationError(f"q_nominal has {q_start.shape[0]} rows for {p.shape[0]} targets")
        solved = _solve(controller, calibrated, p, rotation, q_start, **options)
    q_nom, q_cal = solved["q_nominal"], solved["q_calibrated"]
    # 3. What the nominal controller must be sent.
    corrected, _ = tool_frames(controller, q_cal)
    settings = {
        "calibrated": calibrated.name, "nominal": nominal.name,
        "targets": "poses" if rotation is not None else "positions",
        "position_targets": "minimum joint change from the nominal solution (damped least squares); "
                            "the corrected command is the full nominal pose at the calibrated joints",
        "nominal_solution": "given" if q_nominal is not None else (
            "from reference" if reference is not None else
            f"from the {N_STARTS} nearest of {N_SEED_SAMPLES} seeded samples (steps within the joint limits), the most regular "
            "(full-pose Jacobian) of those that compensate without a flag"),
        "configuration": "shoulder, elbow, wrist signs of the nominal arm (kincal.arm.compensation.arm_configuration)"
        if arm_configuration(controller, q_nom[:1]) is not None else "not defined for this arm (not 6R with axes 2 "
        "and 3 parallel): configuration_change is never flagged",
        "reach_tolerance_mm": float(reach_tolerance_mm),
        "singular_ratio": float(singular_ratio), "lever_arm_mm": LEVER_ARM_MM,
    }
    return Compensation(
        target_position=p, target_rotation=rotation, **solved, corrected_world=corrected,
        corrected_base=invert_transform(calibrated.base) @ corrected,
        correction_mm=np.linalg.norm(corrected[:, :3, 3] - p, axis=1), joint_change=np.abs(q_cal - q_nom).max(axis=1),
        near_singular=solved["singular_ratio"] < singular_ratio, settings=settings)
