"""The checkers' diagnoses: each typical mistake gets the message that names it."""

from __future__ import annotations

from types import SimpleNamespace
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from kincal.exercises import EXERCISES, Case, ExerciseFailure, Mistake, check
from kincal.exercises.checking import FACTOR_HINTS, compare
from kincal.exercises.dh import check_craig_link_transform, check_jacobian_columns, check_standard_dh_transform
from kincal.exercises.experiments import check_delta_e_statistics, check_noise_floor_ratio
from kincal.exercises.kalman import check_ekf_update, check_joseph_update, check_kalman_gain, check_ukf_weights
from kincal.exercises.particles import check_ess_from_log_weights, check_next_temperature, check_systematic_resample

#: The reference solutions, by function name.
s = SimpleNamespace(**{name: exercise.solution for name, exercise in EXERCISES.items()})


def failure(result, kind):
    assert not result.passed, "the mistake went unnoticed"
    assert result.kind == kind, f"expected a {kind!r} diagnosis, got {result.kind!r}:\n{result}"
    with pytest.raises(ExerciseFailure):
        result.assert_passes()
    return result.message


# ----------------------------------------------------------------- generic diagnoses


def test_exception_is_reported_with_the_inputs():
    def broken(alpha, a, theta, d):
        raise ValueError("oops")

    message = failure(check_craig_link_transform(broken), "exception")
    assert "raised ValueError: oops" in message
    assert "craig_link_transform(alpha=0, a=0, theta=0, d=0)" in message
    assert "To reproduce" in message


def test_missing_return():
    message = failure(check_craig_link_transform(lambda alpha, a, theta, d: None), "none")
    assert "forget a `return`" in message


def test_wrong_type():
    message = failure(check_ess_from_log_weights(lambda lw: "large"), "type")
    assert "is a str" in message and "expected numbers" in message
    not_callable = check_craig_link_transform(np.eye(4))
    assert not not_callable.passed and "without calling it" in not_callable.message


def test_wrong_shape_with_hint():
    message = failure(check_craig_link_transform(lambda *args: s.craig_link_transform(*args)[:3]), "shape")
    assert "shape (3, 4)" in message and "shape (4, 4) is expected" in message
    assert "bottom row [0, 0, 0, 1]" in message


def test_scalar_expected_but_array_returned():
    message = failure(check_ess_from_log_weights(lambda lw: np.array([s.ess_from_log_weights(lw)])), "shape")
    assert "single number" in message


def test_transpose_square_and_rectangular():
    message = failure(check_craig_link_transform(lambda *args: s.craig_link_transform(*args).T), "transpose")
    assert "transpose" in message
    message = failure(check_kalman_gain(lambda P, H, R: np.linalg.solve(H @ P @ H.T + R, H @ P)), "transpose")
    assert "shape (1, 2), but shape (2, 1) is expected" in message and "equals the transpose" in message


def test_nan_points_at_overflow():
    def naive(log_weights):
        w = np.exp(log_weights)
        w = w / w.sum()
        return 1.0 / np.sum(w**2)

    with np.errstate(all="ignore"):
        result = check_ess_from_log_weights(naive)
    message = failure(result, "nan")
    assert "nan" in message and "non-finite" in message
    assert "log domain" in message and "underflows" in message  # the case label says why
    assert result.n_passed >= 3  # the moderate cases passed first


def test_value_mismatch_names_the_largest_difference_and_its_index():
    def one_entry_off(L, alpha, beta, kappa):
        Wm, Wc = s.ukf_weights(L, alpha, beta, kappa)
        Wc = Wc.copy()
        Wc[-1] += 0.01
        return Wm, Wc

    message = failure(check_ukf_weights(one_entry_off), "value")
    assert "output 2 of 2 (Wc)" in message
    assert "largest difference is 0.01 at index [2]" in message
    assert "1 of 3 entries are off" in message


