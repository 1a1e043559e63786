"""Which parameters the measurements can identify: SVD of the stacked Jacobian.

Stack the per-pose identification Jacobians (III.7), ``J (M, 3, p) → (3M, p)``,
and scale each column, ``J_s = J D`` with ``D = diag(scale)``.  Positions
are linear in the deviations to first order, ``Δp ≈ J x``; a direction ``x``
with ``J x = 0`` moves no measured point and cannot be identified from
position data, whatever the estimator.

Scaling.  mm and rad columns differ by three orders of magnitude, so
condition numbers and tolerances only mean something on a scaled matrix.
The default scale is ``1 / ‖J[:, j]‖`` (column equilibration; the condition
number is then unit-independent; a column whose norm is below 1e-10 of the
largest is numerically zero and keeps the largest column's scale), or give
per-parameter scales, e.g. the
prior standard deviations (then ``J_s`` maps one prior σ of each parameter).

Numerical rank.  A singular value counts if ``s_i > rtol · s_max`` with
``rtol = 1e-9`` by default.  Structural dependencies (parallel axes) give
``s_i / s_max`` at rounding level, ~1e-16; genuinely weak but identifiable
directions of real campaigns stay above ~1e-4, so any rtol between ~1e-12
and ~1e-6 draws the same line; 1e-9 sits in the middle.

Null-space directions are reported in parameter terms: the null basis
is rewritten with one pivot parameter per direction (QR with column
pivoting picks the parameters lying most entirely in the null space), so each
direction is a short combination led by one parameter, e.g.
``d2 − d3`` (raising ``d2`` and lowering ``d3`` by the same amount leaves every
SMR position unchanged: axes 2 and 3 of the RS10N are parallel).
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
        """The least well determined identifiable direction (smallest kept singular value).

        Unscaled to mm and rad and normalised so its largest entry is 1;
        entries below ``threshold`` of it are dropped.  Near-parallel axes show
        up here (e.g. ``d2 - d3`` once a deviation of ``alpha2`` tilts axis 3).
        """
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


def _singular_values_and_vectors(Js: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Singular values (min(r, p),) and right singular vectors (p, p) of ``Js (r, p)``.

    A tall matrix (r ≥ 2 p: every campaign of more than a few poses) is first
    reduced to its triangular QR factor ``R (p, p)``, ``Js = Q R``, and ``R``
    is decomposed: ``Js`` and ``R`` have the same singular values and right
    singular vectors (Q has orthonormal columns), and this is the first step
    LAPACK's ``gesdd`` itself takes on a tall matrix — without forming the
    (r, p) left factor it would return and this function does not need
    (tests/test_identifiability.py checks the two agree to rounding and give
    the same rank and null directions).
    """
    r, p = Js.shape
    if r >= 2 * p:
        _, s, vt = np.linalg.svd(np.linalg.qr(Js, mode="r"))
    else:
        _, s, vt = np.linalg.svd(Js, full_matrices=r < p)  # vt must be (p, p)
    return s, vt


def _sparse_basis(null_scaled: np.ndarray, scale: np.ndarray) -> np.ndarray:
    """Readable basis of a null space: one pivot parameter per direction.

    Pivot columns are chosen by QR with column pivoting on the orthonormal
    (scaled) basis — the parameters most entirely inside the null space come
    first, e.g. a lone invisible ``theta6`` — then the basis is transformed so
    the pivot block is the identity, unscaled to mm and rad, and each row is
    divided by its pivot entry.  Rows are ordered by pivot column.
    """
    k = null_scaled.shape[0]
    if k == 0:
        return np.zeros((0, null_scaled.shape[1]))
    pivots = np.sort(_pivoted_qr_order(null_scaled)[:k])
    B = np.linalg.solve(null_scaled[:, pivots], null_scaled)  # identity on pivot columns
    B[np.abs(B) < 1e-9] = 0.0
    X = B * scale  # parameter units [mm, rad]
    X /= X[np.arange(k), pivots][:, None]
    first = X[np.arange(k), np.argmax(X != 0, axis=1)]
    X *= np.sign(first)[:, None]  # first non-zero entry positive: "d2 - d3"
    return X


def _pivoted_qr_order(a: np.ndarray) -> np.ndarray:
    """Column order (0-based) of the QR factorisation with column pivoting of ``a (r, p)``."""
    return scipy.linalg.qr(np.asarray(a, dtype=float), mode="r", pivoting=True, check_finite=False)[1]


