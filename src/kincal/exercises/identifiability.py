"""Chapter 5 exercises, their reference solutions and checkers: the null direction of a Jacobian,
greedy D-optimal pose selection.

Test inputs: the RS10N's identification Jacobian (III.7) at random poses, and random Jacobians
with a planted null direction and columns in mixed units.
"""

from __future__ import annotations

import numpy as np

from kincal.exercises.checking import Case, CheckResult, Mistake, check, compare, random_configurations
from kincal.exercises.registry import exercise
from kincal.model.kinematics import identification_jacobian
from kincal.formats.robots import rs10n

__all__ = ["check_greedy_d_optimal", "check_null_direction", "greedy_d_optimal", "null_direction"]


# --------------------------------------------------------------- reference solutions


def null_direction(J):
    """The unidentifiable direction of an identification Jacobian with one null direction.

    Parameters
    ----------
    J : ndarray, shape (M, 3, p)
        Identification Jacobian (III.7) at M poses [mm/mm, mm/rad], of rank p - 1.

    Returns
    -------
    x : ndarray, shape (p,)
        Unit vector with J x = 0 (either sign): a change of the deviations
        along x moves no measured point.
    """
    p = J.shape[-1]
    _, _, vt = np.linalg.svd(J.reshape(-1, p))  # rows of vt: right singular vectors, descending
    return vt[-1]


def greedy_d_optimal(blocks, n, ridge):
    """Greedy D-optimal choice of n poses among N candidates.

    Parameters
    ----------
    blocks : ndarray, shape (N, 3, L)
        Per-pose identification Jacobians A_c of the candidate poses
        (column-scaled, identifiable coordinates).
    n : int
        Number of poses to choose, 1 <= n <= N.
    ridge : float
        δ > 0: the information starts at F = δ I, so that log det F is
        finite before the poses determine every direction.

    Returns
    -------
    selected : ndarray of int, shape (n,)
        Candidate indexes in the order they were picked. Each step picks the
        candidate not yet selected that maximises log det(F + A_cᵀ A_c), then
        adds its information: F ← F + A_cᵀ A_c.
    """
    L = blocks.shape[-1]
    info = np.einsum("kia,kib->kab", blocks, blocks)  # A_cᵀ A_c, (N, L, L)
    F = ridge * np.eye(L)
    selected = []
    for _ in range(n):
        _, logdet = np.linalg.slogdet(F + info)  # every candidate at once
        logdet[selected] = -np.inf  # each pose at most once
        best = int(np.argmax(logdet))
        selected.append(best)
        F = F + info[best]
    return np.array(selected)


# --------------------------------------------------------------- checkers


def _rs10n_jacobian(rng, m: int) -> np.ndarray:
    robot = rs10n()
    return identification_jacobian(robot, random_configurations(robot, rng, m))


def _planted(rng, m: int, p: int, n_nonzero: int) -> np.ndarray:
    """(m, 3, p) Jacobian of rank p − 1 whose null direction mixes ``n_nonzero`` parameters; columns in mm or rad."""
    n = np.zeros(p)
    support = rng.choice(p, size=n_nonzero, replace=False)
    n[support] = rng.normal(size=n_nonzero)
    n /= np.linalg.norm(n)
    units = np.where(rng.random(p) < 0.5, 1.0, 1000.0)  # mm/mm columns and mm/rad columns
    G = rng.normal(size=(3 * m, p)) * units
    return (G @ (np.eye(p) - np.outer(n, n))).reshape(m, 3, p)


def _null_cases(seed: int) -> list[Case]:
    rng = np.random.default_rng(seed)
    return [
        Case((_rs10n_jacobian(rng, 12),), label="RS10N, 12 random poses, 24 DH deviations"),
        Case((_rs10n_jacobian(rng, 40),), label="RS10N, 40 random poses"),
        Case((_planted(rng, 2, 5, 2),), label=f"random 6x5 Jacobian, planted null direction, seed {seed}"),
        Case((_planted(rng, 5, 9, 3),), label=f"random, 9 parameters in mm and rad, seed {seed}"),
        Case((_planted(rng, 10, 14, 4),), label=f"random, 14 parameters in mm and rad, seed {seed}"),
    ]


