"""Observability indices of a pose set and the selection of informative poses.

A pose set is judged by the singular values ``σ_1 ≥ … ≥ σ_L`` of its stacked identification
Jacobian (III.7), column-scaled and restricted to the identifiable subspace.  All indices are
"larger is better" (``m`` poses, ``L`` identifiable directions):

=====  ==========================================  ==============================================
O1     ``(σ_1 σ_2 … σ_L)^(1/L) / √m``              Borm & Menq (1991), IJRR 10(1):51–63 (D-opt.)
O2     ``σ_L / σ_1`` (inverse condition number)    Driels & Pathre (1990), J. Robotic Systems 7(2)
O3     ``σ_L`` (minimum singular value)            Nahvi, Hollerbach & Hayward (1994) (E-opt.)
O4     ``σ_L² / σ_1`` (noise amplification index)  Nahvi & Hollerbach (1996), ICRA, 647–654
O5     ``1 / (1/σ_1 + … + 1/σ_L)``                 Sun & Hollerbach (2008), ICRA, 831–836
A      ``1 / sqrt(Σ 1/σ_i²)``                      A-optimality: one over the RMS parameter std
V      ``1 / sqrt(trace(G (JᵀJ)⁻¹))``              I-optimality, ``G`` the mean per-pose information
                                                    of a reference set: one over the noise floor
                                                    (:func:`kincal.analysis.metrics.noise_floor`)
=====  ==========================================  ==============================================

O5 is implemented as stated, with ``1/σ_i`` (the paper's text could not be checked offline; its
A-optimal relative is index ``A``).

Scaling: every index is computed on ``J D B`` (a :class:`Reduction`), ``D = diag(scale)`` with
``scale_j = sqrt(M_ref) / ‖J_ref[:, j]‖`` (one scaled unit moves the SMR by 1 mm RMS over the
reference poses) and ``B (p, L)`` the identifiable right singular vectors of a reference set
(the candidate pool), so that the indices of different sets are comparable
(``scale=kincal.analysis.identifiability.lever_arm_scale(...)`` scales by a lever arm instead).

Selection (:func:`select_poses`): per-pose blocks ``A_k = J_k D B`` are computed once and
``F = Σ A_kᵀ A_k``.  Greedy adds the candidate maximising the index of ``F + A_cᵀ A_c`` for all
candidates at once: O1 by the matrix determinant lemma, A and V by the Woodbury identity, O2–O5
by batched eigenvalues; until ``F`` has full rank it maximises ``log det(F + δ I)``.  Exchange
then makes DETMAX excursions (Mitchell 1974): add the best candidate, remove the pose that costs
least, until the removed one is the one just added; no step lowers the index.  The pose-count
experiment of chapter 5 is :func:`kincal.experiments.pose_count.pose_count_curve`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from kincal.analysis import identifiability
from kincal.analysis.metrics import noise_floor
from kincal.model.error_model import CalibrationModel

#: The literature's indices, then the A- and I-optimal criteria.
INDICES = ("O1", "O2", "O3", "O4", "O5")
CRITERIA = INDICES + ("A", "V")


@dataclass(frozen=True, eq=False)
class Reduction:
    """Column scaling and identifiable basis that every index is computed on.

    Attributes
    ----------
    names : tuple of str
        Parameter names (p).
    scale : ndarray, shape (p,)
        Column scales ``D`` [1/(mm per unit of the parameter)].
    basis : ndarray, shape (p, L)
        Orthonormal basis of the identifiable subspace in scaled coordinates.
    reference_information : ndarray, shape (L, L)
        Mean per-pose information ``G`` of the reference pose set (index ``V``).
    rtol : float
        Rank tolerance used.
    """

    names: tuple
    scale: np.ndarray
    basis: np.ndarray
    reference_information: np.ndarray
    rtol: float

    @property
    def rank(self) -> int:
        """Dimension ``L`` of the identifiable subspace."""
        return self.basis.shape[1]

    def apply(self, jacobian) -> np.ndarray:
        """Reduced blocks ``J D B``: (..., 3, p) → (..., 3, L)."""
        J = np.asarray(jacobian, dtype=float)
        if J.shape[-1] != self.scale.size:
            raise ValueError(f"jacobian has {J.shape[-1]} columns, the reduction {self.scale.size}")
        return (J * self.scale) @ self.basis


def reduction(reference_jacobian, names=None, *, scale=None, rtol: float = identifiability.DEFAULT_RTOL) -> Reduction:
    """Scaling and identifiable subspace from a reference Jacobian ``(M, 3, p)`` (III.7), e.g. the
    candidate pool's; ``scale`` defaults to ``sqrt(M) / column norm`` (module notes), ``rtol`` is
    the rank tolerance."""
    J = np.asarray(reference_jacobian, dtype=float)
    if J.ndim != 3 or J.shape[1] != 3:
        raise ValueError(f"reference_jacobian must have shape (M, 3, p), got {J.shape}")
    M, _, p = J.shape
    names = tuple(names) if names is not None else tuple(f"x{i}" for i in range(p))
    info = identifiability.analyse(J, names, scale=scale, rtol=rtol)
    s = info.scale * (math.sqrt(M) if scale is None else 1.0)
    basis = info.identifiable_basis.T.copy()  # (p, L)
    A = (J * s) @ basis
    G = np.einsum("kia,kib->ab", A, A) / M
    return Reduction(names=names, scale=s, basis=basis, reference_information=G, rtol=float(rtol))


def observability_indices(jacobian, *, reduction_: Reduction | None = None, names=None, scale=None,
                          rtol: float = identifiability.DEFAULT_RTOL) -> dict:
    """Observability indices O1–O5, ``A`` and ``V`` of one pose set.

    Parameters
    ----------
    jacobian : array_like, shape (m, 3, p)
        Identification Jacobian (III.7) of the pose set [mm/rad, mm/mm].
    reduction_ : Reduction, optional
        Scaling and identifiable subspace (e.g. the pool's); default from ``jacobian`` itself.
    names, scale, rtol
        For the default reduction (:func:`reduction`).

    Returns
    -------
    dict
        The indices, ``singular_values`` (L,), ``rank`` (``< L``: a direction left unseen), ``n_poses``.
    """
    J = np.asarray(jacobian, dtype=float)
    red = reduction_ if reduction_ is not None else reduction(J, names, scale=scale, rtol=rtol)
    A = red.apply(J)
    m = A.shape[0]
    Js = A.reshape(-1, red.rank)
    s = np.linalg.svd(Js, compute_uv=False)
    s = np.concatenate([s, np.zeros(red.rank - s.size)])
    if s.size == 0 or m <= 0:
        raise ValueError("need at least one singular value and one pose")
    out = {k: float(_index_from_eigenvalues(s**2, m, k)) if s.max() > 0 else 0.0 for k in INDICES + ("A",)}
    F = Js.T @ Js
    out["V"] = float(_v_index(F, red.reference_information))
    out["singular_values"] = s
    out["rank"] = int(np.sum(s > red.rtol * s[0])) if s[0] > 0 else 0
    out["n_poses"] = int(m)
    return out


def _v_index(F, G) -> float:
    try:
        L = np.linalg.cholesky(F)
    except np.linalg.LinAlgError:
        return 0.0
    X = np.linalg.solve(L, np.linalg.solve(L, G).T)  # L⁻¹ (L⁻¹ G)ᵀ: trace = trace(F⁻¹ G)
    return 1.0 / math.sqrt(float(np.trace(X)))


def _index_from_eigenvalues(lam, m, index):
    """Index value from eigenvalues ``lam (..., L)`` of information matrices, batched (index checked by the callers)."""
    lam = np.clip(lam, 0.0, None)
    s = np.sqrt(lam)
    s_min, s_max = s.min(axis=-1), s.max(axis=-1)
    formulas = {"O1": lambda: np.exp(0.5 * np.mean(np.log(lam), axis=-1)) / np.sqrt(m), "O2": lambda: s_min / s_max,
                "O3": lambda: s_min, "O4": lambda: s_min**2 / s_max,
                "O5": lambda: np.where(s_min > 0, 1.0 / np.sum(1.0 / s, axis=-1), 0.0),
                "A": lambda: np.where(s_min > 0, 1.0 / np.sqrt(np.sum(1.0 / lam, axis=-1)), 0.0)}
    with np.errstate(divide="ignore", invalid="ignore"):
        return formulas[index]()


def index_value(F, m: int, index: str, G=None) -> float:
    """Index of an information matrix ``F (L, L)`` for ``m`` poses (brute force, by eigenvalues)."""
    _check_index(index)
    if index == "V":
        return _v_index(F, G)
    return float(_index_from_eigenvalues(np.linalg.eigvalsh(F), m, index))


def _check_index(index):
    if index not in CRITERIA:
        raise ValueError(f"unknown observability index {index!r}; choose one of {', '.join(CRITERIA)}")


_CHUNK = 1024


def candidate_scores(F, blocks, m_new: int, index: str, *, sign: float = 1.0, G=None) -> np.ndarray:
    """Index of ``F + sign · A_cᵀ A_c`` for every block ``A_c``, vectorised over candidates.

    Parameters
    ----------
    F : ndarray, shape (L, L)
        Current information matrix (positive definite for O1, ``A``, ``V``).
    blocks : ndarray, shape (M, 3, L)
        Reduced per-pose Jacobian blocks.
    m_new : int
        Number of poses after the update (``m`` of O1).
    index : str
        One of :data:`CRITERIA`; for O1 the value returned is ``log O1`` (same order).
    sign : {+1, -1}
        Add (+1) or remove (−1) the block.
    G : ndarray, shape (L, L), optional
        Reference information, for ``V``.

    Returns
    -------
    ndarray, shape (M,)
        ``-inf`` where the update leaves ``F`` not positive definite (O1, A, V).
    """
    _check_index(index)
    A = np.asarray(blocks, dtype=float)
    M, _, L = A.shape
    out = np.empty(M)
    if index in ("O1", "A", "V"):
        try:
            chol = np.linalg.cholesky(F)
        except np.linalg.LinAlgError:
            raise ValueError("information matrix is not positive definite (add a ridge)") from None
        logdet = 2.0 * np.sum(np.log(np.diag(chol)))
        # A L⁻ᵀ for all candidates: one L × L solve for L⁻¹, then a matmul (not 3M right-hand sides).
        Linv = np.linalg.solve(chol, np.eye(L))
        W = A @ Linv.T
        S = np.eye(3) + sign * np.einsum("kia,kja->kij", W, W)  # I + s A F⁻¹ Aᵀ
        if index == "O1":
            sgn, ld = np.linalg.slogdet(S)
            with np.errstate(invalid="ignore"):
                val = (logdet + ld) / (2 * L) - 0.5 * math.log(m_new)
            return np.where(sgn > 0, val, -np.inf)
        # Woodbury: (F + s AᵀA)⁻¹ = F⁻¹ − s F⁻¹Aᵀ S⁻¹ A F⁻¹.  With U = A F⁻¹ = W L⁻¹:
        # trace(H (F + s AᵀA)⁻¹) = trace(H F⁻¹) − s trace(S⁻¹ U H Uᵀ),  H = I (A) or G (V).
        H = np.eye(L) if index == "A" else np.asarray(G, dtype=float)
        Finv = Linv.T @ Linv
        base = float(np.trace(H @ Finv))
        U = A @ Finv  # (M, 3, L)
        UHU = np.einsum("kia,ab,kjb->kij", U, H, U)
        sgn = np.linalg.slogdet(S)[0]
        ok = sgn > 0
        corr = np.zeros(M)
        if ok.any():
            corr[ok] = np.einsum("kii->k", np.linalg.solve(S[ok], UHU[ok]))
        total = base - sign * corr
        with np.errstate(divide="ignore", invalid="ignore"):
            val = 1.0 / np.sqrt(total)
        return np.where(ok & (total > 0), val, -np.inf)
    for start in range(0, M, _CHUNK):
        a = A[start:start + _CHUNK]
        lam = np.linalg.eigvalsh(F + sign * np.einsum("kia,kib->kab", a, a))
        out[start:start + _CHUNK] = _index_from_eigenvalues(lam, m_new, index)
    return out


@dataclass(frozen=True, eq=False)
class PoseSelection:
    """Result of :func:`select_poses`.

    Attributes
    ----------
    indices : ndarray of int, shape (n,)
        Selected rows of the candidate array, in the order they entered.
    objective : float
        The index of the selected set (no ridge), as :func:`observability_indices` computes it.
    index, method : str
    history : dict
        ``"greedy"`` (objective after each step, nan during the ridge start), ``"exchange"``.
    reduction : Reduction
        Scaling and identifiable subspace used (from the candidate pool).
    """

    indices: np.ndarray
    objective: float
    index: str
    method: str
    history: dict = field(default_factory=dict)
    reduction: Reduction | None = None

    @property
    def n_exchanges(self) -> int:
        return len(self.history.get("exchange", ()))


def select_poses(robot, candidates_q, n: int, *, index: str = "O1", method: str = "greedy",
                 rng: np.random.Generator, identify=("dh",), deviations=None, scale=None,
                 rtol: float = identifiability.DEFAULT_RTOL, max_exchanges: int | None = None,
                 tol: float = 1e-12) -> PoseSelection:
    """Pick the ``n`` most informative poses from a pool of valid candidates.

    Parameters
    ----------
    robot : Robot or str
        Nominal arm.
    candidates_q : array_like, shape (M, n_joints)
        Valid candidate configurations [rad, mm] (:func:`kincal.simulation.random_configurations`).
    n : int
        Number of poses to select (``n ≤ M``; distinct poses).
    index : {"O1", "O2", "O3", "O4", "O5", "A", "V"}
        Criterion maximised (module notes).
    method : {"greedy", "exchange"}
        Greedy only, or greedy then DETMAX-style exchange.
    rng : numpy.random.Generator
        Breaks ties (candidates are visited in a random order).
    identify : sequence of str
        Parameter groups (:class:`~kincal.model.error_model.CalibrationModel`).
    deviations : array_like, shape (p,), optional
        Linearisation point (default nominal).
    scale, rtol
        Of the :func:`reduction` built from the whole pool.
    max_exchanges : int, optional
        Cap on accepted exchanges (default ``10 n``).
    tol : float
        Minimum relative gain for an exchange to be accepted.

    Returns
    -------
    PoseSelection
    """
    q = np.atleast_2d(np.asarray(candidates_q, dtype=float))
    model = CalibrationModel(robot, q, identify=identify)
    J = model.jacobian(deviations)
    red = reduction(J, model.names, scale=scale, rtol=rtol)
    return select_from_blocks(red.apply(J), n, index=index, method=method, rng=rng, reduction_=red,
                              max_exchanges=max_exchanges, tol=tol)


def select_from_blocks(blocks, n: int, *, index: str = "O1", method: str = "greedy", rng: np.random.Generator,
                       reduction_: Reduction | None = None, G=None, max_exchanges: int | None = None,
                       tol: float = 1e-12) -> PoseSelection:
    """:func:`select_poses` on reduced blocks ``(M, 3, L)``; ``G`` (for ``V``) defaults to the
    reduction's reference information, else the pool's mean block information."""
    _check_index(index)
    if method not in ("greedy", "exchange"):
        raise ValueError(f"method must be 'greedy' or 'exchange', got {method!r}")
    if not isinstance(rng, np.random.Generator):
        raise TypeError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
    A = np.asarray(blocks, dtype=float)
    if A.ndim != 3 or A.shape[1] != 3:
        raise ValueError(f"blocks must have shape (M, 3, L), got {A.shape}")
    M, _, L = A.shape
    n = int(n)
    if not 1 <= n <= M:
        raise ValueError(f"cannot select {n} poses from {M} candidates")
    info_blocks = np.einsum("kia,kib->kab", A, A)  # (M, L, L)
    if G is None:
        G = reduction_.reference_information if reduction_ is not None else info_blocks.mean(axis=0)
    ridge = 1e-9 * float(np.trace(info_blocks.mean(axis=0))) / L
    order = rng.permutation(M)  # ties go to the earliest in this random order
    A, info_blocks = A[order], info_blocks[order]
    selected = np.zeros(M, bool)
    chosen: list[int] = []
    F = np.zeros((L, L))
    greedy_history = []
    n_min = math.ceil(L / 3)

    def full_rank(F):
        lam = np.linalg.eigvalsh(F)
        return lam[0] > 1e3 * ridge

    for step in range(n):
        m_new = step + 1
        start_phase = step < n_min or not full_rank(F)
        if start_phase:
            scores = candidate_scores(F + ridge * np.eye(L), A, m_new, "O1")
        else:
            scores = candidate_scores(F, A, m_new, index, G=G)
        scores[selected] = -np.inf
        best = int(np.argmax(scores))
        chosen.append(best)
        selected[best] = True
        F = F + info_blocks[best]
        greedy_history.append(np.nan if start_phase else index_value(F, m_new, index, G))

    exchange_history = []
    if method == "exchange" and n < M:
        current = index_value(F, n, index, G)
        limit = 10 * n if max_exchanges is None else int(max_exchanges)
        while len(exchange_history) < limit:
            if not full_rank(F):
                break
            add_scores = candidate_scores(F, A, n + 1, index, G=G)
            add_scores[selected] = -np.inf
            c = int(np.argmax(add_scores))
            F_plus = F + info_blocks[c]
            members = np.array(chosen + [c])
            remove_scores = candidate_scores(F_plus, A[members], n, index, sign=-1.0, G=G)
            j = int(np.argmax(remove_scores))
            if j == n:  # removing the pose just added: no exchange improves the set
                break
            F_new = F_plus - info_blocks[members[j]]
            new = index_value(F_new, n, index, G)
            if not new > current * (1 + tol) + 0.0:
                break
            selected[members[j]] = False
            selected[c] = True
            chosen[j] = c
            F, current = F_new, new
            exchange_history.append(current)
    objective = index_value(F, n, index, G)
    indices = order[np.array(chosen)]
    return PoseSelection(indices=indices, objective=objective, index=index, method=method,
                         history={"greedy": np.array(greedy_history), "exchange": np.array(exchange_history)},
                         reduction=reduction_)


def design_comparison(pool_jacobian, validation_jacobian, n: int, *, rng: np.random.Generator, n_random: int = 20,
                      method: str = "exchange", noise_std: float = 0.01, criteria=CRITERIA, names=None) -> list[dict]:
    """Every index and the noise floor of random ``n``-pose sets and of sets selected by each criterion.

    Parameters
    ----------
    pool_jacobian : array_like, shape (M, 3, p)
        Identification Jacobian (III.7) of the candidate pool.
    validation_jacobian : array_like, shape (Mv, 3, p)
    n : int
        Poses per set.
    rng : numpy.random.Generator
    n_random : int
        Random sets drawn (one row each, ``design="random"``).
    method : {"greedy", "exchange"}
    noise_std : float
        σ per axis [mm] of the floor.
    criteria : sequence of str
        Criteria to select by (one row each, ``design="selected by <criterion>"``).

    Returns
    -------
    list of dict
        ``design``, the indices of :data:`CRITERIA` (all on the pool's
        reduction, so comparable), ``floor_mm`` (``rms_vs_truth``).
    """
    J = np.asarray(pool_jacobian, dtype=float)
    red = reduction(J, names)
    blocks = red.apply(J)
    R = noise_std**2 * np.eye(3)

    def row(design, idx):
        values = observability_indices(J[idx], reduction_=red)
        out = {"design": design, **{k: values[k] for k in CRITERIA}}
        out["floor_mm"] = noise_floor(J[idx], validation_jacobian, R)["rms_vs_truth"] if values["rank"] == red.rank \
            else float("inf")
        return out

    rows = [row("random", rng.choice(J.shape[0], n, replace=False)) for _ in range(n_random)]
    for criterion in criteria:
        sel = select_from_blocks(blocks, n, index=criterion, method=method, rng=rng, reduction_=red)
        rows.append(row(f"selected by {criterion}", sel.indices))
    return rows