def test_in_place_modification_of_an_input():
    def mutating(P, K, H, R):
        P -= K @ H @ P
        return 0.5 * (P + P.T)

    message = failure(check_joseph_update(mutating), "mutation")
    assert "modified one of its input arrays in place" in message


# ----------------------------------------------------------------- units, signs, factors


def test_degrees_vs_radians_in_the_output():
    def per_degree(frames, p, i):
        dtheta, dd = s.jacobian_columns(frames, p, i)
        return np.deg2rad(dtheta), dd

    message = failure(check_jacobian_columns(per_degree), "factor")
    assert "π/180 ≈ 1/57.3" in message and "output 1 of 2 (dp_dtheta)" in message

    message = failure(check_jacobian_columns(lambda f, p, i: (np.rad2deg(s.jacobian_columns(f, p, i)[0]),
                                                             s.jacobian_columns(f, p, i)[1])), "factor")
    assert "180/π ≈ 57.3" in message and "degrees where radians are expected" in message


def test_degrees_converted_on_inputs_already_in_radians():
    message = failure(check_craig_link_transform(
        lambda alpha, a, theta, d: s.craig_link_transform(np.deg2rad(alpha), a, np.deg2rad(theta), d)), "mistake")
    assert "already in radians" in message


def test_metres_instead_of_millimetres_in_some_entries():
    message = failure(check_craig_link_transform(
        lambda alpha, a, theta, d: s.craig_link_transform(alpha, a / 1000, theta, d / 1000)), "factor")
    assert "1/1000" in message and "mm vs m" in message and "[2, 3]" in message


def test_sign_error():
    message = failure(check_jacobian_columns(lambda f, p, i: (-s.jacobian_columns(f, p, i)[0],
                                                             s.jacobian_columns(f, p, i)[1])), "factor")
    assert "sign is flipped" in message


@settings(max_examples=40, deadline=None)
@given(x=arrays(np.float64, st.integers(1, 12), elements=st.floats(0.5, 1e3) | st.floats(-1e3, -0.5)),
       hint=st.sampled_from(FACTOR_HINTS))
def test_every_constant_factor_is_recognised(x, hint):
    factor, text, _ = hint
    diff = compare(factor * x, x)
    assert diff is not None and diff.kind == "factor" and text in diff.message
    assert compare(x.copy(), x) is None


# ----------------------------------------------------------------- exercise-specific mistakes


def test_standard_instead_of_modified_and_back():
    message = failure(check_craig_link_transform(
        lambda alpha, a, theta, d: s.standard_dh_transform(theta, d, a, alpha)), "mistake")
    assert "standard (distal) DH transform" in message
    message = failure(check_standard_dh_transform(
        lambda theta, d, a, alpha: s.craig_link_transform(alpha, a, theta, d)), "mistake")
    assert "Craig's modified transform" in message


def test_memoir_misprint_of_I4():
    def as_printed(theta, d, a, alpha):
        T = s.standard_dh_transform(theta, d, a, alpha)
        T[0, 3], T[1, 3] = alpha * np.cos(theta), alpha * np.sin(theta)
        return T

    message = failure(check_standard_dh_transform(as_printed), "mistake")
    assert "misprint of the memoir's (I.4)" in message


def test_standard_dh_axis_in_the_jacobian():
    def previous(frames, p, i):
        return s.jacobian_columns(frames, p, i - 1)

    message = failure(check_jacobian_columns(previous), "mistake")
    assert "z_{i-1}" in message


def test_inverse_is_refused_but_solve_and_comments_are_fine():
    def with_inverse(P, H, R):
        return P @ H.T @ np.linalg.inv(H @ P @ H.T + R)

    message = failure(check_kalman_gain(with_inverse), "style")
    assert "explicit matrix inverse" in message and "solve" in message

    def with_comment(P, H, R):
        # not inv(S): a solve
        return np.linalg.solve(H @ P @ H.T + R, H @ P).T

    check_kalman_gain(with_comment).assert_passes()


