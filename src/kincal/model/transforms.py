"""Elementary homogeneous transforms (I.1): Rot(X|Y|Z, θ), Trans(a, b, c), DH links, inverses.

These are the building blocks the memoir writes its models with, batched over
leading dimensions: an angle array of shape ``(...)`` gives transforms of shape
``(..., 4, 4)``.  The robot models themselves are evaluated by
:mod:`kincal.model.kinematics` (one batched code path, no 4x4 products); the
functions here serve to state and check the conventions, e.g. that a link of
:func:`link_transform` equals a one-link :func:`~kincal.model.kinematics.forward_kinematics`.

Units: millimetres and radians.
"""

from __future__ import annotations

import numpy as np

AXES = ("x", "y", "z")


def rot(axis: str, angle) -> np.ndarray:
    """Pure rotation Rot(axis, θ) as a homogeneous transform (Chapter I, I.6.3).

    Parameters
    ----------
    axis : {"x", "y", "z"}
        Rotation axis (case-insensitive).
    angle : array_like, shape (...)
        Rotation angle θ [rad], right-handed about ``axis``.

    Returns
    -------
    transform : ndarray, shape (..., 4, 4)
    """
    key = str(axis).lower()
    if key not in AXES:
        raise ValueError(f"axis must be one of {', '.join(AXES)}, got {axis!r}")
    angle = np.asarray(angle, dtype=float)
    c, s = np.cos(angle), np.sin(angle)
    out = np.zeros(angle.shape + (4, 4))
    out[..., 3, 3] = 1.0
    i = AXES.index(key)
    j, k = (i + 1) % 3, (i + 2) % 3
    out[..., i, i] = 1.0
    out[..., j, j] = c
    out[..., k, k] = c
    out[..., j, k] = -s
    out[..., k, j] = s
    return out


def trans(a=0.0, b=0.0, c=0.0) -> np.ndarray:
    """Pure translation Trans(a, b, c) as a homogeneous transform (Chapter I, I.6.4).

    Parameters
    ----------
    a, b, c : array_like, broadcastable to a common shape (...)
        Translation along x, y, z [mm].

    Returns
    -------
    transform : ndarray, shape (..., 4, 4)
    """
    a, b, c = np.broadcast_arrays(*(np.asarray(v, dtype=float) for v in (a, b, c)))
    out = np.zeros(a.shape + (4, 4))
    out[..., [0, 1, 2, 3], [0, 1, 2, 3]] = 1.0
    out[..., 0, 3], out[..., 1, 3], out[..., 2, 3] = a, b, c
    return out


def invert_transform(transform) -> np.ndarray:
    """Inverse of rigid homogeneous transforms: ``[R t; 0 1]⁻¹ = [Rᵀ −Rᵀt; 0 1]``.

    Exact in its last row and, unlike ``np.linalg.inv``, with a rotation block
    that is exactly the transpose (orthogonal to the rounding of ``R``).

    Parameters
    ----------
    transform : array_like, shape (..., 4, 4)
        Rigid transforms (rotation block a rotation matrix; not checked).

    Returns
    -------
    inverse : ndarray, shape (..., 4, 4)
    """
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
    """One Denavit–Hartenberg link transform ``T_{i-1,i}`` as a product of elementary transforms.

    ``"standard"`` (distal, the memoir's (I.3))::

        T = Rot(z, θ_i) Trans(0, 0, d_i) Trans(a_i, 0, 0) Rot(x, α_i)

    ``"modified"`` (Craig, the memoir's Table 2 and (III.1))::

        T = Rot(x, α_{i-1}) Trans(a_{i-1}, 0, 0) Rot(z, θ_i) Trans(0, 0, d_i)

    Parameters
    ----------
    convention : {"standard", "modified"}
    alpha, a, d, theta : array_like, broadcastable to a common shape (...)
        The link's twist [rad], length [mm], offset [mm] and joint angle [rad]
        (for ``"modified"``, ``alpha`` and ``a`` are α_{i-1} and a_{i-1}).

    Returns
    -------
    transform : ndarray, shape (..., 4, 4)
    """
    alpha, a, d, theta = np.broadcast_arrays(*(np.asarray(v, dtype=float) for v in (alpha, a, d, theta)))
    if convention == "standard":
        return rot("z", theta) @ trans(0.0, 0.0, d) @ trans(a, 0.0, 0.0) @ rot("x", alpha)
    if convention == "modified":
        return rot("x", alpha) @ trans(a, 0.0, 0.0) @ rot("z", theta) @ trans(0.0, 0.0, d)
    raise ValueError(f"convention must be 'standard' or 'modified', got {convention!r}")
