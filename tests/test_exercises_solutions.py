"""The reference solutions against independent implementations (filterpy, the package, closed forms)."""

from __future__ import annotations

from types import SimpleNamespace
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from kincal.exercises import EXERCISES
from kincal.model.kinematics import forward_kinematics, joint_frames, smr_positions
from kincal.model.robot import Robot
from kincal.formats.robots import rs10n

#: The reference solutions, by function name.
s = SimpleNamespace(**{name: exercise.solution for name, exercise in EXERCISES.items()})

filterpy_kalman = pytest.importorskip("filterpy.kalman")


def spd(rng, n, scale=1.0):
    A = rng.normal(size=(n, n))
    return scale * (A @ A.T / n + 0.5 * np.eye(n))


def test_craig_link_equals_one_link_forward_kinematics():
    rng = np.random.default_rng(11)
    for _ in range(5):
        alpha, theta = rng.uniform(-np.pi, np.pi, 2)
        a, d = rng.uniform(-500, 500, 2)
        robot = Robot(name="one link", convention="modified", dh=[[alpha, a, d, 0.0]], joint_types=("R",),
                      joint_limits=[[-np.pi, np.pi]])
        np.testing.assert_allclose(s.craig_link_transform(alpha, a, theta, d), forward_kinematics(robot, [theta])[0],
                                   atol=1e-10)
        standard = robot.replace(convention="standard")
        np.testing.assert_allclose(s.standard_dh_transform(theta, d, a, alpha),
                                   forward_kinematics(standard, [theta])[0], atol=1e-10)


def test_jacobian_columns_equal_finite_differences():
    rng = np.random.default_rng(12)
    robot = rs10n()
    q = rng.uniform(robot.joint_limits[:, 0], robot.joint_limits[:, 1], size=(4, 6))
    frames, p = joint_frames(robot, q), smr_positions(robot, q)
    h = 1e-6
    for i in range(1, 7):
        dtheta, dd = s.jacobian_columns(frames, p, i)
        for column, offset in ((dtheta, 18), (dd, 12)):
            x = np.zeros(24)
            x[offset + i - 1] = h
            fd = (smr_positions(robot, q, x) - smr_positions(robot, q, -x)) / (2 * h)
            np.testing.assert_allclose(column, fd, atol=1e-5)


