"""Validation error against the number of poses, for selected and for random poses (chapter 5).

The pose selection and the floors are the pure mathematics of
:mod:`kincal.analysis.observability` and :func:`kincal.analysis.metrics.noise_floor`; this
experiment adds what they cannot: simulated measurements and calibrations
(:func:`kincal.calibration.calibrate`) at each pose count.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from kincal.analysis.metrics import noise_floor
from kincal.analysis.observability import reduction, select_from_blocks
from kincal.calibration import calibrate
from kincal.model.dataset import Dataset
from kincal.formats.robots import load_robot
from kincal.model.error_model import CalibrationModel
from kincal.model.kinematics import smr_positions
from kincal.simulation.truth import true_deviations

__all__ = ["first_at_or_below", "median_table", "pose_count_curve", "random_equivalent"]


def pose_count_curve(robot, candidates_q, validation_q, counts, *, rng: np.random.Generator, n_repeats: int = 3,
                     index: str = "O1", method: str = "exchange", truth="realistic", noise_std: float = 0.01,
                     estimators=("lm",), identify=("dh",)) -> list[dict]:
    """Validation error against the number of poses, for selected and for random poses.

    For each count ``N``: ``N`` poses selected from the pool (once per count) and ``n_repeats``
    random draws.  Each set gives the floor :func:`kincal.analysis.metrics.noise_floor` at the
    validation poses (``inf`` when the set cannot identify every direction of the pool), and for
    each estimator the validation RMS Δe (III.24) against the noise-free positions of a
    calibration from simulated measurements (noise redrawn every repeat).

    Parameters
    ----------
    robot : Robot or str
    candidates_q, validation_q : array_like, shape (M, n_joints), (Mv, n_joints)
        Pool of valid configurations and validation configurations [rad, mm].
    counts : sequence of int
        Pose counts ``N``.
    rng : numpy.random.Generator
    n_repeats : int
        Random draws (and noise draws of the selected set) per count.
    index, method
        Of :func:`~kincal.analysis.observability.select_poses`.
    truth : str or array_like
        :func:`kincal.simulation.truth.true_deviations` preset or a vector (p,) [mm, rad].
    noise_std : float
        Measurement noise σ per axis [mm].
    estimators : sequence of str
        Methods of :func:`kincal.calibration.calibrate` (empty: floors only).
    identify : sequence of str

    Returns
    -------
    list of dict
        Per (design, N, repeat, estimator): ``design`` ("selected"/"random"), ``n_poses``,
        ``repeat``, ``floor_mm``, ``estimator`` (``"floor"`` for the floor row), ``rms_vs_truth_mm``.
    """
    robot = load_robot(robot)
    q = np.atleast_2d(np.asarray(candidates_q, dtype=float))
    qv = np.atleast_2d(np.asarray(validation_q, dtype=float))
    x_true = true_deviations(robot, truth, rng)
    model = CalibrationModel(robot, q, identify=identify)
    J = model.jacobian()
    Jv = CalibrationModel(robot, qv, identify=identify).jacobian()
    red = reduction(J, model.names)
    blocks = red.apply(J)
    R = noise_std**2 * np.eye(3)
    true_pool = smr_positions(robot, q, x_true)
    true_validation = smr_positions(robot, qv, x_true)
    rows = []
    for n in counts:
        n = int(n)
        chosen = select_from_blocks(blocks, n, index=index, method=method, rng=rng, reduction_=red).indices
        designs = [("selected", r, chosen) for r in range(n_repeats)]
        designs += [("random", r, rng.choice(len(q), n, replace=False)) for r in range(n_repeats)]
        for design, repeat, idx in designs:
            A = blocks[idx].reshape(-1, red.rank)
            s = np.linalg.svd(A, compute_uv=False)
            full = s.size == red.rank and s[-1] > red.rtol * s[0]
            floor = noise_floor(J[idx], Jv, R)["rms_vs_truth"] if full else float("inf")
            base = {"design": design, "n_poses": n, "repeat": repeat, "floor_mm": floor}
            rows.append({**base, "estimator": "floor", "rms_vs_truth_mm": floor})
            if not estimators:
                continue
            measured = true_pool[idx] + rng.normal(scale=noise_std, size=(n, 3))
            data = Dataset(joints=q[idx], positions=measured, true_positions=true_pool[idx], robot=robot.name)
            for estimator in estimators:
                result = calibrate(robot, data, estimator, identify=identify, rng=rng,
                                   measurement_std=noise_std)  # the study's noise level, the one option every method takes
                predicted = CalibrationModel(robot, qv, identify=identify).positions(result.estimate)
                rms = float(np.sqrt(np.mean(np.sum((predicted - true_validation) ** 2, axis=-1))))
                rows.append({**base, "estimator": estimator, "rms_vs_truth_mm": rms})
    return rows


def median_table(rows):
    """Median validation RMS [µm] over repeats of :func:`pose_count_curve` rows (``inf`` floors left
    out): index ``n_poses``, columns (``design``, ``estimator``), estimator ``"floor"`` the floor."""
    curve = pd.DataFrame(rows)
    return (1000 * curve.replace([np.inf], np.nan).groupby(["n_poses", "design", "estimator"])["rms_vs_truth_mm"]
            .median()).unstack(["design", "estimator"])


def random_equivalent(floors, n: int):
    """The fewest random poses whose floor is at most that of ``n`` selected poses, or ``"> N"``.

    ``floors``: floors per pose count (index), columns ``"selected"`` and ``"random"``
    (``median_table(rows).xs("floor", axis=1, level="estimator")``).
    """
    target = floors.loc[n, "selected"]
    better = floors.index[floors["random"] <= target]
    return int(better.min()) if len(better) else f"> {floors.index.max()}"


def first_at_or_below(floors, design: str, level: float):
    """The fewest poses of ``design`` whose floor (:func:`random_equivalent`'s ``floors``) is at most
    ``level``, or ``"more than N"``."""
    ok = floors.index[floors[design] <= level]
    return int(ok.min()) if len(ok) else f"more than {floors.index.max()}"
