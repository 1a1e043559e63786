"""Rotations for full-pose (position and orientation) measurements, batched ``(..., 3, 3)``.

Roll/pitch/yaw ``R = Rz(yaw) Ry(pitch) Rx(roll)`` (the robot files' ``rpy``), the exponential
and logarithm maps (rotation vectors ``(..., 3)`` [rad]), the left-Jacobian inverse, the nearest
rotation, orientation errors and the fit of a constant tool rotation.  An orientation residual
is ``e = log(R_pred R_measᵀ)`` in the world frame; a perturbation ``R_pred → exp([ω]) R_pred``
changes it by ``J_l(e)⁻¹ ω`` to first order (:func:`left_jacobian_inverse`).
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "angle_between",
    "fit_constant_rotation",
    "left_jacobian_inverse",
    "matrix_to_rpy",
    "nearest_rotation",
    "rotation_exp",
    "rotation_log",
    "rpy_to_matrix",
    "skew",
]


def _rotation():
    """scipy's ``Rotation``, imported on first use: ``scipy.spatial`` costs 0.25 s to import, and a
    command that reads a robot file without a base or tool rotation (``kincal fk``) needs none."""
    from scipy.spatial.transform import Rotation

    return Rotation


def rpy_to_matrix(rpy) -> np.ndarray:
    """Rotations ``Rz(yaw) Ry(pitch) Rx(roll)`` ``(..., 3, 3)`` from ``(roll, pitch, yaw)`` ``(..., 3)`` [rad]."""
    r = np.asarray(rpy, dtype=float)
    if r.shape[-1:] != (3,):
        raise ValueError(f"rpy must have shape (..., 3), got {r.shape}")
    return _rotation().from_euler("xyz", r.reshape(-1, 3)).as_matrix().reshape(r.shape[:-1] + (3, 3))


def matrix_to_rpy(rotation) -> np.ndarray:
    """``(roll, pitch, yaw)`` [rad] of rotations ``Rz(yaw) Ry(pitch) Rx(roll)``, round-trip safe.

    Yaw first from the first column, then pitch and roll from ``Rz(-yaw) R`` (Eigen's
    ``eulerAngles``), so the rotation is reproduced to rounding even at gimbal lock, where
    ``Rotation.as_euler`` is off by ~2e-7.  Pitch in ``[-π/2, π/2]``, roll and yaw in ``[-π, π]``.

    Parameters
    ----------
    rotation : array_like, shape (..., 3, 3) or (..., 4, 4)
        Rotations, or transforms whose rotation part is used.

    Returns
    -------
    ndarray, shape (..., 3)
    """
    r = np.asarray(rotation, dtype=float)
    if r.ndim < 2 or r.shape[-2:] not in ((3, 3), (4, 4)):
        raise ValueError(f"rotation must have shape (..., 3, 3) or (..., 4, 4), got {r.shape}")
    r = r[..., :3, :3]
    yaw = np.arctan2(r[..., 1, 0], r[..., 0, 0])
    cy, sy = np.cos(yaw), np.sin(yaw)
    # rest = Rz(-yaw) R = Ry(pitch) Rx(roll): its entries (0, 0), (1, 1), (1, 2).
    pitch = np.arctan2(-r[..., 2, 0], cy * r[..., 0, 0] + sy * r[..., 1, 0])
    roll = np.arctan2(-(cy * r[..., 1, 2] - sy * r[..., 0, 2]), cy * r[..., 1, 1] - sy * r[..., 0, 1])
    return np.stack([roll, pitch, yaw], -1)


def skew(v) -> np.ndarray:
    """Cross-product matrices ``[v]×`` of vectors (..., 3), shape (..., 3, 3)."""
    v = np.asarray(v, dtype=float)
    z = np.zeros(v.shape[:-1])
    return np.stack([
        np.stack([z, -v[..., 2], v[..., 1]], -1),
        np.stack([v[..., 2], z, -v[..., 0]], -1),
        np.stack([-v[..., 1], v[..., 0], z], -1),
    ], -2)


def rotation_exp(w) -> np.ndarray:
    """Rotation matrices (..., 3, 3) of rotation vectors ``w (..., 3)`` [rad] (Rodrigues' formula)."""
    w = np.asarray(w, dtype=float)
    if w.shape[-1:] != (3,):
        raise ValueError(f"rotation vectors must have shape (..., 3), got {w.shape}")
    return _rotation().from_rotvec(w.reshape(-1, 3)).as_matrix().reshape(w.shape[:-1] + (3, 3))


def rotation_log(R) -> np.ndarray:
    """Rotation vectors (..., 3) [rad] of rotation matrices (..., 3, 3), angle in [0, π].

    Accurate near the identity (series) and near π (from the symmetric part).
    """
    R = np.asarray(R, dtype=float)
    trace = np.trace(R, axis1=-2, axis2=-1)
    cos = np.clip((trace - 1.0) / 2.0, -1.0, 1.0)
    vee = np.stack([R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]], -1)
    sin = 0.5 * np.linalg.norm(vee, axis=-1)
    theta = np.arctan2(sin, cos)
    small = theta < 1e-6
    factor = np.where(small, 0.5 + theta**2 / 12.0, theta / (2.0 * np.where(small, 1.0, np.sin(theta))))
    w = factor[..., None] * vee
    near_pi = theta > np.pi - 1e-4
    if np.any(near_pi):
        # R + I = 2 cos²... use the symmetric part: (R + Rᵀ)/2 = cos I + (1 − cos) n nᵀ.
        Rp = R[near_pi]
        B = (0.5 * (Rp + np.swapaxes(Rp, -1, -2)) - cos[near_pi][:, None, None] * np.eye(3))
        B = B / (1.0 - cos[near_pi])[:, None, None]
        k = np.argmax(np.diagonal(B, axis1=-2, axis2=-1), axis=-1)
        n = B[np.arange(len(k)), k] / np.sqrt(np.maximum(B[np.arange(len(k)), k, k], 1e-300))[:, None]
        sign = np.sign(np.sum(n * vee[near_pi], axis=-1))
        n = n * np.where(sign == 0, 1.0, sign)[:, None]
        w[near_pi] = n * theta[near_pi][:, None]
    return w


