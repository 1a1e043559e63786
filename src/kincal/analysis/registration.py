"""Closed-form point-set registration: where is the robot base in the tracker frame?

Given the nominal SMR positions in the robot base frame ``A`` and the measured ones in the
tracker frame ``B``, the rigid transform minimising ``Σ w_k |R a_k + t − b_k|²`` has a closed
form (Arun, Huang & Blostein 1987; Kabsch 1976; Horn 1987), so the solvers start close.
Units: mm.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from kincal.errors import InputError
from kincal.units import DEG


class RegistrationError(InputError):
    """The point sets cannot determine a rigid transform."""


def register_points(source, target, weights=None) -> np.ndarray:
    """Rigid transform ``target_T_source`` that best maps ``source`` onto ``target``.

    Parameters
    ----------
    source : array_like, shape (M, 3)
        Points in the source frame (e.g. nominal SMR positions in the robot base frame) [mm].
    target : array_like, shape (M, 3)
        The same points measured in the target frame (e.g. the tracker frame) [mm].
    weights : array_like, shape (M,), optional
        Non-negative weights (default equal).

    Returns
    -------
    target_T_source : ndarray, shape (4, 4)
        Homogeneous transform with ``target ≈ R source + t``.

    Raises
    ------
    RegistrationError
        Fewer than 3 points, non-finite values, or (nearly) collinear points.
    """
    a = np.asarray(source, dtype=float)
    b = np.asarray(target, dtype=float)
    if a.ndim != 2 or a.shape[1] != 3 or a.shape != b.shape:
        raise RegistrationError(f"source and target must both have shape (M, 3), got {a.shape} and {b.shape}")
    if a.shape[0] < 3:
        raise RegistrationError(f"at least 3 points are needed to register two frames, got {a.shape[0]}")
    if not (np.all(np.isfinite(a)) and np.all(np.isfinite(b))):
        raise RegistrationError("source and target must be finite")
    w = np.ones(a.shape[0]) if weights is None else np.asarray(weights, dtype=float)
    if w.shape != (a.shape[0],) or np.any(w < 0) or not np.any(w > 0):
        raise RegistrationError("weights must be M non-negative numbers, not all zero")
    w = w / w.sum()
    mean_a, mean_b = w @ a, w @ b
    da, db = a - mean_a, b - mean_b
    spread = np.linalg.svd(da * np.sqrt(w)[:, None], compute_uv=False)
    if spread[1] <= 1e-9 * max(spread[0], 1.0):
        raise RegistrationError("the points are (nearly) collinear: the rotation about their line is undetermined")
    # Kabsch: the SVD of the weighted cross-covariance, det R = +1 (a reflection is never returned)
    rotation = Rotation.align_vectors(db, da, weights=w)[0].as_matrix()
    transform = np.eye(4)
    transform[:3, :3] = rotation
    transform[:3, 3] = mean_b - rotation @ mean_a
    return transform


def apply_transform(transform, points) -> np.ndarray:
    """Apply a homogeneous transform (4, 4) to points (..., 3) [mm]."""
    transform = np.asarray(transform, dtype=float)
    return np.asarray(points, dtype=float) @ transform[:3, :3].T + transform[:3, 3]


def rigid_offset(predicted, measured) -> dict:
    """How far the best rigid fit of ``predicted`` onto ``measured`` (M, 3) [mm] is from the identity
    (a model in the right frame barely moves; another tracker placement does).

    Returns ``measured_T_predicted`` (4, 4), ``shift_mm`` (of the centroid), ``rotation_deg``,
    ``rms_mm`` and ``rms_after_fit_mm`` (Δe before and after the fit) and ``ratio``.
    """
    a = np.asarray(predicted, dtype=float)
    b = np.asarray(measured, dtype=float)
    transform = register_points(a, b)
    centroid = a.mean(axis=0)
    before = float(np.sqrt(np.mean(np.sum((a - b) ** 2, axis=1))))
    after = float(np.sqrt(np.mean(np.sum((apply_transform(transform, a) - b) ** 2, axis=1))))
    return {"measured_T_predicted": transform,
            "shift_mm": float(np.linalg.norm(apply_transform(transform, centroid) - centroid)),
            "rotation_deg": float(Rotation.from_matrix(transform[:3, :3]).magnitude() / DEG),
            "rms_mm": before, "rms_after_fit_mm": after,
            "ratio": after / before if before > 0 else 1.0}
