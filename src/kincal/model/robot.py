"""Robot descriptions as data: Denavit–Hartenberg tables, joints, frames (mm, rad).

A :class:`Robot` holds what the kinematic model needs: the DH convention and nominal table, the
joint types and limits, the base frame (world/tracker to robot base), the flange frame (last DH
frame to flange) and the SMR position in the flange frame, the offset ``Ae`` of (III.23).

``"modified"`` (Craig, Table 2 and (III.1)): ``RotX(alpha_{i-1}) TransX(a_{i-1}) RotZ(theta_i) TransZ(d_i)``;
``"standard"`` (I.3)/(I.4): ``RotZ(theta_i) TransZ(d_i) TransX(a_i) RotX(alpha_i)``.
Row ``i`` of the table is ``(alpha, a, d, theta_offset)`` of joint ``i`` (modified: ``alpha_{i-1}``,
``a_{i-1}``).  The deviations form one flat vector in the order (III.8),
``X = [dalpha(n) da(n) dd(n) dtheta(n)]``.
"""

from __future__ import annotations

import dataclasses
import functools
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from kincal.errors import InputError

CONVENTIONS = ("modified", "standard")
JOINT_TYPES = ("R", "P")
#: The four DH quantities in the order of the flat parameter vector (III.8).
DH_QUANTITIES = ("alpha", "a", "d", "theta")


class RobotError(InputError):
    """A robot description is invalid or cannot be found."""


def _as_transform(value, name: str) -> np.ndarray:
    matrix = np.asarray(value, dtype=float)
    if matrix.shape != (4, 4):
        raise RobotError(f"{name} must be a 4x4 homogeneous transform, got shape {matrix.shape}")
    if not np.all(np.isfinite(matrix)):
        raise RobotError(f"{name} contains NaN or infinite values")
    rotation = matrix[:3, :3]
    if not np.allclose(rotation @ rotation.T, np.eye(3), atol=1e-9) or np.linalg.det(rotation) < 0:
        raise RobotError(f"{name} rotation part is not a proper rotation (orthonormal, det +1)")
    if not np.allclose(matrix[3], [0.0, 0.0, 0.0, 1.0]):
        raise RobotError(f"{name} last row must be [0, 0, 0, 1], got {matrix[3].tolist()}")
    return matrix


