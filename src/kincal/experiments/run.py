"""Running the memoir's experiments: simulate the campaign, call every method, measure Δe (:mod:`kincal.experiments`)."""

from __future__ import annotations

import numpy as np

from kincal.analysis import identifiability
from kincal.analysis.metrics import delta_e
from kincal.calibration import CalibrationResult, calibrate
from kincal.experiments.floors import campaign_noise_floor, linearisation_error
from kincal.experiments.methods import method_options, method_rng
from kincal.experiments.parameters import DEFAULTS, MEMOIR_EKF, MEMOIR_EKF_PF, check_parameters
from kincal.experiments.result import ExperimentResult
from kincal.formats.robots import rs10n
from kincal.model.error_model import CalibrationModel
from kincal.simulation import parse_noise, simulate_campaign
from kincal.simulation.configurations import default_workcell

__all__ = ["run_experiment"]


def run_experiment(**parameters) -> ExperimentResult:
    """Run the memoir's experiments (Schéma 2 and 3) and the comparison methods.

    Parameters
    ----------
    **parameters
        Those of :data:`~kincal.experiments.parameters.DEFAULTS` (missing ones take their default);
        ``ekf_p0``, ``ekf_q``, ``ekf_r`` are the memoir's P0 = p0 I, Q = q I, R = r I3.

    Returns
    -------
    ExperimentResult

    Raises
    ------
    ValueError
        From :func:`~kincal.experiments.parameters.check_parameters`, before any computation.
    """
    unknown = sorted(set(parameters) - set(DEFAULTS))
    if unknown:
        raise TypeError(f"run_experiment: unknown parameter(s) {', '.join(unknown)}; known: {', '.join(DEFAULTS)}")
    config = check_parameters(**{**DEFAULTS, **parameters})
    robot = rs10n().replace(smr=np.asarray(config["smr_offset_mm"], dtype=float))
    noise_model = parse_noise(config["noise"])
    identification, validation = simulate_campaign(
        robot, truth=config["truth"], n_identification=config["n_identification"],
        n_validation=config["n_validation"], noise=noise_model, rng=config["seed"])
    truth = robot.deviations_from_dict(identification.truth["deviations"])
    tracker = default_workcell(robot).tracker_position

    results: dict[str, CalibrationResult] = {}
    for label in (MEMOIR_EKF, MEMOIR_EKF_PF, *config["methods"]):
        results[label] = calibrate(robot, identification, label, rng=method_rng(config["seed"], label),
                                   **method_options(label, config))

    errors, errors_truth = {}, {}
    for group, data in (("identification", identification), ("validation", validation)):
        model = CalibrationModel(robot, data.joints)
        predicted = {"before": model.nominal_positions}
        predicted.update({label: model.positions(res.estimate) for label, res in results.items()})
        errors[group] = {k: delta_e(p, data.positions) for k, p in predicted.items()}
        errors_truth[group] = {k: delta_e(p, data.true_positions) for k, p in predicted.items()}

    at_poses = CalibrationModel(robot, identification.joints)
    return ExperimentResult(
        config=config, robot=robot, identification=identification, validation=validation, truth=truth,
        results=results, delta_e=errors, delta_e_truth=errors_truth,
        floor=campaign_noise_floor(robot, identification, validation, truth, noise_model, tracker),
        identifiability={"nominal": identifiability.analyse(at_poses.jacobian(), robot.parameter_names),
                         "truth": identifiability.analyse(at_poses.jacobian(truth), robot.parameter_names)},
        linearisation=linearisation_error(robot, identification.joints, truth),
    )
