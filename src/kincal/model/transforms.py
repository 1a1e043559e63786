"""Elementary homogeneous transforms (I.1): Rot(X|Y|Z, θ), Trans(a, b, c), DH links, inverses.

The memoir's building blocks, batched: angles ``(...)`` give transforms ``(..., 4, 4)``.  The
robot models are evaluated by :mod:`kincal.model.kinematics`; these state and check the
conventions.  Units: mm and rad.
"""

from __future__ import annotations

import numpy as np

AXES = ("x", "y", "z")


def rot(axis: str, angle) -> np.ndarray:
    """Rot(axis, θ) (I.6.3): ``axis`` in {"x", "y", "z"}, angles ``(...)`` [rad] → ``(..., 4, 4)``."""
    key = str(axis).lower()
    if key not in AXES:
        raise ValueError(f"axis must be one of {', '.join(AXES)}, got {axis!r}")
    angle = np.asarray(angle, dtype=float)
    c, s = np.cos(angle), np.sin(angle)
    out = np.zeros(angle.shape + (4, 4))
    i = AXES.index(key)
    j, k = (i + 1) % 3, (i + 2) % 3
    out[..., [i, 3], [i, 3]] = 1.0
    out[..., [j, k], [j, k]] = c[..., None]
    out[..., j, k], out[..., k, j] = -s, s
    return out


def trans(a=0.0, b=0.0, c=0.0) -> np.ndarray:
    """Trans(a, b, c) (I.6.4): translations along x, y, z [mm], broadcast to ``(...)`` → ``(..., 4, 4)``."""
    a, b, c = np.broadcast_arrays(*(np.asarray(v, dtype=float) for v in (a, b, c)))
    out = np.zeros(a.shape + (4, 4))
    out[..., [0, 1, 2, 3], [0, 1, 2, 3]] = 1.0
    out[..., 0, 3], out[..., 1, 3], out[..., 2, 3] = a, b, c
    return out


def invert_transform(transform) -> np.ndarray:
    """Inverse ``[Rᵀ −Rᵀt; 0 1]`` of rigid transforms ``(..., 4, 4)`` (rotation block not checked)."""
    T = np.asarray(transform, dtype=float)
    if T.ndim < 2 or T.shape[-2:] != (4, 4):
        raise ValueError(f"transform must have shape (..., 4, 4), got {T.shape}")
    rt = np.swapaxes(T[..., :3, :3], -1, -2)
    out = np.zeros(T.shape)
    out[..., :3, :3] = rt
    out[..., :3, 3] = -np.einsum("...ij,...j->...i", rt, T[..., :3, 3])
    out[..., 3, 3] = 1.0
    return out


def link_transform(convention: str, alpha, a, d, theta) -> np.ndarray:
    """One DH link transform ``T_{i-1,i}`` ``(..., 4, 4)`` from twist [rad], length, offset [mm], angle [rad].

    ``"standard"`` (I.3): ``Rot(z, θ_i) Trans(0, 0, d_i) Trans(a_i, 0, 0) Rot(x, α_i)``;
    ``"modified"`` (Table 2, (III.1)): ``Rot(x, α_{i-1}) Trans(a_{i-1}, 0, 0) Rot(z, θ_i) Trans(0, 0, d_i)``.
    """
    alpha, a, d, theta = np.broadcast_arrays(*(np.asarray(v, dtype=float) for v in (alpha, a, d, theta)))
    if convention == "standard":
        return rot("z", theta) @ trans(0.0, 0.0, d) @ trans(a, 0.0, 0.0) @ rot("x", alpha)
    if convention == "modified":
        return rot("x", alpha) @ trans(a, 0.0, 0.0) @ rot("z", theta) @ trans(0.0, 0.0, d)
    raise ValueError(f"convention must be 'standard' or 'modified', got {convention!r}")
