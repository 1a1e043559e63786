"""The calibration measurement model: parameters to predicted SMR positions.

:class:`CalibrationModel` binds a robot to joint configurations and gives the map every
identification method works with (``x`` the deviations from nominal, mm and rad)::

    p(x) = K(X_N + x)                (predicted SMR positions, (III.23))
    h(x) = K(X_N + x) − K(X_N)       (position error model, (III.15))
    J(x) = ∂p/∂x                     (identification Jacobian, (III.7))

Groups (``identify``), always in this order in ``x``: ``"dh"`` the 4 n DH deviations (III.8);
``"smr"`` the SMR offset ``smr_x, smr_y, smr_z`` [mm]; ``"base"`` a world-frame perturbation
``base_x, base_y, base_z`` [mm], ``base_rx, base_ry, base_rz`` [rad] applied as
``world_T_base' = Trans(t) Rz(rz) Ry(ry) Rx(rx) world_T_base``.
"""

from __future__ import annotations

import functools

import numpy as np

from kincal.model.kinematics import (
    check_deviations,
    check_joints,
    identification_jacobian,
    point_in_world,
    positions_and_jacobian,
    propagate_frames,
    smr_positions,
)
from kincal.model.orientation import rpy_to_matrix
from kincal.model.robot import Robot, require_robot

GROUPS = ("dh", "smr", "base")
SMR_NAMES = ("smr_x", "smr_y", "smr_z")
BASE_NAMES = ("base_x", "base_y", "base_z", "base_rx", "base_ry", "base_rz")


