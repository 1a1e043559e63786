"""Exercises on calibrating a real arm, their reference solutions and checkers: base registration,
the identifiable set, the alarms.

References: :func:`kincal.analysis.registration.register_points` for the base frame; for the
identifiable set any answer that keeps rank-many parameters with independent columns (of the
column-scaled Jacobian); the alarm rules are the exercise's own, independent of ``kincal calibrate``'s.
"""

from __future__ import annotations

import numpy as np

from kincal.exercises.checking import Case, CheckResult, Mistake, check, compare, random_configurations
from kincal.exercises.registry import exercise
from kincal.analysis.identifiability import format_combination
from kincal.model.error_model import CalibrationModel
from kincal.analysis.registration import register_points
from kincal.formats.robots import load_robot, rs10n
from kincal.model.transforms import invert_transform

__all__ = ["calibration_alarms", "check_calibration_alarms", "check_identifiable_mask", "check_register_base",
           "identifiable_mask", "register_base"]


# --------------------------------------------------------------- reference solutions


def register_base(base_points, tracker_points):
    """Where is the robot base in the tracker frame? Rigid registration (Kabsch, Horn).

    Parameters
    ----------
    base_points : ndarray, shape (M, 3)
        Nominal SMR positions in the robot base frame [mm], M >= 3, not collinear.
    tracker_points : ndarray, shape (M, 3)
        The same SMR positions measured by the tracker, in its frame [mm].

    Returns
    -------
    tracker_T_base : ndarray, shape (4, 4)
        The rotation R (det R = +1) and translation t minimising
        Σ_k ‖R base_k + t - tracker_k‖², as a homogeneous transform.
    """
    mean_a, mean_b = base_points.mean(axis=0), tracker_points.mean(axis=0)
    H = (base_points - mean_a).T @ (tracker_points - mean_b)  # 3x3 cross-covariance
    U, _, Vt = np.linalg.svd(H)
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(Vt.T @ U.T))])  # a rotation, not a reflection
    R = Vt.T @ D @ U.T
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = mean_b - R @ mean_a
    return T


def identifiable_mask(J, rtol):
    """A minimal identifiable parameter set, by QR with column pivoting.

    Parameters
    ----------
    J : ndarray, shape (M, 3, p)
        Identification Jacobian (III.7) [mm/mm, mm/rad].
    rtol : float
        Rank tolerance: singular values s_i > rtol * s_max of the
        column-scaled stacked Jacobian count.

    Returns
    -------
    keep : ndarray of bool, shape (p,)
        True for the parameters to identify: as many as the rank, and their
        columns independent. Scale each column to unit norm first (mm and
        rad are not comparable), then keep the first `rank` pivots of
        scipy.linalg.qr(Js, pivoting=True).
    """
    import scipy.linalg

    Js = J.reshape(-1, J.shape[-1])
    Js = Js / np.linalg.norm(Js, axis=0)
    s = np.linalg.svd(Js, compute_uv=False)
    rank = int(np.sum(s > rtol * s[0]))
    _, _, pivots = scipy.linalg.qr(Js, mode="economic", pivoting=True)
    keep = np.zeros(J.shape[-1], dtype=bool)
    keep[pivots[:rank]] = True
    return keep


def calibration_alarms(delta_e_before, delta_e_after, delta_e_identification, floor_rms):
    """The alarms of a calibration report, by the rules of the exercise.

    Parameters
    ----------
    delta_e_before : ndarray, shape (Mv,)
        Validation position errors Δe of the start model [mm].
    delta_e_after : ndarray, shape (Mv,)
        Validation position errors of the calibrated model [mm].
    delta_e_identification : ndarray, shape (M,)
        Errors of the calibrated model at the identification poses [mm].
    floor_rms : float
        Noise floor of the validation RMS [mm].

    Returns
    -------
    alarms : dict of bool
        With RMS(e) = sqrt(mean(e²)) and strict inequalities:
        "worse": RMS(after) > RMS(before);
        "above_floor": RMS(after) > 2 floor_rms;
        "overfit": RMS(after) > 1.5 RMS(identification);
        "outliers": max(after) > 4 RMS(after).
    """
    def rms(e):
        return np.sqrt(np.mean(np.square(e)))

    after = rms(delta_e_after)
    return {
        "worse": bool(after > rms(delta_e_before)),
        "above_floor": bool(after > 2.0 * floor_rms),
        "overfit": bool(after > 1.5 * rms(delta_e_identification)),
        "outliers": bool(np.max(delta_e_after) > 4.0 * after),
    }