def left_jacobian_inverse(e) -> np.ndarray:
    """Inverse left Jacobian of SO(3) at rotation vectors ``e (..., 3)``, shape (..., 3, 3).

    ``log(exp([ω]) exp([e])) = e + J_l(e)^{-1} ω + O(ω²)``.
    """
    e = np.asarray(e, dtype=float)
    theta = np.linalg.norm(e, axis=-1)[..., None, None]
    K = skew(e)
    small = theta < 1e-4
    safe = np.where(small, 1.0, theta)
    coef = np.where(small, 1.0 / 12.0 + theta**2 / 720.0,
                    (1.0 / safe**2) - (1.0 + np.cos(safe)) / (2.0 * safe * np.sin(safe)))
    return np.eye(3) - 0.5 * K + coef * (K @ K)


def nearest_rotation(M) -> np.ndarray:
    """The rotation closest (Frobenius) to each matrix ``M (..., 3, 3)`` (SVD, det +1)."""
    u, _, vt = np.linalg.svd(np.asarray(M, dtype=float))
    d = np.sign(np.linalg.det(u @ vt))
    D = np.zeros(u.shape[:-2] + (3,))
    D[..., :2] = 1.0
    D[..., 2] = np.where(d == 0, 1.0, d)
    return (u * D[..., None, :]) @ vt


def angle_between(Ra, Rb) -> np.ndarray:
    """Rotation angle of ``Ra Rbᵀ`` [rad], shape (...,): the orientation error between two frames."""
    return np.linalg.norm(rotation_log(np.asarray(Ra) @ np.swapaxes(np.asarray(Rb), -1, -2)), axis=-1)


def fit_constant_rotation(R_chain, R_measured) -> np.ndarray:
    """Tool rotation ``B (3, 3) = proj_SO3(Σ_k R_chain_kᵀ R_measured_k)`` minimising
    ``Σ_k ‖R_chain_k B − R_measured_k‖_F²``, from predicted world-to-flange and measured
    world-to-tool rotations ``(M, 3, 3)``."""
    R_chain = np.asarray(R_chain, dtype=float)
    return nearest_rotation(np.einsum("mji,mjk->ik", R_chain, np.asarray(R_measured, dtype=float)))