def _up_to_sign(got, expected, *, rtol=1e-6, atol=1e-7):
    """True if ``got`` equals ``expected`` or ``-expected``."""
    try:
        return compare(got, expected, rtol=rtol, atol=atol) is None or compare(got, -expected, rtol=rtol, atol=atol) is None
    except Exception:
        return False


def _accept_null_direction(got, expected, case):
    (J,) = case.args
    p = J.shape[-1]
    A = J.reshape(-1, p)
    if _up_to_sign(got, expected):
        return None
    U, _, Vt = np.linalg.svd(A)
    recognised = [
        (Vt[0], "largest singular vector",
         "You returned the first right singular vector: the direction the measurements determine *best*. "
         "numpy sorts singular values in descending order; the null direction is the last row, vt[-1]."),
        (Vt[:, -1], "a column of Vt instead of a row",
         "np.linalg.svd returns Vᵀ (vt), whose *rows* are the right singular vectors; you took a column, vt[:, -1]. "
         "Take the last row, vt[-1]."),
    ]
    for vector, name, message in recognised:
        if _up_to_sign(got, vector):
            return "mistake", message, name
    diff = compare(got, expected, rtol=1e-6, atol=1e-7)
    if diff.kind in ("shape", "type", "none", "nan"):
        hint = ""
        if diff.kind == "shape":
            hint = (f" The result is one coefficient per parameter, shape ({p},). Stack the poses first, "
                    f"J.reshape(-1, p) is ({A.shape[0]}, {p}); the left singular vectors U (length 3M) are not it.")
        return diff.kind, diff.message + hint, ""
    x = np.asarray(got, dtype=float)
    norm = float(np.linalg.norm(x))
    if norm > 0 and np.linalg.norm(A @ x) <= 1e-6 * np.linalg.norm(A, 2) * norm:
        return ("value", f"Your vector satisfies J x = 0 but its length is {norm:.6g}: return the unit vector "
                         "x / np.linalg.norm(x).", "not of unit length")
    if norm == 0:
        return "value", "You returned the zero vector: J 0 = 0 trivially; the exercise asks for a unit vector.", "zero vector"
    residual = float(np.linalg.norm(A @ x) / (np.linalg.norm(A, 2) * norm))
    return ("value", f"J x is not zero for your x: |J x| / (|J| |x|) = {residual:.3g}. The null direction is the right "
                     "singular vector of the smallest singular value of the stacked Jacobian. "
                     f"(Compared up to sign with the expected vector: {diff.message})", "")


@exercise("ex-ident-null-direction", 5, "null_direction", "The direction no measurement can see")
def check_null_direction(student_function, *, seed: int = 0) -> CheckResult:
    """Check ``null_direction(J) -> x (p,)``, unit vector with J x = 0, either sign."""
    return check(student_function, null_direction, _null_cases(seed), name="null_direction",
                 accept=_accept_null_direction)


def _rs10n_blocks(rng, m: int) -> np.ndarray:
    """Per-pose RS10N Jacobians with d3 dropped (identifiable), columns scaled to 1 mm RMS per unit."""
    robot = rs10n()
    J = _rs10n_jacobian(rng, m)
    keep = [k for k, name in enumerate(robot.parameter_names) if name != "d3"]
    J = J[..., keep]
    return J * (np.sqrt(m) / np.linalg.norm(J.reshape(-1, J.shape[-1]), axis=0))


