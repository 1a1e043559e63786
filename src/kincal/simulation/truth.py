"""True DH deviations of a simulated arm.

The simulated ("true") arm is the nominal arm plus true deviations
``X_R = X_N + X`` (III.13).  Presets:

``memoir``
    The published EKF+PF column of the memoir's Table 3
    (``kincal/data/memoir/table3.csv``, read by :mod:`kincal.published`), so that a regenerated Table 3 can be
    compared with the published one column by column.  Table 3 row i holds
    Δα_{i-1}, Δa_{i-1}, Δd_i, Δθ_i (modified DH), i.e. the canonical names
    ``alpha{i-1}, a{i-1}, d{i}, theta{i}``.  Only defined for a 6-joint
    modified-DH arm (the RS10N).  These deviations are large — up to
    0.075 rad (4.3°) and 2.4 mm — a median 12 times the ``realistic``
    standard deviations below (10× for lengths, 15–150× for angles).
``realistic``
    Seeded zero-mean Gaussian deviations of typical manufacturing size
    (:data:`REALISTIC_SIGMA`): σ = 0.2 mm on the lengths a and d, 0.5 mrad
    (0.03°) on the twists α, 1 mrad (0.06°) on the joint zero offsets θ.
    Why these sizes: identified DH deviations of six-axis industrial arms are
    typically tenths of a millimetre and tenths of a milliradian, with joint
    zero offsets the largest angular errors (e.g. Nubiola & Bonev, *Robotics
    and Computer-Integrated Manufacturing* 29(1), 2013, for an ABB IRB 1600;
    Mooring, Roth & Driels, *Fundamentals of Manipulator Calibration*, 1991);
    with these values a 1.6 m-reach arm has uncalibrated position errors of
    about 1–2 mm, the usual absolute accuracy before calibration.
``none``
    All zero: the true arm is the nominal arm (tests, noise-only studies).
"""

from __future__ import annotations

import numpy as np

from kincal.errors import InputError
from kincal.formats.robots import load_robot
from kincal.model.robot import Robot
from kincal.published import table3_deviations

TRUTH_PRESETS = ("memoir", "realistic", "none")

#: Standard deviations of the ``realistic`` preset per DH quantity (rad or mm).
REALISTIC_SIGMA = {"alpha": 0.5e-3, "a": 0.2, "d": 0.2, "theta": 1.0e-3}


def memoir_deviations(robot) -> dict[str, float]:
    """The ``memoir`` preset as ``{canonical name: value}`` (rad, mm)."""
    robot = load_robot(robot)
    if robot.convention != "modified" or robot.n_joints != 6:
        raise InputError(
            f"the 'memoir' truth is the RS10N's Table 3 (6 joints, modified DH); robot {robot.name!r} "
            f"has {robot.n_joints} joints in the {robot.convention} convention "
            "— use 'realistic' (--truth realistic) or 'none'"
        )
    values = table3_deviations("ekf_pf")
    return {name: values[name] for name in robot.parameter_names}


def realistic_deviations(robot, rng: np.random.Generator) -> np.ndarray:
    """Seeded Gaussian deviations of manufacturing size, shape (4 n,), order (III.8)."""
    robot = load_robot(robot)
    if not isinstance(rng, np.random.Generator):
        raise TypeError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
    n = robot.n_joints
    sigma = np.repeat([REALISTIC_SIGMA[k] for k in ("alpha", "a", "d", "theta")], n)
    return rng.normal(size=4 * n) * sigma


def true_deviations(robot, truth="memoir", rng: np.random.Generator | None = None) -> np.ndarray:
    """True deviations ``X`` of the simulated arm, shape (4 n,), order (III.8) [rad, mm].

    Parameters
    ----------
    robot : Robot or str
    truth : {"memoir", "realistic", "none"} or dict or array_like
        A preset name, ``{name: value}`` (missing names are 0) or a full
        vector of shape (4 n,).
    rng : numpy.random.Generator, optional
        Needed by ``"realistic"``.
    """
    robot = load_robot(robot)
    if isinstance(truth, str):
        if truth == "memoir":
            return robot.deviations_from_dict(memoir_deviations(robot))
        if truth == "realistic":
            if rng is None:
                raise ValueError("the 'realistic' truth is random: pass rng (a numpy.random.Generator)")
            return realistic_deviations(robot, rng)
        if truth == "none":
            return np.zeros(robot.n_parameters)
        raise ValueError(f"unknown truth preset {truth!r} (known: {', '.join(TRUTH_PRESETS)})")
    if isinstance(truth, dict):
        return robot.deviations_from_dict(truth)
    x = np.asarray(truth, dtype=float)
    if x.shape != (robot.n_parameters,) or not np.all(np.isfinite(x)):
        raise ValueError(f"truth must be a preset, a dict or {robot.n_parameters} finite numbers, got shape {x.shape}")
    return x.copy()


def describe_truth(robot: Robot, truth, deviations) -> dict:
    """JSON-ready truth record: preset, deviations by name, units."""
    preset = truth if isinstance(truth, str) else "custom"
    return {
        "preset": preset,
        "deviations": robot.deviations_to_dict(deviations),
        "units": dict(zip(robot.parameter_names, robot.parameter_units)),
        "convention": robot.convention,
        "source": {
            "memoir": "memoir Table 3, EKF+PF column (row i = dalpha_{i-1}, da_{i-1}, dd_i, dtheta_i)",
            "realistic": "seeded Gaussian, sigma: alpha 0.5 mrad, a and d 0.2 mm, theta 1 mrad",
            "none": "nominal arm",
        }.get(preset, "given by the caller"),
        "smr_mm": robot.smr.tolist(),
    }
