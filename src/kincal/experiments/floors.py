"""What the data allow: the noise floor of a campaign and the error of the linearisation at nominal.

Both are pure functions of a robot, its poses and the true deviations; the
experiments report them beside the methods' errors.
"""

from __future__ import annotations

import numpy as np

from kincal.analysis.metrics import noise_floor
from kincal.model.dataset import Dataset
from kincal.model.error_model import CalibrationModel

__all__ = ["campaign_noise_floor", "linearisation_error", "noise_variances"]


def noise_variances(noise_model, dataset: Dataset, tracker) -> np.ndarray:
    """Per-pose, per-axis variances (M, 3) [mm²] of a :class:`~kincal.simulation.noise.NoiseModel`
    at the dataset's ``true_positions``, the tracker at ``tracker`` (3,) [mm]."""
    return np.broadcast_to(noise_model.std(dataset.true_positions, tracker) ** 2, dataset.true_positions.shape)


def campaign_noise_floor(robot, identification, validation, truth, noise_model, tracker) -> dict:
    """Noise floor of a campaign with the true noise variances (heteroscedastic: whitened Jacobians).

    Returns ``{validation,identification}_rms_vs_{truth,measured}`` [mm] (NaN when the noise
    has no finite variance) and ``note``; ``truth`` (p,) [rad, mm], the rest as in
    :func:`noise_variances`.
    """
    J = CalibrationModel(robot, identification.joints).jacobian(truth)
    Jv = CalibrationModel(robot, validation.joints).jacobian(truth)
    var_i = noise_variances(noise_model, identification, tracker)
    var_v = noise_variances(noise_model, validation, tracker)
    if not (np.all(np.isfinite(var_i)) and np.all(np.isfinite(var_v))):
        keys = (f"{group}_rms_vs_{ref}" for group in ("validation", "identification") for ref in ("truth", "measured"))
        return {**dict.fromkeys(keys, float("nan")), "note": "the noise has no finite variance: no least-squares floor"}
    Jw = J / np.sqrt(var_i)[..., None]  # whitened: R = I
    val = noise_floor(Jw, Jv, np.eye(3), R_validation=np.diag(var_v.mean(axis=0)))
    ident = noise_floor(Jw, J, np.eye(3), R_validation=np.diag(var_i.mean(axis=0)))
    ms_ident = ident["rms_vs_truth"] ** 2
    return {
        "validation_rms_vs_truth": val["rms_vs_truth"],
        "validation_rms_vs_measured": val["rms_vs_measured"],
        "identification_rms_vs_truth": ident["rms_vs_truth"],
        # residual of a least-squares fit: E‖y − ŷ‖²/M = tr(R) − E‖J(x̂ − x)‖²/M
        "identification_rms_vs_measured": float(np.sqrt(max(np.trace(np.diag(var_i.mean(axis=0))) - ms_ident, 0.0))),
        "note": "least-squares (Cramér–Rao for Gaussian noise) floor with the simulated noise's variance",
    }


def linearisation_error(robot, joints, x) -> dict:
    """How far the first-order model (III.7) at nominal is from the exact one, at deviations ``x``.

    ``joints (M, n)`` [rad, mm], ``x (p,)`` or ``(B, p)`` [rad, mm]; returns ``per_pose``
    ‖K(X_N + x) − K(X_N) − J x‖ (M,) or (B, M) [mm] and its ``median`` and ``max``.
    """
    model = CalibrationModel(robot, joints)
    x = np.asarray(x, dtype=float)
    exact = model.errors(x)  # K(X_N + x) − K(X_N), (M, 3) or (B, M, 3)
    J = model.jacobian(np.zeros(model.n_params))  # (M, 3, p) at nominal
    linear = J @ x if x.ndim == 1 else np.einsum("mkp,...p->...mk", J, x)  # (M, 3) or (B, M, 3)
    per_pose = np.linalg.norm(exact - linear, axis=-1)
    return {"median": float(np.median(per_pose)), "max": float(per_pose.max()), "per_pose": per_pose}