def test_short_form_is_caught_by_the_perturbed_gain():
    def short_form(P, K, H, R):
        return (np.eye(len(P)) - K @ H) @ P

    result = check_joseph_update(short_form)
    message = failure(result, "mistake")
    assert "short form (III.12)" in message and "perturbed" in message


def test_covariance_must_be_exactly_symmetric():
    def unsymmetrised(P, K, H, R):
        A = np.eye(P.shape[0]) - K @ H
        return A @ P @ A.T + K @ R @ K.T

    message = failure(check_joseph_update(unsymmetrised), "value")
    assert "not exactly symmetric" in message and "0.5 * (P + P.T)" in message


def test_ekf_with_H_x_as_misprinted_in_II16():
    def linear(x, P, z, hx, H, R):
        return s.ekf_update(x, P, z, H @ x, H, R)

    message = failure(check_ekf_update(linear), "mistake")
    assert "(II.16)" in message and "h(x)" in message


def test_ukf_weights_misprinted_point_count():
    def two_l_plus_two(L, alpha, beta, kappa):
        Wm, Wc = s.ukf_weights(L, alpha, beta, kappa)
        return np.append(Wm, 0.0), np.append(Wc, 0.0)

    message = failure(check_ukf_weights(two_l_plus_two), "shape")
    assert "2L + 1" in message and "misprint" in message


def test_ukf_missing_covariance_correction():
    message = failure(check_ukf_weights(lambda L, a, b, k: (s.ukf_weights(L, a, b, k)[0],) * 2), "mistake")
    assert "1 − α² + β" in message


def test_systematic_resampling_mistakes():
    def counts(weights, u):
        return np.bincount(s.systematic_resample(weights, u), minlength=len(weights))

    assert "copies" in failure(check_systematic_resample(counts), "mistake")

    def left(weights, u):
        n = len(weights)
        return np.searchsorted(np.cumsum(weights), (np.arange(n) + u) / n, side="left")

    assert "zero weight was selected" in failure(check_systematic_resample(left), "mistake")
    message = failure(check_systematic_resample(lambda w, u: s.systematic_resample(w, u).astype(float)), "type")
    assert ".astype(int)" in message


def test_ess_and_tempering_mistakes():
    def sum_of_squares(lw):
        w = np.exp(lw - lw.max())
        w /= w.sum()
        return float(np.sum(w**2))

    assert "1/ESS" in failure(check_ess_from_log_weights(sum_of_squares), "mistake")

    def step_only(ell, current, target):
        return s.next_temperature(ell, current, target) - current

    assert "the step δ" in failure(check_next_temperature(step_only), "mistake")

    def too_far(ell, current, target):
        return min(1.5, s.next_temperature(ell, current, target) + 0.5)

    result = check_next_temperature(too_far)
    assert not result.passed


def test_experiment_mistakes():
    def manhattan(predicted, measured):
        e = np.abs(predicted - measured).sum(axis=-1)
        return {"mean": e.mean(), "rms": np.sqrt(np.mean(e**2)), "max": e.max(), "std": e.std()}

    assert "Euclidean distance" in failure(check_delta_e_statistics(manhattan), "mistake")
    message = failure(check_delta_e_statistics(lambda p, m: {"mean": 1.0}), "type")
    assert "missing the key(s)" in message
    inverted = failure(check_noise_floor_ratio(lambda o, J, Jv, R: 1.0 / s.noise_floor_ratio(o, J, Jv, R)), "mistake")
    assert "floor / observed" in inverted


# ----------------------------------------------------------------- the result object and check() itself


def test_result_prints_in_text_and_html():
    result = check_craig_link_transform(lambda alpha, a, theta, d: np.eye(4) * 2)
    text = repr(result)
    assert text.startswith("✗ craig_link_transform: failed test case 1 of 15.")
    html = result._repr_html_()
    assert "<pre" in html and "&lt;" not in text and "craig_link_transform" in html
    assert result.case is not None and result.case.args == (0.0, 0.0, 0.0, 0.0)
    assert np.array_equal(result.expected, np.eye(4)) and np.array_equal(result.got, 2 * np.eye(4))