def _greedy_cases(seed: int) -> list[Case]:
    rng = np.random.default_rng(seed)
    cases = [Case((rng.normal(size=(40, 3, 6)), 8, 1e-6), label=f"40 random candidates, L = 6, choose 8, seed {seed}")]
    blocks = rng.normal(size=(30, 3, 9)) * rng.uniform(0.2, 1.0, size=(1, 1, 9))
    best = int(np.argmax(np.einsum("kij,kij->k", blocks, blocks)))
    copies = blocks[best] + 1e-3 * rng.normal(size=(4, 3, 9))  # near-copies of the strongest pose
    cases.append(Case((np.concatenate([blocks, copies]), 6, 1e-3),
                      label="30 candidates + 4 near-copies of the strongest one, L = 9, choose 6"))
    cases.append(Case((rng.normal(size=(25, 3, 4)) * [1.0, 1.0, 0.05, 3.0], 5, 1e-6),
                      label="25 candidates, one direction weakly seen, choose 5"))
    cases.append(Case((_rs10n_blocks(rng, 120), 12, 1e-6), label="RS10N, 120 candidate poses, 23 parameters, choose 12"))
    cases.append(Case((rng.normal(size=(5, 3, 3)), 5, 1e-6), label="choose all 5 of 5 candidates"))
    return cases


def _greedy(blocks, n, ridge, *, score, exclude=True, pick=np.argmax):
    info = np.einsum("kia,kib->kab", blocks, blocks)
    F = ridge * np.eye(blocks.shape[-1])
    chosen = []
    for _ in range(n):
        values = score(F, info).astype(float)
        if exclude:
            values[chosen] = -np.inf if pick is np.argmax else np.inf
        best = int(pick(values))
        chosen.append(best)
        F = F + info[best]
    return np.array(chosen)


def _logdet(F, info):
    return np.linalg.slogdet(F + info)[1]


@exercise("ex-ident-greedy-d-optimal", 5, "greedy_d_optimal", "Choosing informative poses: a greedy D-optimal design")
def check_greedy_d_optimal(student_function, *, seed: int = 0) -> CheckResult:
    """Check ``greedy_d_optimal(blocks, n, ridge) -> indexes (n,)`` against the greedy log-det rule."""
    mistakes = [
        Mistake(lambda blocks, n, ridge: np.argsort(-_logdet(ridge * np.eye(blocks.shape[-1]), np.einsum(
                    "kia,kib->kab", blocks, blocks)), kind="stable")[:n],
                "You scored every candidate once, against the start information δI, and took the n best. A greedy "
                "design re-scores the candidates after each pick, against the information F already collected — "
                "otherwise it picks near-copies of the same strong pose, which add little once one of them is in.",
                name="scored once, F never updated"),
        Mistake(lambda blocks, n, ridge: _greedy(blocks, n, ridge, score=lambda F, info: np.trace(F + info, axis1=1, axis2=2)),
                "You maximised the trace of F + AᵀA (the sum of squared entries of the Jacobian) instead of its "
                "determinant. The trace rewards large Jacobians whatever their direction; the determinant rewards "
                "information in directions that are still poorly known.", name="trace instead of determinant"),
        Mistake(lambda blocks, n, ridge: _greedy(blocks, n, ridge, score=_logdet, exclude=False),
                "Your selection picks the same candidate more than once: exclude the poses already selected "
                "(set their score to -inf) before taking the argmax.", name="same pose selected twice"),
        Mistake(lambda blocks, n, ridge: _greedy(blocks, n, ridge, score=_logdet, pick=np.argmin),
                "You picked the candidate that *minimises* log det(F + AᵀA): the least informative pose. Use argmax.",
                name="argmin instead of argmax"),
        Mistake(lambda blocks, n, ridge: np.sort(greedy_d_optimal(blocks, n, ridge)),
                "You chose the right poses but returned them sorted: return them in the order they were picked "
                "(the first ones are the most informative, which is what a shorter campaign would keep).",
                name="sorted instead of pick order"),
    ]
    hints = {"type": "Return integer indexes, e.g. np.array(selected) with selected a list of Python ints."}
    return check(student_function, greedy_d_optimal, _greedy_cases(seed), name="greedy_d_optimal",
                 mistakes=mistakes, hints=hints)
