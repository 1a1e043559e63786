"""Validation error against the number of poses, for selected and for random poses (chapter 5).

The pose selection and the floors are the pure mathematics of
:mod:`kincal.analysis.observability` and :func:`kincal.analysis.metrics.noise_floor`; this
experiment adds what they cannot: simulated measurements and calibrations
(:func:`kincal.calibration.calibrate`) at each pose count.
"""

from __future__ import annotations

import numpy as np

from kincal.calibration import calibrate
from kincal.model.dataset import Dataset
from kincal.model.kinematics import smr_positions
from kincal.analysis.metrics import noise_floor
from kincal.model.error_model import CalibrationModel
from kincal.analysis.observability import reduction, select_from_blocks
from kincal.formats.robots import load_robot

__all__ = ["first_at_or_below", "median_table", "pose_count_curve", "random_equivalent"]


def pose_count_curve(robot, candidates_q, validation_q, counts, *, rng: np.random.Generator, n_repeats: int = 3,
                     index: str = "O1", method: str = "exchange", truth="realistic", noise_std: float = 0.01,
                     estimators=("lm",), identify=("dh",)) -> list[dict]:
    """Validation error against the number of poses, for selected and for random poses.

    For each count ``N``: ``N`` poses selected from the pool (:func:`~kincal.analysis.observability.select_poses`,
    once per count) and ``n_repeats`` independent random draws of ``N`` pool
    poses.  Each pose set gives

    * the linear-Gaussian floor :func:`kincal.analysis.metrics.noise_floor`
      (``rms_vs_truth`` at the validation poses, σ = ``noise_std``; ``inf``
      when the set cannot identify every identifiable direction of the pool,
      e.g. ``3N < 23`` for the RS10N);
    * for each estimator, a calibration from simulated measurements
      (true arm = nominal + ``truth``, Gaussian noise σ per axis, redrawn for
      every repeat) and its validation RMS Δe (III.24) against the noise-free
      validation positions.

    Parameters
    ----------
    robot : Robot or str
    candidates_q : array_like, shape (M, n_joints)
        Pool of valid configurations [rad, mm].
    validation_q : array_like, shape (Mv, n_joints)
        Validation configurations.
    counts : sequence of int
        Pose counts ``N``.
    rng : numpy.random.Generator
        Truth (if a preset), random draws, noise, selection ties.
    n_repeats : int
        Random draws per count; noise draws per count for the selected set.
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
        One row per (design, N, repeat, estimator): ``design`` ("selected" /
        "random"), ``n_poses``, ``repeat``, ``floor_mm``, ``estimator``
        (``"floor"`` for the floor-only row), ``rms_vs_truth_mm``.
    """
    from kincal.simulation.truth import true_deviations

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
    validation = Dataset(joints=qv, positions=smr_positions(robot, qv, x_true),
                         true_positions=smr_positions(robot, qv, x_true), robot=robot.name)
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
                rms = float(np.sqrt(np.mean(np.sum((predicted - validation.true_positions) ** 2, axis=-1))))
                rows.append({**base, "estimator": estimator, "rms_vs_truth_mm": rms})
    return rows


def median_table(rows):
    """Median validation RMS [µm] over repeats: rows ``n_poses``, columns (``design``, ``estimator``).

    Parameters
    ----------
    rows : list of dict or pandas.DataFrame
        From :func:`pose_count_curve`; ``inf`` floors (sets that cannot identify
        every direction) are left out of the medians.

    Returns
    -------
    pandas.DataFrame
        ``1000 × median(rms_vs_truth_mm)`` per (``n_poses``, ``design``, ``estimator``),
        the estimator ``"floor"`` holding the noise floor.
    """
    import pandas as pd

    curve = pd.DataFrame(rows)
    return (1000 * curve.replace([np.inf], np.nan).groupby(["n_poses", "design", "estimator"])["rms_vs_truth_mm"]
            .median()).unstack(["design", "estimator"])


def random_equivalent(floors, n: int):
    """The fewest random poses whose floor is at most the floor of ``n`` selected poses.

    Parameters
    ----------
    floors : pandas.DataFrame
        Floors per pose count (index) with columns ``"selected"`` and ``"random"``
        (``median_table(rows).xs("floor", axis=1, level="estimator")``), any one unit.
    n : int
        A pose count of ``floors``' index.

    Returns
    -------
    int or str
        The pose count, or ``"> N"`` (N the largest count) when no random count reaches it.
    """
    target = floors.loc[n, "selected"]
    better = floors.index[floors["random"] <= target]
    return int(better.min()) if len(better) else f"> {floors.index.max()}"


def first_at_or_below(floors, design: str, level: float):
    """The fewest poses of ``design`` (a column of ``floors``) whose floor is at most ``level``.

    Parameters
    ----------
    floors : pandas.DataFrame
        As in :func:`random_equivalent`.
    design : {"selected", "random"}
    level : float
        In the unit of ``floors``.

    Returns
    -------
    int or str
        The pose count, or ``"more than N"`` (N the largest count) when none reaches it.
    """
    ok = floors.index[floors[design] <= level]
    return int(ok.min()) if len(ok) else f"more than {floors.index.max()}"