# --------------------------------------------------------------- checkers


def _random_rotation(rng) -> np.ndarray:
    Q, R = np.linalg.qr(rng.normal(size=(3, 3)))
    Q = Q * np.sign(np.diag(R))
    return Q if np.linalg.det(Q) > 0 else -Q


def _registration_cases(seed: int) -> list[Case]:
    rng = np.random.default_rng(seed)
    cases = []

    def add(base, label, noise=0.0, rotation=None):
        R = _random_rotation(rng) if rotation is None else rotation
        t = rng.uniform(-3000.0, 3000.0, 3)
        tracker = base @ R.T + t + rng.normal(0.0, noise, base.shape) if noise else base @ R.T + t
        cases.append(Case((base, tracker), label=label))

    add(rng.uniform(-1000, 1000, (3, 3)), "3 points, no noise: the minimum")
    add(rng.uniform(-1000, 1000, (10, 3)), f"10 points, tracker noise 0.01 mm, seed {seed}", noise=0.01)
    flat = np.column_stack([rng.uniform(-800, 800, (8, 2)), np.full(8, 400.0)])
    add(flat, "8 coplanar points (all SMR positions at the same height), no noise")
    add(np.column_stack([rng.uniform(-800, 800, (12, 2)), np.full(12, -200.0)]), "12 coplanar points, noise 0.02 mm",
        noise=0.02)
    add(rng.uniform(-1000, 1000, (6, 3)), "6 points, a rotation of 180° about z",
        rotation=np.diag([-1.0, -1.0, 1.0]))
    ur5 = load_robot("ur5")
    base = CalibrationModel(ur5, random_configurations(ur5, rng, 30)).positions(np.zeros(4 * ur5.n_joints))
    add(base, "UR5, nominal SMR positions at 30 random poses, tracker noise 0.01 mm", noise=0.01)
    return cases


def _kabsch_variant(a, b, *, centre=True, fix=True, transpose=False):
    """Kabsch's transform with one of its steps wrong, t = mean(b) − R mean(a): the mistakes of check_register_base."""
    ma, mb = (a.mean(axis=0), b.mean(axis=0))
    U, _, Vt = np.linalg.svd(((a - ma).T @ (b - mb)) if centre else a.T @ b)
    R = Vt.T @ np.diag([1, 1, np.sign(np.linalg.det(Vt.T @ U.T)) if fix else 1]) @ U.T
    T = np.eye(4)
    T[:3, :3] = R.T if transpose else R
    T[:3, 3] = mb - T[:3, :3] @ ma
    return T


