"""Which parameters the measurements can identify: SVD of the stacked Jacobian.

Stack the per-pose Jacobians (III.7), ``J (M, 3, p) → (3M, p)``, and scale the columns,
``J_s = J D``.  To first order ``Δp ≈ J x``: a direction with ``J x = 0`` moves no measured
point and no estimator can identify it.

Scaling: mm and rad columns differ by orders of magnitude, so ranks and condition numbers are
taken on a scaled matrix; by default ``1 / ‖J[:, j]‖`` (a column below 1e-10 of the largest
norm is numerically zero and keeps the largest column's scale), or given scales such as the
prior standard deviations.  Rank: ``s_i > rtol · s_max``, ``rtol = 1e-9``; structural
dependencies sit at ~1e-16, weak but identifiable directions above ~1e-4.  Null directions are
rewritten with one pivot parameter each (QR with column pivoting), e.g. ``d2 − d3`` (axes 2 and
3 of the RS10N are parallel).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg

#: Default relative tolerance on singular values for the numerical rank.
DEFAULT_RTOL = 1e-9


@dataclass(frozen=True, eq=False)
class Identifiability:
    """SVD summary of a stacked identification Jacobian.

    Attributes
    ----------
    names : tuple of str
        Parameter names of the columns analysed (p_a).
    singular_values : ndarray, shape (min(3M, p_a),)
        Of the scaled Jacobian, descending.
    rank : int
        Numerical rank (``s_i > rtol · s_max``).
    condition_number : float
        ``s_max / s_min`` over the identifiable part (the first ``rank`` values);
        ``full_condition_number`` includes the null directions (inf if rank-deficient).
    null_space : ndarray, shape (p_a − rank, p_a)
        Unidentifiable directions in parameter units [mm, rad], one pivot
        parameter per row with entry 1 (see :func:`_sparse_basis`).
    identifiable_basis : ndarray, shape (rank, p_a)
        Orthonormal basis (scaled coordinates) of the identifiable subspace.
    scale : ndarray, shape (p_a,)
        Column scales used.
    rtol : float
    """

    names: tuple
    singular_values: np.ndarray
    rank: int
    condition_number: float
    full_condition_number: float
    null_space: np.ndarray
    identifiable_basis: np.ndarray
    scale: np.ndarray
    rtol: float

    @property
    def n_params(self) -> int:
        return len(self.names)

    @property
    def deficiency(self) -> int:
        """Number of unidentifiable directions, ``p_a − rank``."""
        return self.n_params - self.rank

    def null_directions(self, *, threshold: float = 1e-6, digits: int = 3) -> list[str]:
        """Null-space rows as readable combinations, e.g. ``"d2 - d3"``.

        Entries below ``threshold`` (relative to the row's largest) are dropped.
        """
        return [format_combination(row, self.names, threshold=threshold, digits=digits) for row in self.null_space]

    def weakest_direction(self, *, threshold: float = 0.05, digits: int = 3) -> str:
        """The least well determined identifiable direction, in mm and rad, largest entry 1
        (e.g. ``d2 - d3`` once a deviation of ``alpha2`` tilts axis 3)."""
        if self.rank == 0:
            return ""
        v = self.identifiable_basis[self.rank - 1] * self.scale
        v = v / v[np.argmax(np.abs(v))]
        return format_combination(v, self.names, threshold=threshold, digits=digits)

    def as_dict(self) -> dict:
        """JSON-ready summary."""
        return {
            "n_parameters": self.n_params,
            "rank": int(self.rank),
            "deficiency": int(self.deficiency),
            "condition_number": float(self.condition_number),
            "full_condition_number": float(self.full_condition_number),
            "singular_values": [float(s) for s in self.singular_values],
            "unidentifiable_directions": self.null_directions(),
            "weakest_identifiable_direction": self.weakest_direction(),
            "rtol": float(self.rtol),
            "scaling": "column norms" if self._column_norm_scaling else "given",
        }

    _column_norm_scaling: bool = True


def stack(jacobian) -> np.ndarray:
    """``(M, 3, p)`` → ``(3M, p)`` (rows x, y, z of pose 0, then pose 1...)."""
    jacobian = np.asarray(jacobian, dtype=float)
    if jacobian.ndim == 3:
        return jacobian.reshape(-1, jacobian.shape[-1])
    if jacobian.ndim != 2:
        raise ValueError(f"jacobian must have shape (M, 3, p) or (3M, p), got {jacobian.shape}")
    return jacobian


def analyse(jacobian, names, *, scale=None, rtol: float = DEFAULT_RTOL) -> Identifiability:
    """SVD analysis of a stacked identification Jacobian.

    Parameters
    ----------
    jacobian : array_like, shape (M, 3, p) or (3M, p)
        Identification Jacobian (III.7) [mm/rad, mm/mm].
    names : sequence of str, length p
        Parameter names.
    scale : array_like, shape (p,), optional
        Column scales; ``1 / column norm`` by default (see module notes).
    rtol : float
        Relative singular-value tolerance for the rank.

    Returns
    -------
    Identifiability
    """
    J = stack(jacobian)
    names = tuple(names)
    p = J.shape[1]
    if len(names) != p:
        raise ValueError(f"{len(names)} names for a Jacobian with {p} columns")
    column_norms = scale is None
    if scale is None:
        scale, _ = column_scale(J)
    scale = np.asarray(scale, dtype=float)
    if scale.shape != (p,) or not np.all(scale > 0):
        raise ValueError(f"scale must be {p} positive numbers")
    Js = J * scale
    s, vt = _singular_values_and_vectors(Js)
    s_max = s[0] if s.size else 0.0
    rank = int(np.sum(s > rtol * s_max)) if s_max > 0 else 0
    cond = float(s[0] / s[rank - 1]) if rank else float("inf")
    full_cond = float(s[0] / s[-1]) if (s.size == p and s[-1] > 0 and rank == p) else float("inf")
    null_scaled = vt[rank:]  # (p - rank, p), orthonormal in scaled coordinates
    null = _sparse_basis(null_scaled, scale)
    return Identifiability(
        names=names,
        singular_values=s,
        rank=rank,
        condition_number=cond,
        full_condition_number=full_cond,
        null_space=null,
        identifiable_basis=vt[:rank],
        scale=scale,
        rtol=float(rtol),
        _column_norm_scaling=column_norms,
    )


def pinv_covariance(J: np.ndarray, rtol: float = DEFAULT_RTOL) -> tuple[np.ndarray, int]:
    """``(JᵀJ)⁺`` (n, n) of a whitened, stacked Jacobian J (K, n) on its identifiable subspace (column-scaled SVD,
    rank tolerance ``rtol``), and that rank: the first-order covariance of the least-squares methods."""
    info = analyse(J, [str(i) for i in range(J.shape[1])], rtol=rtol)
    _, sv, vt = np.linalg.svd(J * info.scale, full_matrices=False)
    V = vt[: info.rank].T
    return info.scale[:, None] * ((V / sv[: info.rank] ** 2) @ V.T) * info.scale[None, :], int(info.rank)


def _singular_values_and_vectors(Js: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Singular values (min(r, p),) and right singular vectors (p, p) of ``Js (r, p)``.

    A tall matrix (r ≥ 2 p) is first reduced to its QR factor ``R (p, p)``: same singular
    values and right vectors, without the (r, p) left factor.
    """
    r, p = Js.shape
    if r >= 2 * p:
        _, s, vt = np.linalg.svd(np.linalg.qr(Js, mode="r"))
    else:
        _, s, vt = np.linalg.svd(Js, full_matrices=r < p)  # vt must be (p, p)
    return s, vt


def _sparse_basis(null_scaled: np.ndarray, scale: np.ndarray) -> np.ndarray:
    """Readable null-space basis: pivots by QR with column pivoting (the parameters most inside
    the null space), pivot block made the identity, unscaled to mm and rad, rows by pivot."""
    k = null_scaled.shape[0]
    if k == 0:
        return np.zeros((0, null_scaled.shape[1]))
    pivots = np.sort(scipy.linalg.qr(null_scaled, mode="r", pivoting=True, check_finite=False)[1][:k])
    B = np.linalg.solve(null_scaled[:, pivots], null_scaled)  # identity on pivot columns
    B[np.abs(B) < 1e-9] = 0.0
    X = B * scale  # parameter units [mm, rad]
    X /= X[np.arange(k), pivots][:, None]
    first = X[np.arange(k), np.argmax(X != 0, axis=1)]
    X *= np.sign(first)[:, None]  # first non-zero entry positive: "d2 - d3"
    return X


def format_combination(row, names, *, threshold: float = 1e-6, digits: int = 3) -> str:
    """A direction vector as ``"d2 - d3"`` / ``"theta2 + 0.5 alpha1"`` (units implied mm, rad)."""
    row = np.asarray(row, dtype=float)
    big = np.abs(row).max()
    # |magnitude − 1| ≤ 1e-8 + 10^-digits: np.isclose(magnitude, 1.0, rtol=10**-digits) on one number.
    terms = [("-" if value < 0 else "+",
              ("" if abs(abs(value) - 1.0) <= 1e-08 + 10.0 ** -digits * 1.0 else f"{abs(value):.{digits}g} ") + name)
             for value, name in zip(row, names) if big != 0 and not abs(value) < threshold * big]
    if not terms:
        return "0"
    return ("-" if terms[0][0] == "-" else "") + terms[0][1] + "".join(f" {sign} {term}" for sign, term in terms[1:])


def projector(info: Identifiability) -> np.ndarray:
    """Projection ``P = D V_r V_rᵀ D⁻¹`` (p, p) onto the identifiable subspace (parameter units):
    ``P x`` removes the unidentifiable part of ``x``, orthogonally in the scaled metric."""
    D = info.scale
    Vr = info.identifiable_basis
    return (D[:, None] * (Vr.T @ Vr)) / D[None, :]


def lever_arm_scale(units, lever_arm: float = 1000.0) -> np.ndarray:
    """Column scales measuring angles by the displacement at a lever arm: one scaled unit is
    1 mm for a length and ``1 / lever_arm`` rad for an angle (a pose-set-independent scaling).

    Parameters
    ----------
    units : sequence of {"mm", "rad"}
        Unit of each parameter (``Robot.parameter_units``, ``CalibrationModel.units``).
    lever_arm : float
        Nominal lever arm [mm].

    Returns
    -------
    ndarray, shape (p,)
    """
    units = np.asarray(units)
    bad = ~np.isin(units, ("mm", "rad"))
    if bad.any():
        raise ValueError(f"unknown parameter unit(s) {sorted(set(units[bad]))}; expected 'mm' or 'rad'")
    if not (np.isfinite(lever_arm) and lever_arm > 0):
        raise ValueError(f"lever_arm must be a positive length in mm, got {lever_arm}")
    return np.where(units == "rad", 1.0 / lever_arm, 1.0)


@dataclass(frozen=True, eq=False)
class IdentifiableSet:
    """A minimal identifiable parameter subset, by QR with column pivoting.

    Attributes
    ----------
    names : tuple of str
        All parameter names (p).
    kept : tuple of str
        The ``rank`` parameters kept, in pivot order (most independent first).
    dropped : tuple of str
        The others: fix them (e.g. at nominal) and the kept ones are identifiable.
    mask : ndarray of bool, shape (p,)
        ``True`` for kept parameters (usable as ``calibrate(..., mask=...)``).
    r_diagonal : ndarray, shape (min(3M, p),)
        ``|R_kk| / |R_11|`` of the pivoted QR, in pivot order (a drop after ``rank``).
    rank : int
        Number of kept parameters.
    rtol : float
    """

    names: tuple
    kept: tuple
    dropped: tuple
    mask: np.ndarray
    r_diagonal: np.ndarray
    rank: int
    rtol: float


def column_scale(J) -> tuple[np.ndarray, np.ndarray]:
    """Column equilibration ``1 / column norm`` of a stacked Jacobian, and the zero columns (norm
    ≤ 1e-10 × the largest, e.g. dtheta6 with the SMR on axis 6), which keep the largest's scale.

    Parameters
    ----------
    J : ndarray, shape (3M, p)

    Returns
    -------
    scale : ndarray, shape (p,)
    zero : ndarray of bool, shape (p,)
    """
    norms = np.linalg.norm(J, axis=0)
    largest = norms.max(initial=0.0)
    zero = norms <= 1e-10 * largest
    return 1.0 / np.where(zero, largest if largest > 0 else 1.0, norms), zero


def pivoted_selection(jacobian, *, candidates=None, tiers=None, scale=None,
                      rtol: float = DEFAULT_RTOL) -> tuple[list[int], list[float]]:
    """The identifiable-set selector of every caller: QR with column pivoting, tier by tier.

    Columns of ``J D`` are taken greedily, each the one least explained by those chosen
    (Businger & Golub 1965), while ``|R_kk| > rtol · s_max``; tier 1 competes first, then the
    parts of tier 2 orthogonal to the selection, and so on.  A relative bias of 1e-8 makes the
    earlier of two equivalent columns (``d2``, ``d3``) win.

    Parameters
    ----------
    jacobian : array_like, shape (M, 3, p) or (3M, p)
    candidates : array_like of bool, shape (p,), optional
        Columns that may be selected (default all).
    tiers : sequence of sequences of int, optional
        Column indices in priority order (default one tier, all columns).
    scale : array_like, shape (p,), optional
        Column scales (default :func:`column_scale`).
    rtol : float

    Returns
    -------
    selected : list of int
        Column indices in the order they were chosen.
    residuals : list of float
        ``|R_kk|`` of each chosen column (scaled units).
    """
    J = stack(jacobian)
    p = J.shape[1]
    cand = np.ones(p, bool) if candidates is None else np.asarray(candidates, bool)
    if cand.shape != (p,):
        raise ValueError(f"candidates must have shape ({p},), got {cand.shape}")
    default_scale, zero = column_scale(J)  # numerically zero columns are never selected
    scale = default_scale if scale is None else np.asarray(scale, dtype=float)
    Js = J * scale
    usable = cand & ~zero
    s_max = float(np.linalg.norm(Js[:, usable], 2)) if usable.any() else 0.0
    tol = rtol * s_max
    selected: list[int] = []
    residuals: list[float] = []
    basis = np.zeros((J.shape[0], 0))
    for tier in ([list(range(p))] if tiers is None else [list(t) for t in tiers]):
        cols = [j for j in tier if usable[j] and j not in selected]
        if not cols:
            continue
        A = Js[:, cols]
        A = A - basis @ (basis.T @ A)
        A = A * (1.0 + 1e-8 * np.linspace(1.0, 0.0, len(cols)))
        _, R, piv = scipy.linalg.qr(A, mode="economic", pivoting=True)
        diag = np.abs(np.diag(R))
        k = int(np.sum(diag > tol)) if s_max > 0 else 0  # rtol = 0: every non-zero column, in pivot order
        selected += [cols[piv[i]] for i in range(k)]
        residuals += [float(diag[i]) for i in range(k)]
        if k:
            basis = np.linalg.qr(Js[:, selected])[0]
    return selected, residuals


def identifiable_subset(jacobian, names, *, scale=None, rtol: float = DEFAULT_RTOL) -> IdentifiableSet:
    """Minimal identifiable set by :func:`pivoted_selection` (ties go to the earlier parameter).

    Parameters
    ----------
    jacobian : array_like, shape (M, 3, p) or (3M, p)
    names : sequence of str, length p
    scale : array_like, shape (p,), optional
        Column scales (default ``1 / column norm``, see :func:`analyse`).
    rtol : float

    Returns
    -------
    IdentifiableSet
    """
    info = analyse(jacobian, names, scale=scale, rtol=rtol)
    kept_idx, _ = pivoted_selection(jacobian, scale=info.scale, rtol=rtol)
    # The same QR run to the end (rtol = 0; one tier, so the same pivots): the whole R diagonal.
    order, residuals = pivoted_selection(jacobian, scale=info.scale, rtol=0.0)
    dropped_idx = [i for i in order if i not in kept_idx] + [i for i in range(info.n_params) if i not in order]
    d = np.zeros(min(stack(jacobian).shape))
    d[: len(residuals)] = residuals
    d = d / d[0] if d.size and d[0] > 0 else d
    mask = np.zeros(info.n_params, bool)
    mask[kept_idx] = True
    return IdentifiableSet(
        names=info.names,
        kept=tuple(info.names[i] for i in kept_idx),
        dropped=tuple(info.names[i] for i in dropped_idx),
        mask=mask,
        r_diagonal=d,
        rank=len(kept_idx),
        rtol=info.rtol,
    )


def null_coordinates(info: Identifiability, x, covariance=None) -> dict:
    """Components ``c`` of deviations along the unidentifiable directions: ``x = P x + Nᵀ c``,
    ``P`` the :func:`projector`, ``N`` = ``info.null_space`` (for ``d2 - d3``, c = (Δd2 − Δd3) / 2).

    Parameters
    ----------
    info : Identifiability
    x : array_like, shape (..., p)
        Deviations [mm, rad] (estimates, truth, particles...).
    covariance : array_like, shape (p, p), optional
        Covariance of ``x`` (e.g. ``CalibrationResult.covariance``).

    Returns
    -------
    dict
        ``coordinates`` (..., k) in the pivot parameter's unit, ``std`` (k,)
        if a covariance is given, ``directions`` (k labels).
    """
    N = info.null_space
    k, p = N.shape
    x = np.asarray(x, dtype=float)
    if x.shape[-1] != p:
        raise ValueError(f"x has {x.shape[-1]} entries, the analysis {p} parameters")
    out = {"directions": info.null_directions()}
    if k == 0:
        out["coordinates"] = np.zeros(x.shape[:-1] + (0,))
        if covariance is not None:
            out["std"] = np.zeros(0)
        return out
    # c = N⁺ᵀ (I − P) x: exact since (I − P) x lies in the row space of N.
    Lmap = np.linalg.lstsq(N.T, np.eye(p) - projector(info), rcond=None)[0]  # (k, p)
    out["coordinates"] = x @ Lmap.T
    if covariance is not None:
        C = np.asarray(covariance, dtype=float)
        out["std"] = np.sqrt(np.clip(np.diag(Lmap @ C @ Lmap.T), 0, None))
    return out