def test_check_with_expected_values_and_custom_mistakes():
    cases = [Case((np.arange(3.0),), label="ramp", expected=np.arange(3.0) ** 2)]
    check(lambda x: x**2, None, cases).assert_passes()
    mistake = Mistake(lambda x: 2 * x, "You doubled instead of squaring.")
    result = check(lambda x: 2 * x, None, cases, name="square", mistakes=[mistake])
    assert result.kind == "mistake" and "You doubled" in result.message and "square(x=" in result.message
    tuple_result = check(lambda x: (x, x), None, [Case((1.0,), expected=(1.0, 2.0))], output_names=("a", "b"))
    assert "output 2 of 2 (b)" in tuple_result.message
    wrong_count = check(lambda x: (x,), None, [Case((1.0,), expected=(1.0, 2.0))])
    assert wrong_count.kind == "type" and "tuple of 2 values" in wrong_count.message


# ----------------------------------------------------------------- chapters 5, 6 and the real arm


def test_null_direction_mistakes_and_either_sign():
    from kincal.exercises.identifiability import check_null_direction

    def svd(J):
        return np.linalg.svd(J.reshape(-1, J.shape[-1]))

    check_null_direction(lambda J: -s.null_direction(J)).assert_passes()
    assert "best" in failure(check_null_direction(lambda J: svd(J)[2][0]), "mistake")
    assert "you took a column" in failure(check_null_direction(lambda J: svd(J)[2][:, -1]), "mistake")
    result = check_null_direction(lambda J: svd(J)[0][:, -1])  # a left singular vector
    assert "Stack the poses first" in failure(result, "shape")
    result = check_null_direction(lambda J: 2.0 * s.null_direction(J))
    assert "length is 2" in failure(result, "value") and result.diagnosis == "wrong values: not of unit length"


def test_greedy_d_optimal_mistakes():
    from kincal.exercises.identifiability import check_greedy_d_optimal

    def scored_once(blocks, n, ridge):
        info = np.einsum("kia,kib->kab", blocks, blocks)
        return np.argsort(-np.linalg.slogdet(ridge * np.eye(blocks.shape[-1]) + info)[1])[:n]

    result = check_greedy_d_optimal(scored_once)
    assert "re-scores the candidates after each pick" in failure(result, "mistake")
    assert result.diagnosis == "mistake: scored once, F never updated"
    biggest = check_greedy_d_optimal(lambda b, n, r: np.argsort(-np.einsum("kij,kij->k", b, b))[:n])
    assert biggest.diagnosis == "mistake: trace instead of determinant"
    assert "picked" in failure(check_greedy_d_optimal(lambda b, n, r: np.sort(s.greedy_d_optimal(b, n, r))), "mistake")


def test_sign_test_mistakes():
    import math

    from kincal.exercises.monte_carlo import check_sign_test

    def ties_kept(a, b):
        k, n = int(np.sum(a < b)), len(a)
        return k, n, sum(math.comb(n, j) for j in range(k, n + 1)) / 2**n

    result = check_sign_test(ties_kept)
    assert "drops it" in failure(result, "mistake") and result.diagnosis == "mistake: ties not dropped"
    result = check_sign_test(lambda a, b: (lambda k, n, p: (k, n, min(1.0, 2 * p)))(*s.sign_test(a, b)))
    assert not result.passed and result.kind == "mistake"
    assert "one-sided" in result.message


