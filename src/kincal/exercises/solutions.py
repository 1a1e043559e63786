"""Reference solutions of the course exercises, written the way a student would.

Each function has the signature its exercise asks for (the function name is
the contract) and is the code shown in the book's solution dropdowns (a test
keeps the two identical).  The checkers compare students' functions with
independent implementations from the package where one exists
(:func:`kincal.model.transforms.link_transform`,
:func:`kincal.model.kinematics.identification_jacobian`,
:mod:`kincal.particles`); otherwise with these solutions, which the tests
cross-check against filterpy and the package.

A solution that needs another kincal module imports it inside the function: each is
shown, and run, alone.

Units: mm and rad.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = [
    "bootstrap_ratio_interval",
    "calibration_alarms",
    "corrected_target",
    "craig_link_transform",
    "dls_step",
    "independent_mh_log_acceptance",
    "predicted_rms",
    "greedy_d_optimal",
    "identifiable_mask",
    "null_direction",
    "register_base",
    "sign_test",
    "delta_e_statistics",
    "ekf_update",
    "ess_from_log_weights",
    "jacobian_columns",
    "joseph_update",
    "kalman_gain",
    "next_temperature",
    "noise_floor_ratio",
    "standard_dh_transform",
    "systematic_resample",
    "ukf_weights",
]


# --------------------------------------------------------------- chapter 1


def craig_link_transform(alpha, a, theta, d):
    """Modified (Craig) DH link transform (III.1): RotX(α) TransX(a) RotZ(θ) TransZ(d).

    Parameters
    ----------
    alpha : float
        Link twist α_{i-1} [rad].
    a : float
        Link length a_{i-1} [mm].
    theta : float
        Joint angle θ_i [rad].
    d : float
        Link offset d_i [mm].

    Returns
    -------
    T : ndarray, shape (4, 4)
        Transform from frame i-1 to frame i [mm].
    """
    ca, sa = np.cos(alpha), np.sin(alpha)
    ct, st = np.cos(theta), np.sin(theta)
    return np.array([
        [ct, -st, 0.0, a],
        [st * ca, ct * ca, -sa, -sa * d],
        [st * sa, ct * sa, ca, ca * d],
        [0.0, 0.0, 0.0, 1.0],
    ])


def standard_dh_transform(theta, d, a, alpha):
    """Standard (distal) DH link transform (I.3)/(I.4): RotZ(θ) TransZ(d) TransX(a) RotX(α).

    Parameters
    ----------
    theta : float
        Joint angle θ_i [rad].
    d : float
        Link offset d_i [mm].
    a : float
        Link length a_i [mm].
    alpha : float
        Link twist α_i [rad].

    Returns
    -------
    T : ndarray, shape (4, 4)
        Transform from frame i-1 to frame i [mm].
    """
    ca, sa = np.cos(alpha), np.sin(alpha)
    ct, st = np.cos(theta), np.sin(theta)
    return np.array([
        [ct, -st * ca, st * sa, a * ct],
        [st, ct * ca, -ct * sa, a * st],
        [0.0, sa, ca, d],
        [0.0, 0.0, 0.0, 1.0],
    ])


def jacobian_columns(frames, p, i):
    """Columns Δθ_i and Δd_i of the identification Jacobian (III.7), modified DH.

    Parameters
    ----------
    frames : ndarray, shape (M, n + 1, 4, 4)
        World-to-frame transforms of every DH frame at M poses
        (:func:`kincal.model.kinematics.joint_frames`); ``frames[:, k]`` is frame k.
    p : ndarray, shape (M, 3)
        SMR positions at the same poses [mm].
    i : int
        Joint number, 1 … n.

    Returns
    -------
    dp_dtheta : ndarray, shape (M, 3)
        ∂p/∂θ_i [mm/rad].
    dp_dd : ndarray, shape (M, 3)
        ∂p/∂d_i [mm/mm].
    """
    z = frames[:, i, :3, 2]  # axis z_i of frame i, (M, 3)
    o = frames[:, i, :3, 3]  # origin of frame i, (M, 3)
    return np.cross(z, p - o), z.copy()


# --------------------------------------------------------------- chapter 2


def kalman_gain(P, H, R):
    """Kalman gain K = P Hᵀ (H P Hᵀ + R)⁻¹ (III.10), with a solve instead of an inverse.

    Parameters
    ----------
    P : ndarray, shape (n, n)
        Prior covariance (symmetric).
    H : ndarray, shape (m, n)
        Measurement matrix / Jacobian.
    R : ndarray, shape (m, m)
        Measurement-noise covariance.

    Returns
    -------
    K : ndarray, shape (n, m)
    """
    S = H @ P @ H.T + R
    # K S = P Hᵀ  ⇔  S Kᵀ = H P   (S and P are symmetric)
    return np.linalg.solve(S, H @ P).T


def joseph_update(P, K, H, R):
    """Joseph-form covariance update P⁺ = (I − K H) P (I − K H)ᵀ + K R Kᵀ, symmetrised.

    Valid for any gain K (the short form (III.12), (I − K H) P, only for the optimal one).

    Parameters
    ----------
    P : ndarray, shape (n, n)
    K : ndarray, shape (n, m)
    H : ndarray, shape (m, n)
    R : ndarray, shape (m, m)

    Returns
    -------
    P_new : ndarray, shape (n, n)
    """
    A = np.eye(P.shape[0]) - K @ H
    P_new = A @ P @ A.T + K @ R @ K.T
    return 0.5 * (P_new + P_new.T)


def ekf_update(x, P, z, hx, H, R):
    """One EKF measurement update (III.10)–(III.12), Joseph form.

    Parameters
    ----------
    x : ndarray, shape (n,)
        Prior mean.
    P : ndarray, shape (n, n)
        Prior covariance.
    z : ndarray, shape (m,)
        Measurement.
    hx : ndarray, shape (m,)
        Predicted measurement h(x) (not H x: (II.16) is misprinted).
    H : ndarray, shape (m, n)
        Jacobian of h at x.
    R : ndarray, shape (m, m)

    Returns
    -------
    x_new : ndarray, shape (n,)
    P_new : ndarray, shape (n, n)
    """
    K = kalman_gain(P, H, R)
    x_new = x + K @ (z - hx)
    P_new = joseph_update(P, K, H, R)
    return x_new, P_new


def ukf_weights(L, alpha, beta, kappa):
    """Weights of the scaled unscented transform (II.24)–(II.38).

    Parameters
    ----------
    L : int
        State dimension.
    alpha, beta, kappa : float
        Spread, prior-knowledge and secondary scaling parameters.

    Returns
    -------
    Wm : ndarray, shape (2L + 1,)
        Mean weights.
    Wc : ndarray, shape (2L + 1,)
        Covariance weights.
    """
    lam = alpha**2 * (L + kappa) - L
    Wm = np.full(2 * L + 1, 1.0 / (2.0 * (L + lam)))
    Wc = Wm.copy()
    Wm[0] = lam / (L + lam)
    Wc[0] = lam / (L + lam) + 1.0 - alpha**2 + beta
    return Wm, Wc


# --------------------------------------------------------------- chapter 3


def systematic_resample(weights, u):
    """Systematic resampling with the uniform draw given explicitly.

    Parameters
    ----------
    weights : ndarray, shape (N,)
        Normalised weights.
    u : float
        One uniform draw in [0, 1).

    Returns
    -------
    indexes : ndarray of int, shape (N,)
        Ancestor of each new particle: the i with
        cumsum(w)[i-1] <= (k + u)/N < cumsum(w)[i].
    """
    N = len(weights)
    positions = (np.arange(N) + u) / N
    cumulative = np.cumsum(weights)
    cumulative[-1] = 1.0  # guard against round-off
    indexes = np.searchsorted(cumulative, positions, side="right")
    # (N - 1 + u) / N rounds to 1.0 when u is within 2⁻⁵³ of 1: keep the last index in range.
    return np.minimum(indexes, N - 1)


def ess_from_log_weights(log_weights):
    """Effective sample size 1 / Σ w_i² from unnormalised log-weights.

    Parameters
    ----------
    log_weights : ndarray, shape (N,)
        Unnormalised log-weights (may be very negative, e.g. −1e5).

    Returns
    -------
    ess : float
        Between 1 and N.
    """
    lw = np.asarray(log_weights, dtype=float)
    w = np.exp(lw - lw.max())  # log-sum-exp trick: no underflow to 0/0
    w = w / w.sum()
    return float(1.0 / np.sum(w**2))


def next_temperature(log_likelihoods, current, target_ess_fraction):
    """Next temperature of adaptive tempering: bisection so that ESS / N = target.

    Parameters
    ----------
    log_likelihoods : ndarray, shape (N,)
        ℓ_i of equally weighted particles; going from λ to λ + δ multiplies
        weight i by exp(δ ℓ_i).
    current : float
        Current temperature λ in [0, 1).
    target_ess_fraction : float
        Wanted ESS / N in (0, 1).

    Returns
    -------
    lam : float
        1.0 if the whole remaining step keeps ESS / N ≥ target, else
        current + δ with ESS(δ) / N = target (δ to within 1e-12).
    """
    ell = np.asarray(log_likelihoods, dtype=float)
    N = ell.size

    def ess_fraction(delta):
        return ess_from_log_weights(delta * ell) / N

    if ess_fraction(1.0 - current) >= target_ess_fraction:
        return 1.0
    lo, hi = 0.0, 1.0 - current
    while hi - lo > 1e-12:
        mid = 0.5 * (lo + hi)
        if ess_fraction(mid) >= target_ess_fraction:
            lo = mid
        else:
            hi = mid
    return current + lo


def independent_mh_log_acceptance(x, candidate, log_target_x, log_target_candidate, mean, cov):
    """Log acceptance probability of an independent Metropolis–Hastings move, Gaussian proposal.

    The proposal q = N(mean, cov) (e.g. the Laplace approximation) does not depend on the
    current particle, so its density does not cancel:
    log α = min(0, log π(x') − log π(x) + log q(x) − log q(x')).

    Parameters
    ----------
    x : ndarray, shape (N, d)
        Current particles.
    candidate : ndarray, shape (N, d)
        Candidates x' drawn from q.
    log_target_x, log_target_candidate : ndarray, shape (N,)
        Unnormalised log target log π at x and x' (may be near −1e4, or −inf
        outside the support).
    mean : ndarray, shape (d,)
        Mean of the proposal.
    cov : ndarray, shape (d, d)
        Covariance of the proposal (positive definite).

    Returns
    -------
    log_alpha : ndarray, shape (N,)
        In [−inf, 0].
    """
    L = np.linalg.cholesky(cov)

    def log_q(points):  # Gaussian log-density up to its constant, which cancels in the ratio
        z = np.linalg.solve(L, (points - mean).T)  # (d, N)
        return -0.5 * np.sum(z**2, axis=0)

    log_ratio = log_target_candidate - log_target_x + log_q(x) - log_q(candidate)
    return np.minimum(0.0, log_ratio)


# --------------------------------------------------------------- chapter 4


def delta_e_statistics(predicted, measured):
    """Statistics of the position errors Δe (III.24).

    Parameters
    ----------
    predicted, measured : ndarray, shape (M, 3)
        Positions [mm].

    Returns
    -------
    stats : dict
        ``mean``, ``rms``, ``max``, ``std`` (ddof = 0) of
        Δe_k = sqrt(Δx² + Δy² + Δz²) [mm].
    """
    e = np.linalg.norm(predicted - measured, axis=-1)
    return {"mean": e.mean(), "rms": np.sqrt(np.mean(e**2)), "max": e.max(), "std": e.std()}


def noise_floor_ratio(observed_rms, J_ident, J_valid, R):
    """Observed validation RMS divided by the Cramér–Rao noise floor.

    Floor: sqrt(trace(Σ_k Jv_k C Jv_kᵀ) / Mv) with C = (Σ_k J_kᵀ R⁻¹ J_k)⁻¹.

    Parameters
    ----------
    observed_rms : float
        RMS of Δe at the validation poses, against the true positions [mm].
    J_ident : ndarray, shape (M, 3, p)
        Identification Jacobian at the identification poses (full column rank).
    J_valid : ndarray, shape (Mv, 3, p)
        Jacobian at the validation poses.
    R : ndarray, shape (3, 3)
        Measurement-noise covariance [mm²].

    Returns
    -------
    ratio : float
        1 for an efficient estimator; above 1 for a worse one.
    """
    p = J_ident.shape[-1]
    F = np.einsum("kip,kiq->pq", J_ident, np.linalg.solve(R, J_ident))  # Σ Jᵀ R⁻¹ J
    Jv = J_valid.reshape(-1, p)  # (3 Mv, p)
    mean_square = np.sum(Jv * np.linalg.solve(F, Jv.T).T) / J_valid.shape[0]
    return float(observed_rms / np.sqrt(mean_square))


# --------------------------------------------------------------- chapter 5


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


# --------------------------------------------------------------- chapter 6


def sign_test(a, b):
    """Exact one-sided sign test of "a is lower than b" on paired trials.

    Parameters
    ----------
    a, b : ndarray, shape (n,)
        Paired values of a metric where lower is better (e.g. the validation
        RMS [mm] of two methods on the same n simulated campaigns).

    Returns
    -------
    n_lower : int
        Pairs with a < b.
    n_decided : int
        Pairs with a != b (ties are dropped).
    p_value : float
        P(X >= n_lower) for X ~ Binomial(n_decided, 1/2); 1.0 when n_decided = 0.
    """
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    n_lower = int(np.sum(a < b))
    n_decided = int(np.sum(a != b))
    tail = sum(math.comb(n_decided, k) for k in range(n_lower, n_decided + 1))
    return n_lower, n_decided, tail / 2**n_decided


def bootstrap_ratio_interval(a, b, n_boot, seed):
    """Percentile bootstrap 95 % interval of the median ratio a/b over paired trials.

    Parameters
    ----------
    a, b : ndarray, shape (n,)
        Paired positive values (e.g. validation RMS [mm] of two methods).
    n_boot : int
        Number of bootstrap resamples.
    seed : int
        Seed: draw all the resampling indexes at once with
        np.random.default_rng(seed).integers(0, n, size=(n_boot, n)).

    Returns
    -------
    low, high : float
        exp of the 2.5 % and 97.5 % quantiles (np.quantile) of the medians
        of log(a/b) over the resamples (pairs drawn with replacement).
    """
    log_ratio = np.log(np.asarray(a, dtype=float) / np.asarray(b, dtype=float))
    n = log_ratio.size
    index = np.random.default_rng(seed).integers(0, n, size=(n_boot, n))
    medians = np.median(log_ratio[index], axis=1)  # one median per resample
    low, high = np.exp(np.quantile(medians, [0.025, 0.975]))
    return float(low), float(high)


# --------------------------------------------------------------- chapter 7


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


# --------------------------------------------------------------- chapter 8


def dls_step(J, error, damping):
    """One damped-least-squares (Levenberg–Marquardt) inverse-kinematics step, batched.

    Δq = Jᵀ (J Jᵀ + λ² I)⁻¹ e, which minimises ‖J Δq − e‖² + λ² ‖Δq‖².

    Parameters
    ----------
    J : ndarray, shape (M, 3, n)
        Position Jacobians d(tool point)/dq of M configurations [mm/rad].
    error : ndarray, shape (M, 3)
        Target minus current tool-point position [mm].
    damping : float or ndarray, shape (M,)
        Damping λ [mm/rad], one for all or one per configuration.

    Returns
    -------
    step : ndarray, shape (M, n)
        Joint change Δq [rad] to add to the configurations.
    """
    lam = np.broadcast_to(np.asarray(damping, dtype=float), (J.shape[0],))
    gram = J @ np.swapaxes(J, 1, 2) + (lam**2)[:, None, None] * np.eye(3)  # (M, 3, 3)
    y = np.linalg.solve(gram, error[..., None])  # (M, 3, 1)
    return (np.swapaxes(J, 1, 2) @ y)[..., 0]


def predicted_rms(J_id, J_val, sigma):
    """Predicted validation RMS error of a calibration (the noise floor), from Jacobians.

    sqrt(σ² trace(Σ_k Jv_k F⁺ Jv_kᵀ) / Mv), F = Σ_k J_kᵀ J_k, the pseudo-inverse
    F⁺ taken on the identifiable subspace (singular values of the stacked
    identification Jacobian above 1e-9 × the largest).

    Parameters
    ----------
    J_id : ndarray, shape (M, 3, p)
        Identification Jacobian at the M identification poses [mm per parameter unit].
    J_val : ndarray, shape (Mv, 3, p)
        Jacobian at the Mv validation poses.
    sigma : float
        Measurement noise per axis [mm] (independent, isotropic).

    Returns
    -------
    rms : float
        RMS over the validation poses of ‖predicted − true position‖ [mm]
        of a least-squares calibration.
    """
    p = J_id.shape[-1]
    _, s, Vt = np.linalg.svd(J_id.reshape(-1, p), full_matrices=False)
    r = int(np.sum(s > 1e-9 * s[0]))
    A = J_val.reshape(-1, p) @ (Vt[:r].T / s[:r])  # (3 Mv, r): trace(Jv F⁺ Jvᵀ) = |A|²
    return float(np.sqrt(sigma**2 * np.sum(A**2) / J_val.shape[0]))


def corrected_target(robot, deviations, target, q_nominal):
    """Joints reaching targets on the calibrated arm, and the target to send a nominal controller.

    Iterates dls_step (small damping) on the calibrated arm from the nominal
    solution; the corrected target is the nominal tool point at those joints.

    Parameters
    ----------
    robot : str
        Robot name ("rs10n", "ur5"): load_robot(robot) is the nominal arm.
    deviations : ndarray, shape (4 n,)
        DH deviations of the calibrated arm [rad, mm]: robot.with_deviations(deviations).
    target : ndarray, shape (M, 3)
        Tool-point targets in the base frame [mm].
    q_nominal : ndarray, shape (M, n)
        The nominal controller's solution: nominal tool point = target [rad].

    Returns
    -------
    q_calibrated : ndarray, shape (M, n)
        Joints putting the calibrated arm's tool point on the target [rad].
    corrected : ndarray, shape (M, 3)
        Nominal tool point at q_calibrated [mm]: what the controller must be sent.
    """
    from kincal.arm.compensation import tool_frames
    from kincal.formats.robots import load_robot

    nominal = load_robot(robot)
    calibrated = nominal.with_deviations(deviations)
    q = np.array(q_nominal, dtype=float)
    for _ in range(50):
        tool, jacobian = tool_frames(calibrated, q)
        error = target - tool[:, :3, 3]
        if np.max(np.abs(error)) < 1e-9:
            break
        q = q + dls_step(jacobian[:, :3], error, 1e-6)
    corrected = tool_frames(nominal, q)[0][:, :3, 3]
    return q, corrected