@pytest.mark.parametrize("n, m", [(1, 1), (3, 2), (6, 3)])
def test_kalman_solutions_equal_filterpy(n, m):
    rng = np.random.default_rng(13 + n)
    x, P, H, R = rng.normal(size=n), spd(rng, n), rng.normal(size=(m, n)), spd(rng, m, 0.1)
    z = rng.normal(size=m)
    kf = filterpy_kalman.KalmanFilter(dim_x=n, dim_z=m)
    kf.x, kf.P, kf.H, kf.R = x.copy(), P.copy(), H.copy(), R.copy()
    kf.update(z)  # filterpy's update uses the Joseph form
    np.testing.assert_allclose(s.kalman_gain(P, H, R), kf.K, rtol=1e-10)
    x_new, P_new = s.ekf_update(x, P, z, H @ x, H, R)
    np.testing.assert_allclose(x_new, kf.x, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(P_new, kf.P, rtol=1e-10, atol=1e-12)


def test_ekf_update_equals_filterpy_ekf_with_a_nonlinear_prediction():
    rng = np.random.default_rng(14)
    n, m = 4, 3
    x, P, H, R = rng.normal(size=n), spd(rng, n), rng.normal(size=(m, n)), spd(rng, m, 0.1)
    hx = H @ x + np.sin(x[:m])
    z = hx + rng.normal(size=m)
    ekf = filterpy_kalman.ExtendedKalmanFilter(dim_x=n, dim_z=m)
    ekf.x, ekf.P, ekf.R = x.copy(), P.copy(), R.copy()
    ekf.update(z, HJacobian=lambda _x: H, Hx=lambda _x: hx)
    x_new, P_new = s.ekf_update(x, P, z, hx, H, R)
    np.testing.assert_allclose(x_new, ekf.x, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(P_new, ekf.P, rtol=1e-10, atol=1e-12)


def test_joseph_equals_short_form_at_the_optimal_gain_only():
    rng = np.random.default_rng(15)
    P, H, R = spd(rng, 5), rng.normal(size=(2, 5)), spd(rng, 2, 0.1)
    K = s.kalman_gain(P, H, R)
    short = (np.eye(5) - K @ H) @ P
    np.testing.assert_allclose(s.joseph_update(P, K, H, R), short, atol=1e-12)
    assert not np.allclose(s.joseph_update(P, 0.5 * K, H, R), (np.eye(5) - 0.5 * K @ H) @ P, atol=1e-6)
    assert np.linalg.eigvalsh(s.joseph_update(P, 3.0 * K, H, R)).min() > 0


@pytest.mark.parametrize("L, alpha, beta, kappa", [(1, 1.0, 2.0, 0.0), (4, 0.5, 2.0, 1.0), (24, 1.0, 2.0, -21.0),
                                                   (7, 1e-3, 2.0, 0.0)])
def test_ukf_weights_equal_filterpy(L, alpha, beta, kappa):
    points = filterpy_kalman.MerweScaledSigmaPoints(L, alpha=alpha, beta=beta, kappa=kappa)
    Wm, Wc = s.ukf_weights(L, alpha, beta, kappa)
    np.testing.assert_allclose(Wm, points.Wm, rtol=1e-12)
    np.testing.assert_allclose(Wc, points.Wc, rtol=1e-12)
    assert np.isclose(Wm.sum(), 1.0)


def test_kalman_solutions_equal_the_package_kalman_module():
    kalman = pytest.importorskip("kincal.kalman")
    rng = np.random.default_rng(16)
    x, P, H, R = rng.normal(size=5), spd(rng, 5), rng.normal(size=(3, 5)), spd(rng, 3, 0.1)
    hx, z = rng.normal(size=3), rng.normal(size=3)
    update = kalman.kf_update(x, P, z, H, R, hx=hx)
    x_new, P_new = s.ekf_update(x, P, z, hx, H, R)
    np.testing.assert_allclose(s.kalman_gain(P, H, R), update.K, rtol=1e-10)
    np.testing.assert_allclose(x_new, update.x, rtol=1e-10)
    np.testing.assert_allclose(P_new, update.P, rtol=1e-10, atol=1e-14)
    weights = kalman.unscented_weights(24, 1.0, 2.0, -21.0)
    Wm, Wc = s.ukf_weights(24, 1.0, 2.0, -21.0)
    np.testing.assert_allclose(Wm, weights.mean)
    np.testing.assert_allclose(Wc, weights.covariance)


@settings(max_examples=50, deadline=None)
@given(n=st.integers(1, 60), seed=st.integers(0, 2**32 - 1), u=st.floats(0.0, 1.0, exclude_max=True))
def test_systematic_resample_copies_floor_or_ceil_of_n_w(n, seed, u):
    w = np.random.default_rng(seed).dirichlet(np.ones(n))
    idx = s.systematic_resample(w, u)
    assert idx.shape == (n,) and idx.dtype.kind == "i" and np.all(np.diff(idx) >= 0)
    counts = np.bincount(idx, minlength=n)
    assert np.all(counts >= np.floor(n * w) - 1e-9) and np.all(counts <= np.ceil(n * w) + 1e-9)


def test_ess_from_log_weights_closed_forms():
    assert s.ess_from_log_weights(np.zeros(7)) == pytest.approx(7.0)
    assert s.ess_from_log_weights(np.array([0.0, -np.inf, -np.inf])) == pytest.approx(1.0)
    # two weights p, 1 - p: ESS = 1 / (p² + (1 - p)²), independent of a common shift
    p = 0.2
    lw = np.log([p, 1 - p]) - 1e5
    assert s.ess_from_log_weights(lw) == pytest.approx(1.0 / (p**2 + (1 - p) ** 2))


def test_next_temperature_hits_the_target_ess():
    rng = np.random.default_rng(17)
    ell = -0.5 * np.sum((5.0 * rng.normal(size=(300, 3))) ** 2, axis=1)
    lam = s.next_temperature(ell, 0.2, 0.5)
    assert 0.2 < lam < 1.0
    assert s.ess_from_log_weights((lam - 0.2) * ell) / 300 == pytest.approx(0.5, abs=1e-6)
    assert s.next_temperature(1e-6 * ell, 0.0, 0.5) == 1.0


def test_delta_e_statistics_against_a_loop():
    rng = np.random.default_rng(18)
    predicted, measured = rng.normal(size=(25, 3)) * 100, rng.normal(size=(25, 3)) * 100
    e = [float(np.sqrt(sum((a - b) ** 2 for a, b in zip(p, m)))) for p, m in zip(predicted, measured)]
    stats = s.delta_e_statistics(predicted, measured)
    assert stats["mean"] == pytest.approx(np.mean(e)) and stats["max"] == pytest.approx(max(e))
    assert stats["rms"] == pytest.approx(np.sqrt(np.mean(np.square(e)))) and stats["std"] == pytest.approx(np.std(e))
    metrics = pytest.importorskip("kincal.analysis.metrics")
    reference = metrics.error_statistics(metrics.delta_e(predicted, measured))
    for key in ("mean", "rms", "max", "std"):
        assert stats[key] == pytest.approx(reference[key])


def test_noise_floor_closed_form_when_validating_on_the_identification_poses():
    # Jv = J and R = σ² I: trace(Σ J C Jᵀ) = σ² trace(C Σ JᵀJ / σ²) · σ² = σ² p, so floor = σ sqrt(p / M).
    rng = np.random.default_rng(19)
    M, p, sigma = 30, 7, 0.02
    J = rng.normal(0, 50, size=(M, 3, p))
    ratio = s.noise_floor_ratio(0.1, J, J, sigma**2 * np.eye(3))
    assert ratio == pytest.approx(0.1 / (sigma * np.sqrt(p / M)), rel=1e-10)


def test_noise_floor_equals_the_package_metrics():
    metrics = pytest.importorskip("kincal.analysis.metrics")
    rng = np.random.default_rng(20)
    J, Jv = rng.normal(0, 50, size=(20, 3, 6)), rng.normal(0, 50, size=(12, 3, 6))
    R = spd(rng, 3, 1e-4)
    floor = metrics.noise_floor(J, Jv, R)["rms_vs_truth"]
    assert s.noise_floor_ratio(0.05, J, Jv, R) == pytest.approx(0.05 / floor, rel=1e-8)


def test_noise_floor_matches_monte_carlo_least_squares():
    # The floor is the RMS prediction error of weighted least squares under Gaussian noise.
    rng = np.random.default_rng(21)
    M, Mv, p = 25, 15, 5
    J, Jv = rng.normal(0, 10, size=(M, 3, p)), rng.normal(0, 10, size=(Mv, 3, p))
    sigma = 0.05
    A = J.reshape(-1, p)
    trials = 4000
    noise = rng.normal(0, sigma, size=(trials, 3 * M))
    errors = np.linalg.lstsq(A, noise.T, rcond=None)[0].T  # estimate − truth, (trials, p)
    predicted = np.einsum("kip,tp->tki", Jv, errors)
    observed = np.sqrt(np.mean(np.sum(predicted**2, axis=-1)))
    assert s.noise_floor_ratio(observed, J, Jv, sigma**2 * np.eye(3)) == pytest.approx(1.0, abs=0.05)


# --------------------------------------------------------------- chapters 5, 6 and the real arm


def test_null_direction_is_the_package_null_space_d2_minus_d3():
    from kincal.analysis.identifiability import analyse
    from kincal.model.kinematics import identification_jacobian

    rng = np.random.default_rng(22)
    robot = rs10n()
    q = rng.uniform(robot.joint_limits[:, 0], robot.joint_limits[:, 1], size=(15, 6))
    J = identification_jacobian(robot, q)
    x = s.null_direction(J)
    info = analyse(J, robot.parameter_names)
    assert info.deficiency == 1 and info.null_directions() == ["d2 - d3"]
    null = info.null_space[0] / np.linalg.norm(info.null_space[0])
    assert abs(x @ null) == pytest.approx(1.0, abs=1e-9)
    names = robot.parameter_names
    assert abs(x[names.index("d2")]) == pytest.approx(2**-0.5, abs=1e-9)
    assert x[names.index("d2")] == pytest.approx(-x[names.index("d3")], abs=1e-9)
    np.testing.assert_allclose(J.reshape(-1, 24) @ x, 0.0, atol=1e-9)


def test_greedy_d_optimal_equals_a_determinant_lemma_implementation():
    from kincal.analysis.observability import candidate_scores

    rng = np.random.default_rng(23)
    blocks = rng.normal(size=(60, 3, 7)) * rng.uniform(0.1, 1.0, 7)
    ridge, n = 1e-6, 10
    F, chosen = ridge * np.eye(7), []
    for step in range(n):
        scores = candidate_scores(F, blocks, step + 1, "O1")  # log O1: same order as log det(F + AᵀA)
        scores[chosen] = -np.inf
        chosen.append(int(np.argmax(scores)))
        F = F + blocks[chosen[-1]].T @ blocks[chosen[-1]]
    np.testing.assert_array_equal(s.greedy_d_optimal(blocks, n, ridge), chosen)
    # each pick maximises the determinant over the remaining candidates
    first = s.greedy_d_optimal(blocks, 1, ridge)[0]
    dets = [np.linalg.det(ridge * np.eye(7) + b.T @ b) for b in blocks]
    assert first == int(np.argmax(dets))


def test_sign_test_equals_scipy_binomtest():
    from scipy.stats import binomtest

    rng = np.random.default_rng(24)
    for n in (1, 5, 13, 40):
        a, b = np.round(rng.lognormal(size=n), 1), np.round(rng.lognormal(size=n), 1)
        n_lower, n_decided, p = s.sign_test(a, b)
        assert n_lower == int(np.sum(a < b)) and n_decided == int(np.sum(a != b))
        expected = binomtest(n_lower, n_decided, 0.5, alternative="greater").pvalue if n_decided else 1.0
        assert p == pytest.approx(expected, rel=1e-12)
    assert s.sign_test(np.ones(4), np.ones(4)) == (0, 0, 1.0)


def test_bootstrap_interval_equals_the_study_claims_compare():
    from kincal.study.claims import compare

    rng = np.random.default_rng(25)
    for n, n_boot, seed in ((6, 500, 0), (11, 2000, 3), (40, 1000, 7)):
        a, b = rng.lognormal(-4, 0.5, n), rng.lognormal(-4, 0.5, n)
        assert s.bootstrap_ratio_interval(a, b, n_boot, seed) == pytest.approx(compare(a, b, n_boot=n_boot, seed=seed)["ci"],
                                                                            rel=1e-12)
    low, high = s.bootstrap_ratio_interval(np.full(9, 2.0), np.ones(9), 200, 0)
    assert low == pytest.approx(2.0) and high == pytest.approx(2.0)


def test_register_base_recovers_a_known_transform_and_equals_the_package():
    from kincal.analysis.registration import register_points

    rng = np.random.default_rng(26)
    Q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    R = Q * np.sign(np.linalg.det(Q))
    t = np.array([2500.0, -400.0, 120.0])
    for base in (rng.uniform(-900, 900, (20, 3)), np.column_stack([rng.uniform(-900, 900, (7, 2)), np.zeros(7)])):
        tracker = base @ R.T + t
        T = s.register_base(base, tracker)
        np.testing.assert_allclose(T[:3, :3], R, atol=1e-10)
        np.testing.assert_allclose(T[:3, 3], t, atol=1e-7)
        np.testing.assert_allclose(T[3], [0, 0, 0, 1])
        noisy = tracker + rng.normal(0, 0.05, tracker.shape)
        np.testing.assert_allclose(s.register_base(base, noisy), register_points(base, noisy), atol=1e-9)


def test_identifiable_mask_matches_the_package_selection():
    from kincal.analysis.identifiability import identifiable_subset
    from kincal.model.error_model import CalibrationModel

    rng = np.random.default_rng(27)
    robot = rs10n()
    q = rng.uniform(robot.joint_limits[:, 0], robot.joint_limits[:, 1], size=(25, 6))
    model = CalibrationModel(robot, q, identify=("base", "smr", "dh"))
    J = model.jacobian()
    keep = s.identifiable_mask(J, 1e-9)
    subset = identifiable_subset(J, model.names)
    assert keep.sum() == subset.rank == 26  # 33 candidates, 7 dependent combinations (book: own_arm)
    kept = J.reshape(-1, 33)[:, keep]
    kept = kept / np.linalg.norm(kept, axis=0)
    sv = np.linalg.svd(kept, compute_uv=False)
    assert sv[-1] > 1e-6 * sv[0]  # the kept columns are independent


def test_calibration_alarms_on_hand_made_errors():
    ok = s.calibration_alarms(np.full(5, 1.0), np.full(5, 0.02), np.full(5, 0.02), 0.015)
    assert ok == {"worse": False, "above_floor": False, "overfit": False, "outliers": False}
    spiky = np.r_[np.full(49, 0.01), 1.0]  # RMS 0.1428, max 1.0 > 4 x RMS
    alarms = s.calibration_alarms(np.full(50, 0.05), spiky, np.full(50, 0.01), 0.01)
    assert alarms == {"worse": True, "above_floor": True, "overfit": True, "outliers": True}


def test_real_arm_chain_on_the_shipped_ur5_campaign():
    """The numbers the real-arm exercise page quotes: ~3.8 mm registered, ~0.02 mm calibrated, no alarm."""
    from kincal.arm.workflow import calibrate_arm
    from kincal.formats.dataset import read_dataset
    from kincal.formats.robots import load_robot

    root = Path(__file__).resolve().parents[1] / "data" / "examples"
    robot = load_robot(root / "ur5.toml")
    ident = read_dataset(root / "ur5-tracker" / "identification.csv", robot, n_parameters=33)
    valid = read_dataset(root / "ur5-tracker" / "validation.csv", robot, n_parameters=0)
    T = s.register_base(smr_positions(robot, ident.joints), ident.positions)
    before = np.linalg.norm(smr_positions(robot, valid.joints) @ T[:3, :3].T + T[:3, 3] - valid.positions, axis=1)
    arm = calibrate_arm(robot, ident, method="lm", validation=valid, identify=("dh", "smr", "base"))
    after = np.linalg.norm(smr_positions(arm.calibrated, valid.joints) - valid.positions, axis=1)
    in_ident = np.linalg.norm(smr_positions(arm.calibrated, ident.joints) - ident.positions, axis=1)
    assert 3.0 < np.sqrt(np.mean(before**2)) < 4.5
    assert 0.015 < np.sqrt(np.mean(after**2)) < 0.03
    assert not any(s.calibration_alarms(before, after, in_ident, arm.noise_floor["rms_vs_measured_mm"]).values())


# --------------------------------------------------------------- chapter 3: the SMC sampler's independent moves


def test_independent_mh_log_acceptance_equals_the_smc_samplers_formula():
    from kincal.particles.cloud import Gaussian

    rng = np.random.default_rng(40)
    d, n = 5, 300
    proposal = Gaussian(rng.normal(size=d), spd(rng, d))
    x, candidate = rng.normal(size=(n, d)), proposal.sample(n, rng)
    lt_x, lt_c = -0.5 * np.sum(x**2, axis=1) - 1e4, -0.5 * np.sum(candidate**2, axis=1) - 1e4
    # kincal.particles.smc: accept when log u < log π(x') − log π(x) + log q(x) − log q(x')
    log_ratio = lt_c - lt_x + proposal.logpdf(x) - proposal.logpdf(candidate)
    got = s.independent_mh_log_acceptance(x, candidate, lt_x, lt_c, proposal.mean, proposal.cov)
    np.testing.assert_allclose(got, np.minimum(0.0, log_ratio), rtol=1e-10, atol=1e-10)
    assert np.all(got <= 0.0) and np.any(got < 0.0) and np.any(got == 0.0)


def test_independent_mh_chains_sample_the_target_and_the_random_walk_ratio_does_not():
    # 4000 parallel chains on a 2-D Gaussian target with an offset, wider Gaussian proposal.
    rng = np.random.default_rng(41)
    target_mean, target_cov = np.array([1.0, -2.0]), np.array([[1.0, 0.6], [0.6, 2.0]])
    mean, cov = np.array([0.5, -1.5]), 2.0 * target_cov
    precision = np.linalg.inv(target_cov)

    def log_target(z):
        r = z - target_mean
        return -0.5 * np.einsum("ni,ij,nj->n", r, precision, r)

    def run(log_acceptance):
        x = rng.multivariate_normal(mean, cov, size=4000)
        for _ in range(60):
            candidate = rng.multivariate_normal(mean, cov, size=len(x))
            accept = np.log(rng.random(len(x))) < log_acceptance(x, candidate, log_target(x), log_target(candidate),
                                                                 mean, cov)
            x[accept] = candidate[accept]
        return x

    x = run(s.independent_mh_log_acceptance)
    assert np.allclose(x.mean(axis=0), target_mean, atol=0.1)
    assert np.allclose(np.cov(x.T), target_cov, atol=0.15)
    # the random-walk ratio for an independent proposal samples π·q, visibly narrower
    wrong = run(lambda x, c, lx, lc, m, C: np.minimum(0.0, lc - lx))
    assert np.cov(wrong.T)[1, 1] < 0.8 * target_cov[1, 1]


# --------------------------------------------------------------- chapter 8: the shop floor


def test_dls_step_equals_scipy_lstsq_of_the_augmented_system():
    import scipy.linalg

    from kincal.arm.compensation import tool_frames

    robot = rs10n()
    rng = np.random.default_rng(42)
    q = rng.uniform(robot.joint_limits[:, 0], robot.joint_limits[:, 1], size=(7, 6))
    J = tool_frames(robot, q)[1][:, :3]
    e = rng.normal(0.0, 2.0, (7, 3))
    lam = rng.uniform(1.0, 300.0, 7)
    step = s.dls_step(J, e, lam)
    for k in range(7):  # min |J Δq − e|² + λ² |Δq|²  ⇔  lstsq of [J; λI] Δq = [e; 0]
        A = np.vstack([J[k], lam[k] * np.eye(6)])
        expected = scipy.linalg.lstsq(A, np.concatenate([e[k], np.zeros(6)]))[0]
        np.testing.assert_allclose(step[k], expected, rtol=1e-9, atol=1e-14)
    # the step has no component along the self-motions (null space of J): the minimum-norm step
    null = np.linalg.svd(J)[2][:, 3:]  # (7, 3, 6)
    assert np.max(np.abs(np.einsum("kij,kj->ki", null, step))) < 1e-12 * np.max(np.abs(step))
    # one float damping broadcasts
    np.testing.assert_allclose(s.dls_step(J, e, 50.0), s.dls_step(J, e, np.full(7, 50.0)))


def test_iterated_dls_steps_reach_the_target_like_solve_ik():
    from kincal.arm.compensation import solve_ik, tool_frames

    robot = rs10n()
    rng = np.random.default_rng(43)
    low, high = robot.joint_limits.T
    q_true = rng.uniform(0.8 * low, 0.8 * high, size=(10, 6))
    target = tool_frames(robot, q_true)[0][:, :3, 3]
    q = q_true + rng.normal(0.0, 0.05, q_true.shape)
    for _ in range(30):
        tool, jac = tool_frames(robot, q)
        q = q + s.dls_step(jac[:, :3], target - tool[:, :3, 3], 1e-3)
    reached = tool_frames(robot, q)[0][:, :3, 3]
    assert np.max(np.linalg.norm(reached - target, axis=1)) < 1e-8
    reference = solve_ik(robot, target, q_true + rng.normal(0.0, 0.05, q_true.shape))
    assert np.all(reference.converged) and np.max(reference.position_residual) < 1e-6


def test_predicted_rms_equals_the_planner_prediction():
    from kincal.model.error_model import CalibrationModel
    from kincal.arm.planning import predicted_error

    robot = rs10n()
    rng = np.random.default_rng(44)
    low, high = robot.joint_limits.T
    q, qv = rng.uniform(low, high, (30, 6)), rng.uniform(low, high, (20, 6))
    groups = ("dh", "smr", "base")
    got = s.predicted_rms(CalibrationModel(robot, q, identify=groups).jacobian(),
                          CalibrationModel(robot, qv, identify=groups).jacobian(), 0.01)
    assert got == pytest.approx(predicted_error(robot, q, qv, identify=groups, noise="gaussian:0.01")
                                ["rms_vs_truth_mm"], rel=1e-9)


def test_predicted_rms_matches_monte_carlo_minimum_norm_least_squares_on_a_rank_deficient_jacobian():
    # RS10N DH table: rank 23 of 24. The null direction moves no point, so the minimum-norm
    # least-squares estimate predicts the validation positions with exactly the predicted RMS.
    from kincal.model.kinematics import identification_jacobian

    robot = rs10n()
    rng = np.random.default_rng(45)
    low, high = robot.joint_limits.T
    J = identification_jacobian(robot, rng.uniform(low, high, (25, 6)))
    Jv = identification_jacobian(robot, rng.uniform(low, high, (15, 6)))
    sigma, trials = 0.01, 4000
    noise = rng.normal(0.0, sigma, (trials, J.shape[0] * 3))
    errors = np.linalg.lstsq(J.reshape(-1, 24), noise.T, rcond=1e-10)[0].T  # (trials, 24)
    observed = np.sqrt(np.mean(np.sum(np.einsum("kip,tp->tki", Jv, errors) ** 2, axis=-1)))
    assert s.predicted_rms(J, Jv, sigma) == pytest.approx(observed, rel=0.03)
    # at the identification poses: σ sqrt(rank / M) (the trace of the hat matrix)
    assert s.predicted_rms(J, J, sigma) == pytest.approx(sigma * np.sqrt(23 / 25), rel=1e-8)


def test_corrected_target_equals_kincal_compensate():
    from kincal.arm.compensation import compensate, tool_frames
    from kincal.formats.robots import load_robot

    rng = np.random.default_rng(46)
    for name in ("rs10n", "ur5"):
        robot = load_robot(name)
        units = np.array(robot.parameter_units)
        deviations = np.where(units == "rad", rng.normal(0, 1e-3, robot.n_parameters),
                              rng.normal(0, 0.5, robot.n_parameters))
        low, high = robot.joint_limits.T
        q_nominal = rng.uniform(0.6 * low, 0.6 * high, (8, robot.n_joints))
        target = tool_frames(robot, q_nominal)[0][:, :3, 3]
        q, corrected = s.corrected_target(name, deviations, target, q_nominal)
        reference = compensate(robot.with_deviations(deviations), robot, target, q_nominal=q_nominal)
        ok = reference.ok
        assert ok.sum() >= 6
        # both are (nearly) minimum-change solutions from q_nominal: same joints, same corrected targets
        np.testing.assert_allclose(q[ok], reference.q_calibrated[ok], atol=1e-7)
        np.testing.assert_allclose(corrected[ok], reference.corrected_world[ok, :3, 3], atol=1e-6)
        # sending the corrected target to the nominal controller lands the calibrated arm on the target
        landed = tool_frames(robot.with_deviations(deviations), q)[0][:, :3, 3]
        assert np.max(np.linalg.norm(landed - target, axis=1)) < 1e-8
        assert np.min(np.linalg.norm(corrected - target, axis=1)) > 0.1  # a real correction, millimetres