def test_bootstrap_interval_mistakes():
    from kincal.exercises.monte_carlo import check_bootstrap_ratio_interval

    def percent(a, b, n_boot, seed):
        log_ratio = np.log(a / b)
        index = np.random.default_rng(seed).integers(0, a.size, size=(n_boot, a.size))
        low, high = np.exp(np.percentile(np.median(log_ratio[index], axis=1), [0.025, 0.975]))
        return low, high

    result = check_bootstrap_ratio_interval(percent)
    assert "takes percents" in failure(result, "mistake") and result.diagnosis == "mistake: percentile given fractions"

    def no_log(a, b, n_boot, seed):
        index = np.random.default_rng(seed).integers(0, a.size, size=(n_boot, a.size))
        low, high = np.quantile(np.median((a / b)[index], axis=1), [0.025, 0.975])
        return low, high

    assert failure(check_bootstrap_ratio_interval(no_log), "mistake").startswith("Test case 1")
    assert check_bootstrap_ratio_interval(no_log).diagnosis == "mistake: ratios without the log"


def test_register_base_mistakes():
    from kincal.exercises.real_arm import check_register_base

    def naive(a, b):
        ma, mb = a.mean(axis=0), b.mean(axis=0)
        U, _, Vt = np.linalg.svd((a - ma).T @ (b - mb))
        T = np.eye(4)
        T[:3, :3] = Vt.T @ U.T
        T[:3, 3] = mb - T[:3, :3] @ ma
        return T

    result = check_register_base(naive)
    assert "reflection" in failure(result, "mistake") and "coplanar" in result.message
    assert result.diagnosis == "mistake: no reflection fix (det = -1)"
    inverse = check_register_base(lambda a, b: np.linalg.inv(s.register_base(a, b)))
    assert inverse.diagnosis == "mistake: inverse transform"


def test_identifiable_mask_mistakes_and_any_valid_set():
    from kincal.exercises.real_arm import check_identifiable_mask

    def other_valid_set(J, rtol):
        # pivot the columns in reverse order: a different but equally valid set where columns tie
        keep = s.identifiable_mask(J[..., ::-1], rtol)[::-1]
        return keep

    check_identifiable_mask(other_valid_set).assert_passes()

    def first_columns(J, rtol):
        keep = np.zeros(J.shape[-1], bool)
        keep[: s.identifiable_mask(J, rtol).sum()] = True
        return keep

    result = check_identifiable_mask(first_columns)
    message = failure(result, "mistake")
    assert "moves no measured point" in message and "d2" in message and "d3" in message
    assert result.diagnosis == "mistake: dependent parameters kept"

    def unscaled(J, rtol):
        import scipy.linalg

        A = J.reshape(-1, J.shape[-1])
        sv = np.linalg.svd(A, compute_uv=False)
        keep = np.zeros(A.shape[1], bool)
        keep[scipy.linalg.qr(A, pivoting=True)[2][: int(np.sum(sv > rtol * sv[0]))]] = True
        return keep

    assert check_identifiable_mask(unscaled).diagnosis == "mistake: columns not scaled"
    assert "not the kept indexes" in failure(
        check_identifiable_mask(lambda J, r: np.flatnonzero(s.identifiable_mask(J, r))), "shape")


def test_calibration_alarms_mistakes():
    from kincal.exercises.real_arm import check_calibration_alarms

    def mean_rules(before, after, ident, floor):
        m = np.mean(after)
        return {"worse": bool(m > np.mean(before)), "above_floor": bool(m > 2 * floor),
                "overfit": bool(m > 1.5 * np.mean(ident)), "outliers": bool(np.max(after) > 4 * m)}

    result = check_calibration_alarms(mean_rules)
    assert "RMS" in failure(result, "mistake") and result.diagnosis == "mistake: mean instead of RMS"

    def not_strict(before, after, ident, floor):
        alarms = s.calibration_alarms(before, after, ident, floor)
        rms = np.sqrt(np.mean(np.square(after)))
        return {**alarms, "above_floor": bool(rms >= 2 * floor), "worse": bool(rms >= np.sqrt(np.mean(before**2)))}

    assert check_calibration_alarms(not_strict).diagnosis == "mistake: >= instead of >"
    message = failure(check_calibration_alarms(lambda *args: {"worse": False}), "type")
    assert "missing the key(s)" in message