class CalibrationModel:
    """Predicted SMR positions of a robot at fixed joint configurations.

    Parameters
    ----------
    robot : Robot
        The nominal arm.
    joints : array_like, shape (M, n)
        Joint configurations [rad, mm].
    identify : sequence of {"dh", "smr", "base"}
        Which parameter groups make up the vector ``x``.
    """

    def __init__(self, robot, joints, *, identify=("dh",)):
        self.robot: Robot = require_robot(robot)
        self.joints = check_joints(self.robot, joints, name="joints")
        identify = tuple(identify)
        unknown = [g for g in identify if g not in GROUPS]
        if unknown or not identify or len(set(identify)) != len(identify):
            raise ValueError(f"identify must be distinct names from {GROUPS}, got {identify!r}")
        self.groups = tuple(g for g in GROUPS if g in identify)
        names: list[str] = []
        units: list[str] = []
        #: Where each group sits in the parameter vector: ``x[..., slices["base"]]``.
        self.slices: dict[str, slice] = {}
        group_names = {"dh": (self.robot.parameter_names, self.robot.parameter_units),
                       "smr": (SMR_NAMES, ("mm",) * 3), "base": (BASE_NAMES, ("mm",) * 3 + ("rad",) * 3)}
        for group in self.groups:
            start = len(names)
            names += group_names[group][0]
            units += group_names[group][1]
            self.slices[group] = slice(start, len(names))
        self.names: tuple[str, ...] = tuple(names)
        self.units: tuple[str, ...] = tuple(units)
        self._nominal_jacobian: np.ndarray | None = None

    @functools.cached_property
    def nominal_positions(self) -> np.ndarray:
        """Predicted SMR positions of the nominal arm ``K(X_N)``, shape (M, 3) [mm] (made on first use:
        the particle filters' one-pose models never need it)."""
        return self.positions(np.zeros(self.n_params))

    @property
    def n_params(self) -> int:
        """Length p of the parameter vector."""
        return len(self.names)

    @property
    def n_poses(self) -> int:
        """Number of configurations M."""
        return self.joints.shape[0]

    def index(self, name: str) -> int:
        """Index of a parameter name in the vector."""
        try:
            return self.names.index(name)
        except ValueError:
            raise KeyError(f"model has no parameter {name!r}; known: {', '.join(self.names)}") from None

    def group(self, x, name: str):
        """The part of ``x (..., p)`` that belongs to a group, or None if absent."""
        part = self.slices.get(name)
        return None if part is None else np.asarray(x)[..., part]

    def _check(self, x) -> np.ndarray:
        x = np.asarray(x, dtype=float)
        if x.ndim == 0 or x.shape[-1] != self.n_params:
            raise ValueError(f"parameter vector must have shape (..., {self.n_params}), got {x.shape}")
        if not np.all(np.isfinite(x)):
            raise ValueError("parameter vector has non-finite values")
        return x

    def split(self, x):
        """``(dh (..., n_dh), smr (..., 3) or None, base (..., 6) or None)`` parts of ``x (..., p)``
        (zero DH deviations when the DH group is not identified)."""
        dh = self.group(x, "dh")
        return (np.zeros(x.shape[:-1] + (self.robot.n_parameters,)) if dh is None else dh,
                self.group(x, "smr"), self.group(x, "base"))

    def positions(self, x) -> np.ndarray:
        """Predicted SMR positions ``K(X_N + x)`` (..., M, 3) [mm] for deviations ``x (..., p)`` [mm, rad]."""
        x = self._check(x)
        dh, smr, base = self.split(x)
        if smr is None:
            p = smr_positions(self.robot, self.joints, dh)
        else:
            frame = propagate_frames(self.robot, self.joints, check_deviations(self.robot, dh))
            flange_r = self.robot.flange[:3, :3]
            point = self.robot.tool_point + smr @ flange_r.T  # (..., 3)
            p = point_in_world(frame, np.moveaxis(point, -1, 0)[..., None])  # per-batch point
        if base is not None:
            rot = rpy_to_matrix(base[..., 3:])  # (..., 3, 3)
            p = np.einsum("...ij,...mj->...mi", rot, p) + base[..., None, :3]
        return p

    def errors(self, x) -> np.ndarray:
        """Position errors ``h(x) = K(X_N + x) − K(X_N)`` (III.15), shape (..., M, 3) [mm]."""
        return self.positions(x) - self.nominal_positions

    def jacobian(self, x=None) -> np.ndarray:
        """Analytic Jacobian ``∂p/∂x`` (M, 3, p) at ``x (p,)``; at nominal by default (computed once
        per model, a fresh copy returned)."""
        if x is None:  # at nominal: computed once per model (its poses do not change), a copy each time
            if self._nominal_jacobian is None:
                self._nominal_jacobian = self._jacobian(np.zeros(self.n_params))
            return self._nominal_jacobian.copy()
        return self._jacobian(self._check(x))

    def _jacobian(self, x: np.ndarray) -> np.ndarray:
        if x.ndim != 1:
            raise ValueError("jacobian takes one parameter vector of shape (p,)")
        dh, smr, base = self.split(x)
        robot = self.robot
        if smr is not None:
            robot = robot.replace(smr=robot.smr + smr)
        blocks = []
        if "dh" in self.groups or "smr" in self.groups:
            jac_dh = identification_jacobian(robot, self.joints, dh)
        if "dh" in self.groups:
            blocks.append(jac_dh)
        if "smr" in self.groups:
            frame = propagate_frames(robot, self.joints, check_deviations(robot, dh))
            rot_n = np.stack([np.moveaxis(v, 0, -1) for v in frame[:3]], axis=-1)  # (M, 3, 3) columns
            blocks.append(rot_n @ robot.flange[:3, :3])
        if base is None:
            return np.concatenate(blocks, axis=-1)
        # Base perturbation acts last: p = R(r) p0 + t.
        rot = rpy_to_matrix(base[3:])
        blocks = [np.einsum("ij,mjk->mik", rot, b) for b in blocks]
        x0 = x.copy()
        x0[self.slices["base"]] = 0.0
        p0 = self.positions(x0)  # (M, 3) before the base perturbation
        rx, ry, rz = base[3:]
        r_x = rpy_to_matrix([rx, 0.0, 0.0])
        r_y = rpy_to_matrix([0.0, ry, 0.0])
        r_z = rpy_to_matrix([0.0, 0.0, rz])
        ex, ey, ez = np.eye(3)
        d_rx = np.cross(ex, p0 @ r_x.T) @ (r_z @ r_y).T
        d_ry = np.cross(ey, p0 @ (r_y @ r_x).T) @ r_z.T
        d_rz = np.cross(ez, p0 @ rot.T)
        d_t = np.broadcast_to(np.eye(3), (self.n_poses, 3, 3))
        blocks.append(np.concatenate([d_t, np.stack([d_rx, d_ry, d_rz], axis=-1)], axis=-1))
        return np.concatenate(blocks, axis=-1)

    def linearise(self, x=None) -> tuple[np.ndarray, np.ndarray]:
        """``(positions(x) (M, 3) [mm], jacobian(x) (M, 3, p))`` at ``x (p,)`` (zero by default), in one
        kinematic pass when only the DH group is identified."""
        x = np.zeros(self.n_params) if x is None else self._check(x)
        if x.ndim != 1:
            raise ValueError("linearise takes one parameter vector of shape (p,)")
        if self.groups == ("dh",):
            return positions_and_jacobian(self.robot, self.joints, x)
        return self.positions(x), self.jacobian(x)

    def robot_at(self, x) -> Robot:
        """The robot with the deviations ``x (p,)`` applied (III.13): a calibrated model."""
        x = self._check(x)
        dh, smr, base = self.split(x)
        robot = self.robot.with_deviations(dh)
        if smr is not None:
            robot = robot.replace(smr=robot.smr + smr)
        if base is not None:
            transform = np.eye(4)
            transform[:3, :3] = rpy_to_matrix(base[3:])
            transform[:3, 3] = base[:3]
            robot = robot.replace(base=transform @ robot.base)
        return robot

    def for_joints(self, joints) -> "CalibrationModel":
        """The same model (robot and groups) at other joint configurations."""
        return CalibrationModel(self.robot, joints, identify=self.groups)