@exercise("ex-arm-register-base", 7, "register_base", "Where is the robot? Registering the base frame")
def check_register_base(student_function, *, seed: int = 0) -> CheckResult:
    """Check ``register_base(base_points, tracker_points) -> tracker_T_base (4, 4)`` against Kabsch/Horn."""

    def translation_of_means(a, b):
        T = register_points(a, b)
        T[:3, 3] = b.mean(axis=0) - a.mean(axis=0)
        return T

    mistakes = [
        Mistake(lambda a, b: _kabsch_variant(a, b, fix=False),
                "Your matrix V Uᵀ is a reflection (det = −1) on this case, not a rotation. When the points are "
                "(nearly) coplanar the SVD can return one; multiply by diag(1, 1, sign(det(V Uᵀ))) between V and Uᵀ "
                "(Kabsch's correction).", name="no reflection fix (det = -1)"),
        Mistake(lambda a, b: invert_transform(register_points(a, b)),
                "You returned base_T_tracker, the inverse: the exercise asks for tracker_T_base, which maps base "
                "coordinates to tracker coordinates (tracker ≈ R base + t).", name="inverse transform"),
        Mistake(lambda a, b: _kabsch_variant(a, b, transpose=True),
                "Your rotation is the transpose of the right one: with H = Σ (a_k − ā)(b_k − b̄)ᵀ = U S Vᵀ the rotation "
                "taking a to b is R = V Uᵀ, not U Vᵀ.", name="rotation transposed (U Vᵀ)"),
        Mistake(lambda a, b: _kabsch_variant(a, b, centre=False),
                "You formed the cross-covariance of the raw points. Subtract the centroids first: the rotation is "
                "estimated from the points' spread about their centres.", name="centroids not subtracted"),
        Mistake(translation_of_means,
                "The rotation is right but the translation is not: t = b̄ − R ā, the centroid of the base points "
                "rotated before subtracting.", name="t = mean(b) - mean(a)"),
    ]

    def proper(T, case):
        R = np.asarray(T, dtype=float)[:3, :3]
        if not np.isclose(np.linalg.det(R), 1.0, atol=1e-6):
            return f"det of your rotation is {np.linalg.det(R):.6g}; a rotation has det = +1."
        return None

    hints = {"shape": "Return the 4x4 homogeneous transform: R in [:3, :3], t in [:3, 3], bottom row [0, 0, 0, 1]."}
    return check(student_function, register_points, _registration_cases(seed), rtol=1e-7,
                 atol=1e-6, name="register_base", mistakes=mistakes, validate=proper, hints=hints,
                 parameter_names=("base_points", "tracker_points"))


# --------------------------------------------------------------------------- identifiable set


def _scaled_rank(A, rtol):
    A = A / np.linalg.norm(A, axis=0)
    s = np.linalg.svd(A, compute_uv=False)
    return int(np.sum(s > rtol * s[0])), A


def _mask_cases(seed: int):
    rng = np.random.default_rng(seed)
    out = []  # (case, parameter names)
    rs, ur5, groups = rs10n(), load_robot("ur5"), ("base", "smr", "dh")
    for arm, m, identify, label in ((rs, 15, ("dh",), "RS10N, 15 random poses, 24 DH deviations"),
                                    (rs, 20, groups, "RS10N, 20 random poses, base frame, SMR offset and DH table, "
                                                     "33 parameters"),
                                    (ur5, 25, groups, "UR5 (standard DH), 25 random poses, base + SMR + DH")):
        model = CalibrationModel(arm, random_configurations(arm, rng, m), identify=identify)
        out.append((Case((model.jacobian(), 1e-9), label=label), model.names))
    # Independent columns in wildly different units: only a scaled rank sees them all.
    G = rng.normal(size=(24, 7)) * np.array([1e-7, 1.0, 1e6, 1.0, 1e-3, 1e4, 1.0])
    G[:, 3] = 2.0 * G[:, 1] - 1e-6 * G[:, 2]  # one dependency
    out.append((Case((G.reshape(8, 3, 7), 1e-9), label=f"random, 7 parameters in units from 1e-7 to 1e6, one "
                                                       f"dependency, seed {seed}"), tuple(f"x{k}" for k in range(7))))
    # rtol is the caller's: one near-dependency (scaled singular value about 1e-5 of the largest) kept at
    # rtol = 1e-8, dropped at rtol = 1e-3, so an answer that ignores rtol fails one of the two.
    H = rng.normal(size=(30, 6))
    H[:, 5] = H[:, 0] + 1e-5 * np.linalg.norm(H[:, 0]) * rng.normal(size=30) / np.sqrt(30)
    out += [(Case((H.reshape(10, 3, 6), rtol), label=f"random, 6 parameters, one near-dependency, rtol = {rtol:g}, "
                                                    f"seed {seed}"), tuple(f"y{k}" for k in range(6))) for rtol in (1e-8, 1e-3)]
    return [case for case, _ in out], {case.label: names for case, names in out}


