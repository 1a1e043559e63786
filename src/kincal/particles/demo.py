"""A minimal simulated laser-tracker campaign for the particle-filter chapter and tests.

A stand-in until :mod:`kincal.simulation` is available: random joint
configurations within the limits (no collision or visibility checks), true DH
deviations drawn at the size of the memoir's Table 3 (or given), measured SMR
positions = true positions + Gaussian (or heavy-tailed) noise.
"""

from __future__ import annotations

import numpy as np

from kincal.dataset import Dataset
from kincal.kinematics import smr_positions
from kincal.robot import load_robot

__all__ = ["simulate_campaign"]


def simulate_campaign(
    robot,
    n_poses: int,
    rng: np.random.Generator,
    *,
    deviations=None,
    length_std: float = 1.0,
    angle_std: float = 0.002,
    noise_std: float = 0.01,
    noise: str = "gaussian",
    dof: float = 3.0,
    outlier_fraction: float = 0.05,
    outlier_scale: float = 30.0,
    joint_margin: float = 0.8,
) -> Dataset:
    """Simulate ``n_poses`` measurements of a robot with DH deviations.

    Parameters
    ----------
    robot : Robot or str
    n_poses : int
        Number of configurations M.
    rng : numpy.random.Generator
    deviations : array_like (4n,), optional
        True DH deviations [rad, mm]; default drawn ``N(0, length_std²)`` for
        lengths and ``N(0, angle_std²)`` for angles.
    noise_std : float
        Standard deviation of the tracker noise per axis [mm] (0.01 mm: the
        memoir's R = 1e-4 I3).
    noise : {"gaussian", "student-t", "outliers"}
        Noise distribution: Gaussian, Student t with ``dof`` (scaled to std
        ``noise_std`` when dof > 2), or Gaussian with a fraction of outliers
        ``outlier_scale`` times wider.
    joint_margin : float
        Fraction of each joint range used (centred).

    Returns
    -------
    Dataset
        With ``truth = {"deviations": {name: value}}`` and ``true_positions``.
    """
    robot = load_robot(robot)
    lo, hi = robot.joint_limits[:, 0], robot.joint_limits[:, 1]
    centre, half = 0.5 * (lo + hi), 0.5 * (hi - lo) * joint_margin
    q = centre + half * rng.uniform(-1.0, 1.0, size=(int(n_poses), robot.n_joints))
    if deviations is None:
        units = np.asarray(robot.parameter_units)
        std = np.where(units == "mm", length_std, angle_std)
        deviations = std * rng.standard_normal(robot.n_parameters)
    deviations = np.asarray(deviations, dtype=float)
    true = smr_positions(robot, q, deviations)
    m = true.shape[0]
    if noise == "gaussian":
        e = noise_std * rng.standard_normal((m, 3))
    elif noise == "student-t":
        e = rng.standard_t(dof, size=(m, 3))
        if dof > 2:
            e *= noise_std / np.sqrt(dof / (dof - 2.0))
        else:
            e *= noise_std
    elif noise == "outliers":
        wide = rng.random(m) < outlier_fraction
        e = noise_std * rng.standard_normal((m, 3)) * np.where(wide, outlier_scale, 1.0)[:, None]
    else:
        raise ValueError(f"noise must be 'gaussian', 'student-t' or 'outliers', got {noise!r}")
    return Dataset(
        joints=q,
        positions=true + e,
        robot=robot.name,
        true_positions=true,
        truth={"deviations": robot.deviations_to_dict(deviations)},
        metadata={"noise": noise, "noise_std_mm": noise_std, "simulator": "kincal.particles.demo"},
    )