def test_scalar_booleans_are_compared():
    # np.argwhere of a 0-d array has no rows: a True/False mismatch must still be seen
    assert compare(np.bool_(True), np.bool_(False)) is not None
    assert compare(True, True) is None
    assert compare({"a": True}, {"a": False}).kind == "value"


def test_diagnosis_is_short_and_names_the_kind():
    result = check_craig_link_transform(lambda alpha, a, theta, d: s.craig_link_transform(alpha, a, theta, d).T)
    assert result.diagnosis == "looks transposed"
    factor = check_jacobian_columns(lambda f, p, i: (np.rad2deg(s.jacobian_columns(f, p, i)[0]),
                                                     s.jacobian_columns(f, p, i)[1]))
    assert factor.diagnosis == "off by a constant factor: degrees where radians are expected (x 57.3)"
    assert check_craig_link_transform(s.craig_link_transform).diagnosis == "passed"

    def boom(*args):
        raise MemoryError("too big")

    memory = check_craig_link_transform(boom)
    assert memory.kind == "memory" and memory.diagnosis == "out of memory: MemoryError"


# ----------------------------------------------------------------- the SMC sampler's independent moves


def _log_q(points, mean, cov):
    L = np.linalg.cholesky(cov)
    z = np.linalg.solve(L, (points - mean).T)
    return -0.5 * np.sum(z**2, axis=0)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_independent_mh_mistakes(seed):
    from kincal.exercises.particles import check_independent_mh_log_acceptance as check_mh

    def random_walk(x, c, lx, lc, mean, cov):
        return np.minimum(0.0, lc - lx)

    def inverted(x, c, lx, lc, mean, cov):
        return np.minimum(0.0, lc - lx + _log_q(c, mean, cov) - _log_q(x, mean, cov))

    def not_capped(x, c, lx, lc, mean, cov):
        return lc - lx + _log_q(x, mean, cov) - _log_q(c, mean, cov)

    def probability(x, c, lx, lc, mean, cov):
        return np.exp(s.independent_mh_log_acceptance(x, c, lx, lc, mean, cov))

    for function, diagnosis, words in ((random_walk, "random-walk ratio", "symmetric"),
                                       (inverted, "proposal ratio inverted", "upside down"),
                                       (not_capped, "not capped at 0", "min(0"),
                                       (probability, "α instead of log α", "return its log")):
        result = check_mh(function, seed=seed)
        assert words in failure(result, "mistake"), function.__name__
        assert result.diagnosis == f"mistake: {diagnosis}"

    def linear_space(x, c, lx, lc, mean, cov):  # no log guard: exp of log targets near −1e4 is 0/0
        with np.errstate(all="ignore"):
            ratio = np.exp(lc) * np.exp(_log_q(x, mean, cov)) / (np.exp(lx) * np.exp(_log_q(c, mean, cov)))
            return np.log(np.minimum(1.0, ratio))

    message = failure(check_mh(linear_space, seed=seed), "nan")
    assert "Stay in logs" in message and "−1e4" in message

    def full_density_constant(x, c, lx, lc, mean, cov):  # the normalising constant cancels: accepted
        from scipy.stats import multivariate_normal

        q = multivariate_normal(mean, cov)
        return np.minimum(0.0, lc - lx + q.logpdf(x) - q.logpdf(c))

    check_mh(full_density_constant, seed=seed).assert_passes()


# ----------------------------------------------------------------- chapter 8: the shop floor