@dataclass(frozen=True, eq=False)
class Robot:
    """A serial arm described by a Denavit–Hartenberg table.

    Parameters
    ----------
    name : str
        Human-readable name, e.g. ``"Kawasaki RS10N"``.
    convention : {"modified", "standard"}
        DH convention of ``dh``.
    dh : array_like, shape (n_joints, 4)
        Nominal ``(alpha [rad], a [mm], d [mm], theta_offset [rad])`` per joint.
        For a prismatic joint ``d`` is the offset added to the joint value.
    joint_types : str or sequence of {"R", "P"}, length n_joints
        ``"R"`` revolute (joint value adds to theta), ``"P"`` prismatic (joint
        value adds to d), as in (I.2).
    joint_limits : array_like, shape (n_joints, 2)
        ``[lower, upper]`` per joint, rad for revolute, mm for prismatic.
    base : array_like, shape (4, 4), optional
        ``world_T_base``, world (tracker) to robot base; identity by default.
    flange : array_like, shape (4, 4), optional
        ``frame_n_T_flange``, last DH frame to flange; identity by default.
    smr : array_like, shape (3,), optional
        SMR position in the flange frame [mm], ``Ae`` of (III.23); zero by default.
    source : str, optional
        Where the numbers come from (provenance).
    notes : dict, optional
        Free-form provenance notes per field (e.g. ``{"joint_limits": "assumed"}``).
    hayati : tuple of int, optional
        Revolute joints ``i`` (1-based, modified convention) with Hayati's parallel-axis link
        ``RotX(alpha_{i-1}) RotY(beta_{i-1}) TransX(a_{i-1}) RotZ(theta_i) TransZ(d_i)``; ``beta_{i-1}``
        [rad] replaces ``d_i`` in the parameter vector (Hayati & Mirmirani 1985), e.g. joint 3
        of the RS10N, where plain DH makes d2 and d3 indistinguishable.
    beta : array_like, shape (n_joints,), optional
        Hayati angles ``beta_{i-1}`` [rad], non-zero only at ``hayati`` joints.
    compliance : dict of int to float, optional
        Gravity compliance ``{joint: k_j}`` [rad/m] of revolute joints (1-based)
        (:func:`kincal.model.compliance.actual_joints`); empty for a rigid arm.
    """

    name: str
    convention: str
    dh: np.ndarray
    joint_types: tuple[str, ...]
    joint_limits: np.ndarray
    base: np.ndarray = field(default_factory=lambda: np.eye(4))
    flange: np.ndarray = field(default_factory=lambda: np.eye(4))
    smr: np.ndarray = field(default_factory=lambda: np.zeros(3))
    source: str = ""
    notes: dict = field(default_factory=dict)
    hayati: tuple[int, ...] = ()
    beta: np.ndarray | None = None
    compliance: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        set_ = lambda key, value: object.__setattr__(self, key, value)  # noqa: E731
        if self.convention not in CONVENTIONS:
            raise RobotError(f"robot {self.name!r}: unknown DH convention {self.convention!r} "
                             f"(expected one of {', '.join(CONVENTIONS)})")
        dh = np.array(self.dh, dtype=float)
        if dh.ndim != 2 or dh.shape[1] != 4 or dh.shape[0] < 1:
            raise RobotError(f"robot {self.name!r}: DH table must have shape (n_joints, 4), got {dh.shape}")
        if not np.all(np.isfinite(dh)):
            row, col = np.argwhere(~np.isfinite(dh))[0]
            raise RobotError(f"robot {self.name!r}: DH table joint {row + 1} {DH_QUANTITIES[col]} is not finite")
        n = dh.shape[0]
        types = tuple(self.joint_types)
        if len(types) != n or any(t not in JOINT_TYPES for t in types):
            raise RobotError(f"robot {self.name!r}: joint_types must be {n} entries of 'R' or 'P', got {types!r}")
        limits = np.array(self.joint_limits, dtype=float)
        if limits.shape != (n, 2):
            raise RobotError(f"robot {self.name!r}: joint_limits must have shape ({n}, 2), got {limits.shape}")
        if np.any(np.isnan(limits)) or np.any(limits[:, 0] > limits[:, 1]):
            bad = int(np.argmax(np.isnan(limits).any(axis=1) | (limits[:, 0] > limits[:, 1])))
            raise RobotError(f"robot {self.name!r}: joint {bad + 1} limits {limits[bad].tolist()} "
                             "are not an interval [lower, upper]")
        smr = np.array(self.smr, dtype=float)
        if smr.shape != (3,) or not np.all(np.isfinite(smr)):
            raise RobotError(f"robot {self.name!r}: smr must be 3 finite numbers [mm], got {self.smr!r}")
        hayati = tuple(sorted(int(i) for i in self.hayati))
        for i in hayati:
            if self.convention != "modified":
                raise RobotError(f"robot {self.name!r}: Hayati parameters need the modified DH convention "
                                 "(kincal.model.conventions.hayati_description gives the same arm so)")
            if not 2 <= i <= n or types[i - 1] != "R" or hayati.count(i) > 1:
                raise RobotError(f"robot {self.name!r}: hayati joint {i} must be a distinct revolute joint in 2..{n}")
        beta = np.zeros(n) if self.beta is None else np.array(self.beta, dtype=float)
        if not hayati and beta.ndim == 1 and not np.any(beta):
            beta = np.zeros(n)  # no Hayati joints: any all-zero beta (e.g. from a longer arm) is fine
        if beta.shape != (n,) or not np.all(np.isfinite(beta)):
            raise RobotError(f"robot {self.name!r}: beta must be {n} finite angles [rad], got {self.beta!r}")
        plain = [i for i in range(n) if (i + 1) not in hayati]
        if np.any(beta[plain] != 0.0):
            raise RobotError(f"robot {self.name!r}: beta may be non-zero only at hayati joints {list(hayati)}")
        for key, value in dict(hayati=hayati, beta=beta, dh=dh, joint_types=types, joint_limits=limits,
                               base=_as_transform(self.base, f"robot {self.name!r}: base"),
                               flange=_as_transform(self.flange, f"robot {self.name!r}: flange"),
                               smr=smr, notes=dict(self.notes)).items():
            set_(key, value)
        compliance = {}
        for joint, k in dict(self.compliance).items():
            if isinstance(joint, bool) or not isinstance(joint, (int, np.integer)) or not 1 <= joint <= n \
                    or types[joint - 1] != "R":
                raise RobotError(f"robot {self.name!r}: compliance joint {joint!r} must be a revolute joint in 1..{n}")
            if isinstance(k, bool) or not isinstance(k, (int, float, np.number)) or not np.isfinite(float(k)):
                raise RobotError(f"robot {self.name!r}: compliance of joint {joint} must be a finite number "
                                 f"[rad/m], got {k!r}")
            compliance[int(joint)] = float(k)
        set_("compliance", dict(sorted(compliance.items())))
        for array in (self.dh, self.joint_limits, self.base, self.flange, self.smr, self.beta):
            array.setflags(write=False)

    @functools.cached_property
    def tool_point(self) -> np.ndarray:
        """SMR position in the last DH frame, ``flange @ smr``, shape (3,) [mm]."""
        point = self.flange[:3, :3] @ self.smr + self.flange[:3, 3]
        point.setflags(write=False)
        return point

    @property
    def n_joints(self) -> int:
        """Number of joints ``n``."""
        return self.dh.shape[0]

    @property
    def n_parameters(self) -> int:
        """Number of DH parameters, ``4 n``."""
        return 4 * self.n_joints

    @property
    def parameter_names(self) -> tuple[str, ...]:
        """Canonical names of the flat DH parameter vector, order (III.8).

        Modified DH: ``alpha0..alpha{n-1}, a0..a{n-1}, d1..dn, theta1..thetan``;
        standard DH: ``alpha1..alphan, a1..an, d1..dn, theta1..thetan``.
        At a Hayati joint i, ``beta{i-1}`` takes the place of ``d{i}``.
        """
        n = self.n_joints
        shift = 0 if self.convention == "modified" else 1
        names = [f"alpha{i + shift}" for i in range(n)]
        names += [f"a{i + shift}" for i in range(n)]
        names += [f"beta{i}" if i + 1 in self.hayati else f"d{i + 1}" for i in range(n)]
        names += [f"theta{i + 1}" for i in range(n)]
        return tuple(names)

    @property
    def parameter_units(self) -> tuple[str, ...]:
        """Unit of each entry of the parameter vector (``"rad"`` or ``"mm"``)."""
        n = self.n_joints
        third = tuple("rad" if i + 1 in self.hayati else "mm" for i in range(n))
        return ("rad",) * n + ("mm",) * n + third + ("rad",) * n

    @property
    def nominal_parameters(self) -> np.ndarray:
        """Nominal DH values (4 n,), order (III.8); at a Hayati joint the ``d`` slot holds ``beta``."""
        values = self.dh.T.copy()
        for i in self.hayati:
            values[2, i - 1] = self.beta[i - 1]
        return values.reshape(-1)

    @property
    def hayati_mask(self) -> np.ndarray:
        """Boolean (n,): which links use Hayati's beta in place of d."""
        return np.array([i + 1 in self.hayati for i in range(self.n_joints)])

    def parameter_index(self, name: str) -> int:
        """Index of a canonical parameter name in the flat vector (KeyError naming the known ones)."""
        names = self.parameter_names
        try:
            return names.index(name)
        except ValueError:
            raise KeyError(f"robot {self.name!r} has no parameter {name!r}; known: {', '.join(names)}") from None

    def deviations_from_dict(self, values: dict) -> np.ndarray:
        """Build a deviation vector (4 n,) from ``{name: value}``; missing names are 0."""
        x = np.zeros(self.n_parameters)
        for key, value in values.items():
            x[self.parameter_index(key)] = float(value)
        return x

    def deviations_to_dict(self, deviations) -> dict[str, float]:
        """Return ``{name: value}`` for a deviation vector of shape (4 n,)."""
        x = np.asarray(deviations, dtype=float)
        if x.shape != (self.n_parameters,):
            raise ValueError(f"deviations must have shape ({self.n_parameters},), got {x.shape}")
        return {name: float(v) for name, v in zip(self.parameter_names, x)}

    def replace(self, **changes) -> "Robot":
        """Return a copy with some fields replaced (validated again)."""
        return dataclasses.replace(self, **changes)

    def with_deviations(self, deviations, *, name: str | None = None) -> "Robot":
        """The robot whose DH table is nominal plus ``deviations`` (4 n,) [rad, mm] (III.13),
        named ``name`` or ``"<name> (calibrated)"``."""
        x = np.asarray(deviations, dtype=float)
        if x.shape != (self.n_parameters,):
            raise ValueError(f"deviations must have shape ({self.n_parameters},), got {x.shape}")
        steps = x.reshape(4, self.n_joints).T.copy()
        hayati = self.hayati_mask
        beta = self.beta + np.where(hayati, steps[:, 2], 0.0)
        steps[hayati, 2] = 0.0
        return self.replace(dh=self.dh + steps, beta=beta, name=name or f"{self.name} (calibrated)")

    def within_limits(self, q) -> np.ndarray:
        """Boolean mask ``(M,)`` of configurations ``q (M, n)`` inside the joint limits."""
        q = np.asarray(q, dtype=float)
        return np.all((q >= self.joint_limits[:, 0]) & (q <= self.joint_limits[:, 1]), axis=-1)

    def __repr__(self) -> str:
        return (f"Robot(name={self.name!r}, convention={self.convention!r}, "
                f"n_joints={self.n_joints}, joint_types={''.join(self.joint_types)!r})")


def require_robot(robot, name: str = "robot") -> Robot:
    """``robot`` if it is a :class:`Robot`, else a TypeError naming ``name`` (the model layer takes
    robots; names and files are loaded at the edges by :func:`kincal.load_robot`)."""
    if isinstance(robot, Robot):
        return robot
    hint = f"; load it first: kincal.load_robot({str(robot)!r})" if isinstance(robot, (str, Path)) else ""
    raise TypeError(f"{name} must be a kincal Robot, got {type(robot).__name__}{hint}")
