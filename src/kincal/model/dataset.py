"""The measurement dataset shared by simulations, filters, tests and users.

A :class:`Dataset` is a laser-tracker campaign: M joint configurations and the SMR position
measured at each, in the tracker (world) frame; simulated campaigns also carry the noise-free
positions and the true deviations.  Units: joint values in rad (revolute) or mm (prismatic),
positions in mm.  Files are read and written by :mod:`kincal.formats.dataset`.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np

from kincal.errors import InputError

#: The optional per-pose arrays and their shape after the pose count M.
POSE_EXTRAS = {"position_std": (3,), "orientations": (3,), "orientation_std": (3,), "temperature": ()}


class DatasetError(InputError):
    """A dataset is inconsistent or a measurement file is malformed."""


@dataclass(frozen=True, eq=False)
class Dataset:
    """Joint configurations and measured SMR positions.

    Parameters
    ----------
    joints : array_like, shape (M, n)
        Joint values [rad for revolute, mm for prismatic joints].
    positions : array_like, shape (M, 3)
        Measured SMR positions in the tracker (world) frame [mm].
    robot : str
        Name of the robot the campaign was measured on (or simulated for).
    true_positions : array_like, shape (M, 3), optional
        Noise-free SMR positions of the true arm [mm] (simulations only).
    truth : dict, optional
        True values for simulations, e.g. ``{"deviations": {name: value}}``.
    metadata : dict, optional
        Units, tracker, noise model, seed, ... (JSON-serialisable).
    source : str, optional
        Where the data came from (file path), used in error messages.
    joint_types : str or sequence of {"R", "P"}, optional
        Type of each joint (decides the unit of its file column); all revolute when omitted.
    position_std : array_like, shape (M, 3), optional
        Per-point standard deviations of the measured positions [mm].
    orientations : array_like, shape (M, 3), optional
        Measured tool (probe) orientation in the tracker frame, roll, pitch, yaw with
        ``R = Rz(yaw) Ry(pitch) Rx(roll)`` [rad] (full-pose data).
    orientation_std : array_like, shape (M, 3), optional
        Per-point standard deviations of the orientation, small rotations about the tracker
        axes [rad]; only with ``orientations``.
    temperature : array_like, shape (M,), optional
        Temperature at each measurement [°C].
    """

    joints: np.ndarray
    positions: np.ndarray
    robot: str = ""
    true_positions: np.ndarray | None = None
    truth: dict | None = None
    metadata: dict = field(default_factory=dict)
    source: str = ""
    joint_types: tuple[str, ...] | None = None
    position_std: np.ndarray | None = None
    orientations: np.ndarray | None = None
    orientation_std: np.ndarray | None = None
    temperature: np.ndarray | None = None

    def __post_init__(self) -> None:
        where = f"dataset {self.source!r}: " if self.source else "dataset: "
        joints = np.array(self.joints, dtype=float)
        positions = np.array(self.positions, dtype=float)
        if joints.ndim != 2:
            raise DatasetError(f"{where}joints must have shape (M, n), got {joints.shape}")
        if positions.shape != (joints.shape[0], 3):
            raise DatasetError(f"{where}positions must have shape ({joints.shape[0]}, 3) to match the joints, "
                               f"got {positions.shape}")
        object.__setattr__(self, "joints", joints)
        object.__setattr__(self, "positions", positions)
        if self.true_positions is not None:
            true_positions = np.array(self.true_positions, dtype=float)
            if true_positions.shape != positions.shape:
                raise DatasetError(f"{where}true_positions must have shape {positions.shape}, "
                                   f"got {true_positions.shape}")
            object.__setattr__(self, "true_positions", true_positions)
        object.__setattr__(self, "metadata", dict(self.metadata))
        types = ("R",) * joints.shape[1] if self.joint_types is None else tuple(self.joint_types)
        if len(types) != joints.shape[1] or any(t not in ("R", "P") for t in types):
            raise DatasetError(f"{where}joint_types must be {joints.shape[1]} entries of 'R' or 'P', "
                               f"got {self.joint_types!r}")
        object.__setattr__(self, "joint_types", types)
        for attr, tail in POSE_EXTRAS.items():
            value = getattr(self, attr)
            if value is None:
                continue
            array = np.array(value, dtype=float)
            shape = (joints.shape[0], *tail)
            if array.shape != shape:
                raise DatasetError(f"{where}{attr} must have shape {shape}, got {array.shape}")
            if not np.all(np.isfinite(array)):
                raise DatasetError(f"{where}{attr} has non-finite values")
            if attr.endswith("_std") and np.any(array <= 0):
                raise DatasetError(f"{where}{attr} must be positive (row {int(np.argmax((array <= 0).any(-1))) + 1})")
            object.__setattr__(self, attr, array)
        if self.orientation_std is not None and self.orientations is None:
            raise DatasetError(f"{where}orientation_std given without orientations")

    def __len__(self) -> int:
        return self.joints.shape[0]

    @property
    def n_poses(self) -> int:
        """Number of measured configurations M."""
        return self.joints.shape[0]

    @property
    def n_joints(self) -> int:
        """Number of joints n."""
        return self.joints.shape[1]

    def subset(self, indices) -> "Dataset":
        """Return the dataset restricted to ``indices`` (array of ints or a boolean mask)."""
        indices = np.asarray(indices)
        per_pose = {attr: getattr(self, attr) for attr in ("joints", "positions", "true_positions", *POSE_EXTRAS)}
        return dataclasses.replace(self, **{k: None if v is None else v[indices] for k, v in per_pose.items()})

    def replace(self, **changes) -> "Dataset":
        """Return a copy with some fields replaced."""
        return dataclasses.replace(self, **changes)