def _dual(J, e, squared_damping):
    gram = J @ np.swapaxes(J, 1, 2) + np.reshape(squared_damping, (-1, 1, 1)) * np.eye(3)
    return np.linalg.solve(gram, e[..., None])


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_dls_step_mistakes(seed):
    from kincal.exercises.shop_floor import check_dls_step

    def lam(J, damping):
        return np.broadcast_to(np.asarray(damping, dtype=float), (J.shape[0],))

    def pseudo_inverse(J, e, damping):  # J⁺ e, no damping
        return np.einsum("kij,kj->ki", np.linalg.pinv(J), e)

    def normal_equations_undamped(J, e, damping):  # (JᵀJ)⁻¹ Jᵀ e, singular for n > 3
        JT = np.swapaxes(J, 1, 2)
        return np.linalg.solve(JT @ J, JT @ e[..., None])[..., 0]

    def not_squared(J, e, damping):
        return (np.swapaxes(J, 1, 2) @ _dual(J, e, lam(J, damping)))[..., 0]

    def J_not_transposed(J, e, damping):
        return (J @ _dual(J, e, lam(J, damping) ** 2))[..., 0]

    def wrong_sign(J, e, damping):
        return -s.dls_step(J, e, damping)

    def gradient(J, e, damping):
        return np.einsum("kij,ki->kj", J, e)

    for function, diagnosis in ((pseudo_inverse, "no damping"), (normal_equations_undamped, "no damping"),
                                (not_squared, "damping not squared"), (J_not_transposed, "J instead of Jᵀ"),
                                (wrong_sign, "wrong sign"), (gradient, "Jᵀ e only")):
        result = check_dls_step(function, seed=seed)
        failure(result, "mistake")
        assert result.diagnosis == f"mistake: {diagnosis}", function.__name__
        assert "λ" in result.message or "sign" in result.message or "Jᵀ" in result.message

    def one_at_a_time(J, e, damping):  # a loop is slow but right: it passes
        d = lam(J, damping)
        return np.array([J[k].T @ np.linalg.solve(J[k] @ J[k].T + d[k] ** 2 * np.eye(3), e[k]) for k in range(len(J))])

    check_dls_step(one_at_a_time, seed=seed).assert_passes()

    def scalar_damping_only(J, e, damping):  # a damping array breaks λ² I
        return (np.swapaxes(J, 1, 2) @ np.linalg.solve(J @ np.swapaxes(J, 1, 2) + damping**2 * np.eye(3),
                                                        e[..., None]))[..., 0]

    result = check_dls_step(scalar_damping_only, seed=seed)
    assert not result.passed and result.n_passed == 3  # the case with one damping per configuration


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_predicted_rms_mistakes(seed):
    from kincal.exercises.shop_floor import check_predicted_rms

    def trace(J_id, J_val):
        p = J_id.shape[-1]
        return np.sum(J_val.reshape(-1, p) * (np.linalg.pinv(np.einsum("kip,kiq->pq", J_id, J_id), rcond=1e-12)
                                              @ J_val.reshape(-1, p).T).T)

    def right(J_id, J_val, sigma):
        return float(np.sqrt(sigma**2 * trace(J_id, J_val) / J_val.shape[0]))

    check_predicted_rms(right, seed=seed).assert_passes()  # pinv of F with a sensible cut-off is fine too
    wrong = {
        "forgot σ²": lambda J, Jv, sigma: float(np.sqrt(trace(J, Jv) / Jv.shape[0])),
        "σ not squared": lambda J, Jv, sigma: float(np.sqrt(sigma * trace(J, Jv) / Jv.shape[0])),
        "divided by M": lambda J, Jv, sigma: float(np.sqrt(sigma**2 * trace(J, Jv) / J.shape[0])),
        "identification poses as validation": lambda J, Jv, sigma: right(J, J, sigma),
        "against measured positions": lambda J, Jv, sigma: float(np.sqrt(right(J, Jv, sigma) ** 2 + 3 * sigma**2)),
        "no square root": lambda J, Jv, sigma: right(J, Jv, sigma) ** 2,
    }
    for diagnosis, function in wrong.items():
        result = check_predicted_rms(function, seed=seed)
        failure(result, "mistake")
        assert result.diagnosis == f"mistake: {diagnosis}"

    def plain_inverse(J_id, J_val, sigma):  # F is singular on the RS10N
        p = J_id.shape[-1]
        F = np.einsum("kip,kiq->pq", J_id, J_id)
        Jv = J_val.reshape(-1, p)
        with np.errstate(invalid="ignore"):
            return float(np.sqrt(sigma**2 * np.sum(Jv * np.linalg.solve(F, Jv.T).T) / J_val.shape[0]))

    result = check_predicted_rms(plain_inverse, seed=seed)
    assert not result.passed and result.n_passed == 1, result  # the full-rank random case passes
    assert result.kind in ("exception", "value", "nan") and "singular" in result.message


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_corrected_target_mistakes_and_any_valid_solution(seed):
    from kincal.arm.compensation import tool_frames
    from kincal.exercises.shop_floor import check_corrected_target
    from kincal.formats.robots import load_robot

    def arms(robot, deviations):
        nominal = load_robot(robot)
        return nominal, nominal.with_deviations(deviations)

    def sent_unchanged(robot, deviations, target, q_nominal):
        q, _ = s.corrected_target(robot, deviations, target, q_nominal)
        return q, target.copy()

    def sign_flipped(robot, deviations, target, q_nominal):
        q, corrected = s.corrected_target(robot, deviations, target, q_nominal)
        return q, 2 * target - corrected

    def mirror(robot, deviations, target, q_nominal):
        q, _ = s.corrected_target(robot, deviations, target, q_nominal)
        return q, 2 * target - tool_frames(arms(robot, deviations)[1], q_nominal)[0][:, :3, 3]

    def no_iteration(robot, deviations, target, q_nominal):
        return q_nominal.copy(), tool_frames(arms(robot, deviations)[0], q_nominal)[0][:, :3, 3]

    def on_the_nominal_arm(robot, deviations, target, q_nominal):
        nominal, _ = arms(robot, deviations)
        q = q_nominal + 1e-3  # moved off, then solved back on the nominal arm
        for _ in range(50):
            tool, jac = tool_frames(nominal, q)
            q = q + s.dls_step(jac[:, :3], target - tool[:, :3, 3], 1e-6)
        return q, tool_frames(nominal, q)[0][:, :3, 3]

    for function, diagnosis, words in ((sent_unchanged, "target itself", "nominal* tool point"),
                                       (sign_flipped, "correction sign flipped", "wrong sign"),
                                       (mirror, "first-order mirror", "first-order"),
                                       (no_iteration, "no calibrated solution", "Iterate dls_step"),
                                       (on_the_nominal_arm, "solved on the nominal arm", "*nominal* arm")):
        result = check_corrected_target(function, seed=seed)
        assert words in failure(result, "mistake"), function.__name__
        assert result.diagnosis == f"mistake: {diagnosis}"

    def heavily_damped(robot, deviations, target, q_nominal):
        # another point of the 3-D solution set (the wrist self-motions): accepted
        nominal, calibrated = arms(robot, deviations)
        q = q_nominal.copy()
        for _ in range(400):
            tool, jac = tool_frames(calibrated, q)
            q = q + s.dls_step(jac[:, :3], target - tool[:, :3, 3], 30.0)
        return q, tool_frames(nominal, q)[0][:, :3, 3]

    check_corrected_target(heavily_damped, seed=seed).assert_passes()

    def shifted(robot, deviations, target, q_nominal):
        q, corrected = s.corrected_target(robot, deviations, target, q_nominal)
        return q, corrected + 1e-3
    message = failure(check_corrected_target(shifted, seed=seed), "value")
    assert "from the nominal tool point at your q_calibrated" in message
    message = failure(check_corrected_target(lambda *args: s.corrected_target(*args)[1], seed=seed), "type")
    assert "tuple (q_calibrated, corrected)" in message