@exercise("ex-arm-identifiable-set", 7, "identifiable_mask", "Which parameters can be identified? Pivoted QR")
def check_identifiable_mask(student_function, *, seed: int = 0) -> CheckResult:
    """Check ``identifiable_mask(J, rtol) -> keep (p,) bool``: rank-many parameters, independent columns."""
    cases, names_of = _mask_cases(seed)

    def accept(got, expected, case):
        J, rtol = case.args
        p = J.shape[-1]
        names = names_of[case.label]
        diff = compare(got, expected)
        if diff is None:
            return None
        arr = np.asarray(got) if got is not None and not isinstance(got, (str, dict)) else None
        if arr is None or arr.dtype.kind not in "biu":
            return diff.kind, diff.message, ""
        if arr.shape != (p,):
            return ("shape", f"Your result has shape {arr.shape}; return a boolean mask of shape ({p},), one entry per "
                             "parameter — not the kept indexes: keep = np.zeros(p, bool); keep[pivots[:rank]] = True.", "")
        if arr.dtype.kind != "b":
            if not np.isin(arr, (0, 1)).all():
                return "type", "Return a boolean mask (True = keep), not indexes or counts.", ""
            arr = arr.astype(bool)
        A = J.reshape(-1, p)
        rank, As = _scaled_rank(A, rtol)
        k = int(arr.sum())
        if k != rank:
            raw = np.linalg.svd(A, compute_uv=False)
            raw_rank = int(np.sum(raw > rtol * raw[0]))
            if k == raw_rank and raw_rank != rank:
                return ("mistake", f"You kept {k} parameters, the rank of the *unscaled* Jacobian; scaled to unit "
                                   f"columns its rank is {rank}. Columns in mm/mm and mm/rad (or any mixed units) "
                                   "differ by orders of magnitude: scale each column to unit norm before the SVD and "
                                   "the QR.", "columns not scaled")
            if k == p - rank:
                return ("mistake", f"You kept {k} parameters: the number of *dependent* ones. Keep the first rank = "
                                   f"{rank} pivots, drop the others.", "kept the dropped set")
            return ("value", f"You kept {k} parameters, but the column-scaled Jacobian has rank {rank}: keep exactly "
                             f"{rank} (numerical rank: singular values above rtol · s_max).", "wrong number kept")
        kept = As[:, arr]
        s = np.linalg.svd(kept, compute_uv=False)
        if s[-1] <= rtol * s[0]:
            _, _, vt = np.linalg.svd(kept)
            combination = format_combination(vt[-1] / vt[-1][np.argmax(np.abs(vt[-1]))],
                                             [n for n, keep in zip(names, arr) if keep], threshold=1e-3)
            return ("mistake", f"You kept {k} parameters, the right number, but their columns are dependent: "
                               f"{combination} moves no measured point, so these parameters cannot all be "
                               "identified. Keep the pivots of a QR with column pivoting (scipy.linalg.qr(Js, "
                               "pivoting=True)), which skips a column the kept ones already explain.",
                    "dependent parameters kept")
        return None

    return check(student_function, identifiable_mask, cases, name="identifiable_mask", accept=accept)


# --------------------------------------------------------------------------- alarms


def _rayleigh(rng, n, rms):
    """n position errors Δe [mm] with the given RMS (3-D Gaussian errors)."""
    e = np.linalg.norm(rng.normal(size=(n, 3)), axis=1)
    return e * rms / np.sqrt(np.mean(e**2))


