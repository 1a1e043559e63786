"""A minimal simulated campaign for tests, benchmarks and the chapter notebook.

A stop-gap with no ambition: uniformly random joints within the limits,
Gaussian deviations of manufacturing size and isotropic Gaussian tracker
noise.  The full simulator (workspace coverage, tracker visibility, noise
models) is :mod:`kincal.simulation`.
"""

from __future__ import annotations

import numpy as np

from kincal.dataset import Dataset
from kincal.kinematics import smr_positions
from kincal.robot import load_robot


def random_deviations(robot, rng: np.random.Generator, *, length_std: float = 0.3, angle_std: float = 1e-3) -> np.ndarray:
    """Gaussian DH deviations (4n,): σ = ``length_std`` [mm] and ``angle_std`` [rad]."""
    robot = load_robot(robot)
    std = np.where(np.array(robot.parameter_units) == "mm", length_std, angle_std)
    return rng.normal(0.0, std)


def random_joints(robot, n: int, rng: np.random.Generator, *, margin: float = 0.1) -> np.ndarray:
    """Uniform joint values (n, n_joints) inside the limits shrunk by ``margin`` of each range."""
    robot = load_robot(robot)
    low, high = robot.joint_limits[:, 0], robot.joint_limits[:, 1]
    span = high - low
    return rng.uniform(low + margin * span, high - margin * span, size=(n, robot.n_joints))


def simulate_campaign(robot, n_poses: int, rng: np.random.Generator, *, deviations=None, noise_std: float = 0.01,
                      length_std: float = 0.3, angle_std: float = 1e-3, source: str = "simulated") -> Dataset:
    """Dataset of ``n_poses`` random poses of the deviated arm, with tracker noise.

    Parameters
    ----------
    robot : Robot or str
    n_poses : int
    rng : numpy.random.Generator
    deviations : array_like (4n,), optional
        True DH deviations [rad, mm]; drawn with :func:`random_deviations` if omitted.
    noise_std : float
        Isotropic Gaussian measurement noise σ [mm].

    Returns
    -------
    Dataset
        ``truth = {"deviations": {name: value}}``, ``true_positions`` noise-free.
    """
    robot = load_robot(robot)
    if deviations is None:
        deviations = random_deviations(robot, rng, length_std=length_std, angle_std=angle_std)
    deviations = np.asarray(deviations, dtype=float)
    q = random_joints(robot, n_poses, rng)
    true = smr_positions(robot, q, deviations)
    measured = true + rng.normal(0.0, noise_std, size=true.shape)
    return Dataset(
        joints=q,
        positions=measured,
        robot=robot.name,
        true_positions=true,
        truth={"deviations": dict(zip(robot.parameter_names, map(float, deviations)))},
        metadata={"noise_std_mm": noise_std, "generator": "kincal.kalman.demo"},
        source=source,
    )
