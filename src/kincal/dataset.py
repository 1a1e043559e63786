"""The measurement dataset shared by simulations, filters, tests and users.

A :class:`Dataset` is a laser-tracker campaign: M joint configurations and the
SMR position measured at each, in the tracker (world) frame.  Simulated
campaigns also carry the noise-free positions and the true deviations.

Units: joint values in rad (revolute) or mm (prismatic), positions in mm.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np


class DatasetError(ValueError):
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
    """

    joints: np.ndarray
    positions: np.ndarray
    robot: str = ""
    true_positions: np.ndarray | None = None
    truth: dict | None = None
    metadata: dict = field(default_factory=dict)
    source: str = ""

    def __post_init__(self) -> None:
        where = f"dataset {self.source!r}: " if self.source else "dataset: "
        joints = np.array(self.joints, dtype=float)
        positions = np.array(self.positions, dtype=float)
        if joints.ndim != 2:
            raise DatasetError(f"{where}joints must have shape (M, n), got {joints.shape}")
        if positions.shape != (joints.shape[0], 3):
            raise DatasetError(
                f"{where}positions must have shape ({joints.shape[0]}, 3) to match the joints, "
                f"got {positions.shape}"
            )
        object.__setattr__(self, "joints", joints)
        object.__setattr__(self, "positions", positions)
        if self.true_positions is not None:
            true_positions = np.array(self.true_positions, dtype=float)
            if true_positions.shape != positions.shape:
                raise DatasetError(
                    f"{where}true_positions must have shape {positions.shape}, got {true_positions.shape}"
                )
            object.__setattr__(self, "true_positions", true_positions)
        object.__setattr__(self, "metadata", dict(self.metadata))

    def __len__(self) -> int:
        return self.joints.shape[0]

    @property
    def n_poses(self) -> int:
        """Number of measured configurations M."""
        return self.joints.shape[0]

    def subset(self, indices) -> "Dataset":
        """Return the dataset restricted to ``indices`` (array of ints or a boolean mask)."""
        indices = np.asarray(indices)
        true_positions = None if self.true_positions is None else self.true_positions[indices]
        return dataclasses.replace(
            self,
            joints=self.joints[indices],
            positions=self.positions[indices],
            true_positions=true_positions,
        )

    def replace(self, **changes) -> "Dataset":
        """Return a copy with some fields replaced."""
        return dataclasses.replace(self, **changes)
