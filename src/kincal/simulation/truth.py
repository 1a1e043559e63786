"""True DH deviations of a simulated arm, ``X_R = X_N + X`` (III.13).

``memoir``
    The EKF+PF column of the memoir's Table 3 (:mod:`kincal.published`; row i is Δα_{i-1},
    Δa_{i-1}, Δd_i, Δθ_i), so a regenerated Table 3 compares column by column; a 6-joint
    modified-DH arm only.  Large: up to 0.075 rad and 2.4 mm, a median 12 times ``realistic``.
``realistic``
    Seeded zero-mean Gaussian deviations of manufacturing size (:data:`REALISTIC_SIGMA`):
    0.2 mm on a and d, 0.5 mrad on α, 1 mrad on θ (identified deviations of six-axis arms are
    tenths of a millimetre and of a milliradian, joint offsets the largest: Nubiola & Bonev,
    RCIM 29(1), 2013; Mooring, Roth & Driels, 1991), 1–2 mm of error on a 1.6 m arm.
``none``
    All zero: the true arm is the nominal arm.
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
    """True deviations ``X`` (4 n,) [rad, mm], order (III.8), from a preset name, ``{name: value}``
    (missing names 0) or a full vector; ``rng`` is needed by ``"realistic"``."""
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
