"""A simulated laser-tracker campaign, end to end (III.3, III.7).

:func:`simulate_campaign`: random valid configurations split into identification and validation
groups, a true arm (nominal plus true deviations, (III.13)), its SMR positions (III.23) and the
tracker's noisy measurements of them.  One ``SeedSequence`` is split into :data:`STREAMS`, so
with the same seed a new noise model leaves the configurations and the truth unchanged, and a
new ``n_validation`` the identification group.
"""

from __future__ import annotations

import numpy as np

from kincal.model.dataset import Dataset
from kincal.formats.robots import load_robot
from kincal.model.compliance import actual_joints
from kincal.model.kinematics import smr_positions
from kincal.simulation.configurations import (
    Workcell,
    coverage_region,
    default_workcell,
    random_configurations,
)
from kincal.simulation.noise import parse_noise
from kincal.simulation.truth import describe_truth, true_deviations

#: Names of the child random streams, in spawn order.
STREAMS = ("truth", "identification_configurations", "validation_configurations",
           "identification_noise", "validation_noise")


def spawn_streams(rng, names=STREAMS) -> tuple[dict, int | None]:
    """One independent child generator per name, and the seed (None when given a Generator).

    ``rng`` is an int seed (children of ``SeedSequence(seed)``) or a numpy Generator
    (``rng.spawn``); the children come in the order of ``names``.
    """
    if isinstance(rng, (int, np.integer)) and not isinstance(rng, bool):
        seed = int(rng)
        children = np.random.SeedSequence(seed).spawn(len(names))
        return {name: np.random.default_rng(child) for name, child in zip(names, children)}, seed
    if isinstance(rng, np.random.Generator):
        return dict(zip(names, rng.spawn(len(names)))), None
    raise TypeError(f"rng must be a numpy.random.Generator or an int seed, got {type(rng).__name__}")


def simulate_campaign(robot, *, truth="memoir", n_identification: int = 100, n_validation: int = 100,
                      noise="gaussian:0.01", coverage="large", validation_coverage=None,
                      tracker_position=None, workcell: Workcell | None = None, rng) -> tuple[Dataset, Dataset]:
    """Simulate a laser-tracker calibration campaign on ``robot``.

    Parameters
    ----------
    robot : Robot or str
        The nominal arm (a built-in name such as ``"rs10n"`` or a robot file).
    truth : {"memoir", "realistic", "none"}, dict or array_like
        True deviations of the simulated arm (:func:`~kincal.simulation.truth.true_deviations`).
    n_identification, n_validation : int
        Number of configurations in each group (the memoir measures 100).
    noise : str or NoiseModel
        Measurement noise spec (:func:`~kincal.simulation.noise.parse_noise`);
        default ``"gaussian:0.01"``, the memoir's R = 1e-4·I3 mm².
    coverage : {"large", "small", "full"} or Coverage
        Workspace region of the SMR (Figures 19–20).
    validation_coverage : same, optional
        Region of the validation group; defaults to ``coverage``.
    tracker_position : array_like, shape (3,), optional
        Tracker position in the world frame [mm] (default: the workcell's).
    workcell : Workcell, optional
        The environment (default :func:`~kincal.simulation.configurations.default_workcell`).
    rng : numpy.random.Generator or int
        Randomness; an int is a seed and is recorded in the metadata.

    Returns
    -------
    identification, validation : Dataset
        Joints [rad], measured and true SMR positions [mm], ``truth`` and ``metadata``.
    """
    robot = load_robot(robot)
    streams, seed = spawn_streams(rng)
    for name, value in (("n_identification", n_identification), ("n_validation", n_validation)):
        if int(value) != value or value < 0:
            raise ValueError(f"{name} must be a non-negative integer, got {value!r}")
    noise_model = parse_noise(noise)
    if workcell is None:
        workcell = default_workcell(robot, tracker_position=tracker_position)
    elif tracker_position is not None:
        workcell = workcell.replace(tracker_position=tracker_position)
    cov_id = coverage_region(robot, coverage)
    cov_val = coverage_region(robot, coverage if validation_coverage is None else validation_coverage)
    deviations = true_deviations(robot, truth, streams["truth"])
    truth_record = describe_truth(robot, truth, deviations)
    groups = []
    for group, n, cov in (("identification", int(n_identification), cov_id),
                          ("validation", int(n_validation), cov_val)):
        q = random_configurations(robot, n, streams[f"{group}_configurations"], workcell=workcell, coverage=cov)
        true_positions = smr_positions(robot, actual_joints(robot, q), deviations)  # the compliance, if any
        measured = noise_model.sample(streams[f"{group}_noise"], true_positions, workcell.tracker_position)
        metadata = {
            "kind": "simulated",
            "group": group,
            "robot": robot.name,
            "seed": seed,
            "rng": "numpy PCG64, SeedSequence(seed).spawn(5): " + ", ".join(STREAMS),
            "n_identification": int(n_identification),
            "n_validation": int(n_validation),
            "noise": noise_model.describe(),
            "tracker_position_mm": workcell.tracker_position.tolist(),
            "workcell": workcell.describe(),
            "coverage": cov.describe(),
            "configurations": "uniform in the joint limits on the nominal arm, rejected if colliding "
                              "(floor, self, keep-out, beam) or not facing the tracker (III.3)",
        }
        groups.append(Dataset(
            joints=q, positions=measured, robot=robot.name, true_positions=true_positions,
            truth=truth_record, metadata=metadata, joint_types=robot.joint_types,
        ))
    return groups[0], groups[1]