def format_combination(row, names, *, threshold: float = 1e-6, digits: int = 3) -> str:
    """A direction vector as ``"d2 - d3"`` / ``"theta2 + 0.5 alpha1"`` (units implied mm, rad)."""
    row = np.asarray(row, dtype=float)
    big = np.abs(row).max()
    terms = []
    for value, name in zip(row, names):
        if big == 0 or abs(value) < threshold * big:
            continue
        magnitude = abs(value)
        # np.isclose(magnitude, 1.0, rtol=10**-digits) on one number, without its array machinery
        # (|a − b| ≤ atol + rtol |b| with numpy's default atol = 1e-8; False for NaN and inf alike).
        coefficient = "" if abs(magnitude - 1.0) <= 1e-08 + 10.0 ** -digits * 1.0 else f"{magnitude:.{digits}g} "
        sign = "-" if value < 0 else "+"
        terms.append((sign, f"{coefficient}{name}"))
    if not terms:
        return "0"
    text = ("-" if terms[0][0] == "-" else "") + terms[0][1]
    for sign, term in terms[1:]:
        text += f" {sign} {term}"
    return text


def projector(info: Identifiability) -> np.ndarray:
    """Projection (p, p) onto the identifiable subspace, along the null space, in parameter units.

    ``P x`` removes from ``x`` its unidentifiable part, orthogonally in the
    scaled metric: ``P = D V_r V_rᵀ D⁻¹``.
    """
    D = info.scale
    Vr = info.identifiable_basis
    return (D[:, None] * (Vr.T @ Vr)) / D[None, :]


def lever_arm_scale(units, lever_arm: float = 1000.0) -> np.ndarray:
    """Column scales that measure angles by the displacement they cause at a lever arm.

    One scaled unit is 1 mm for a length and ``1 / lever_arm`` rad for an
    angle (the rotation that moves a point ``lever_arm`` mm away by 1 mm), so
    ``J D`` has every column in mm per scaled unit.  An alternative to the
    default column equilibration of :func:`analyse` when a physical,
    pose-set-independent scaling is wanted (e.g. the RS10N's reach, ~1 m).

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
        ``|R_kk| / |R_11|`` of the pivoted QR, in pivot order: the kept
        parameters are the first ``rank``; a sharp drop after them confirms
        the rank.
    rank : int
        Number of kept parameters (equal to the SVD rank of :func:`analyse` unless a
        singular value sits at the tolerance).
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
    """Column equilibration of a stacked Jacobian: ``1 / column norm``, and the zero columns.

    A column at rounding level (e.g. dtheta6 with the SMR on the joint-6 axis)
    is numerically zero (norm ≤ 1e-10 × the largest): equilibrating it would
    blow rounding noise up to a unit column, so it keeps the largest column's
    scale and is reported in ``zero``.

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
    """The identifiable-set selector: QR with column pivoting, tier by tier.

    The one rule every caller uses (``kincal calibrate``, :func:`identifiable_subset`
    of chapter 5, the study and ``kincal plan`` through
    :func:`kincal.calibration.selection.select_parameters`).  The columns of the
    scaled Jacobian ``J D`` are taken greedily, each the one least explained by
    those already chosen (Businger & Golub 1965; Golub & Van Loan §5.4.2), while
    its residual ``|R_kk|`` exceeds ``rtol · s_max`` (``s_max`` the largest
    singular value of the scaled candidate columns, the tolerance of
    :func:`analyse`).  With tiers, the columns of tier 1 compete first, then
    the parts of tier 2's columns orthogonal to those selected, and so on.
    Exactly equivalent columns (``d2``, ``d3`` on parallel axes) tie; a relative
    bias of 1e-8 — far above rounding, far below any real difference — makes
    the earlier column win, deterministically.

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
    """Minimal identifiable set: QR with column pivoting of the scaled stacked Jacobian.

    The selector is :func:`pivoted_selection` (the one that ``kincal calibrate``
    uses): columns are taken greedily while ``|R_kk| > rtol · s_max``.  With the
    default column equilibration the choice does not depend on units; a tie
    between exactly dependent columns (``d2``, ``d3`` on parallel axes) goes to
    the earlier parameter — the other one is dropped, its effect absorbed by
    the kept one.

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
    """Components of deviation vectors along the unidentifiable directions.

    Splits ``x = P x + Nᵀ c`` with ``P`` the :func:`projector` (identifiable
    part, scaled metric) and ``N`` the rows of ``info.null_space`` (pivot
    entry 1).  For the RS10N's ``d2 - d3`` direction (equal column scales)
    ``c = (Δd2 − Δd3) / 2``, while ``Δd2 + Δd3`` is identifiable.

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