def _alarm_cases(seed: int) -> list[Case]:
    rng = np.random.default_rng(seed)
    good = (_rayleigh(rng, 50, 1.2), _rayleigh(rng, 50, 0.021), _rayleigh(rng, 60, 0.019), 0.016)
    worse = (_rayleigh(rng, 40, 0.3), _rayleigh(rng, 40, 0.45), _rayleigh(rng, 60, 0.4), 0.02)
    model_error = (_rayleigh(rng, 50, 1.0), _rayleigh(rng, 50, 0.08), _rayleigh(rng, 60, 0.075), 0.015)
    overfit = (_rayleigh(rng, 30, 0.9), _rayleigh(rng, 30, 0.05), _rayleigh(rng, 9, 0.012), 0.04)
    outlier_after = _rayleigh(rng, 50, 0.02)
    outlier_after[17] = 0.3  # a loose nest on one pose
    outliers = (_rayleigh(rng, 50, 1.1), outlier_after, _rayleigh(rng, 60, 0.02), 0.02)
    # mean below twice the floor but the RMS above it: the rule is on the RMS
    spread = np.array([0.005] * 9 + [0.1])
    mean_vs_rms = (_rayleigh(rng, 10, 0.5), spread, spread.copy(), 0.01)
    exact = (np.full(4, 0.5), np.full(4, 0.5), np.full(4, 0.5), 0.25)  # equalities: strict rules give no alarm
    return [Case(good, label="a good calibration"), Case(worse, label="calibration made things worse"),
            Case(model_error, label="a model error: far above the floor"),
            Case(overfit, label="9 identification poses: overfitting"),
            Case(outliers, label="one validation pose 15x off"),
            Case(mean_vs_rms, label="mean below, RMS above twice the floor"),
            Case(exact, label="every ratio exactly at its threshold")]


@exercise("ex-arm-alarms", 7, "calibration_alarms", "Reading the alarms of a calibration report")
def check_calibration_alarms(student_function, *, seed: int = 0) -> CheckResult:
    """Check ``calibration_alarms(delta_e_before, delta_e_after, delta_e_identification, floor_rms) -> dict of bool``."""

    def variant(level=np.sqrt, strict=True, outlier_reference=None, overfit_reversed=False):
        def alarms(before, after, ident, floor):
            def rms(e):
                return level(np.mean(np.square(e))) if level is np.sqrt else np.mean(e)

            gt = (lambda x, y: x > y) if strict else (lambda x, y: x >= y)
            a = rms(after)
            ref = a if outlier_reference is None else outlier_reference(after)
            return {"worse": bool(gt(a, rms(before))), "above_floor": bool(gt(a, 2.0 * floor)),
                    "overfit": bool(gt(rms(ident), 1.5 * a) if overfit_reversed else gt(a, 1.5 * rms(ident))),
                    "outliers": bool(gt(np.max(after), 4.0 * ref))}
        return alarms

    mistakes = [
        Mistake(variant(level=None), "Your rules use the mean of Δe; the report's rules are on the RMS, "
                                     "sqrt(mean(Δe²)), which large errors weigh more.", name="mean instead of RMS"),
        Mistake(variant(strict=False), "An alarm fires when a ratio is *above* its threshold (strict >): at exactly "
                                       "twice the floor, no alarm.", name=">= instead of >"),
        Mistake(variant(outlier_reference=np.mean), "The outlier rule compares the largest error with 4 × the RMS of "
                                                    "the validation errors, not with their mean.",
                name="outliers against the mean"),
        Mistake(variant(overfit_reversed=True), "Overfitting shows as a validation RMS much *larger* than the "
                                                "identification RMS (the model fits its own poses, not new ones): "
                                                "RMS(after) > 1.5 · RMS(identification).", name="overfit rule reversed"),
    ]
    hints = {"type": "Return a dict {'worse': bool, 'above_floor': bool, 'overfit': bool, 'outliers': bool}."}
    return check(student_function, calibration_alarms, _alarm_cases(seed), name="calibration_alarms",
                 mistakes=mistakes, hints=hints)
