import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from kincal.analysis import observability as ob
from kincal.analysis.metrics import noise_floor
from kincal.model.error_model import CalibrationModel
from kincal.formats.robots import rs10n
from kincal.simulation.configurations import random_configurations


def _identity_reduction(L):
    return ob.Reduction(names=tuple(f"x{i}" for i in range(L)), scale=np.ones(L), basis=np.eye(L),
                        reference_information=np.eye(L), rtol=1e-9)


def _jacobian_with_singular_values(rng, s, m):
    """(m, 3, L) Jacobian whose stacked (3m, L) matrix has singular values s."""
    L = len(s)
    U, _ = np.linalg.qr(rng.normal(size=(3 * m, L)))
    V, _ = np.linalg.qr(rng.normal(size=(L, L)))
    return ((U * s) @ V.T).reshape(m, 3, L)


def test_indices_by_hand_on_a_two_parameter_jacobian():
    J = np.array([[[3.0, 0.0], [0.0, 4.0], [0.0, 0.0]]])  # one pose, singular values 4 and 3
    out = ob.observability_indices(J, reduction_=_identity_reduction(2))
    assert out["O1"] == pytest.approx(math.sqrt(12.0))
    assert out["O2"] == pytest.approx(0.75)
    assert out["O3"] == pytest.approx(3.0)
    assert out["O4"] == pytest.approx(9.0 / 4.0)
    assert out["O5"] == pytest.approx(12.0 / 7.0)
    assert out["A"] == pytest.approx(12.0 / 5.0)
    assert out["V"] == pytest.approx(1.0 / math.sqrt(1 / 9 + 1 / 16))  # G = I: same as A
    assert out["rank"] == 2 and out["n_poses"] == 1


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), m=st.integers(2, 6))
def test_indices_match_formulas_for_constructed_singular_values(seed, m):
    rng = np.random.default_rng(seed)
    L = 5
    s = np.sort(rng.uniform(0.1, 10.0, L))[::-1]
    J = _jacobian_with_singular_values(rng, s, m)
    out = ob.observability_indices(J, reduction_=_identity_reduction(L))
    np.testing.assert_allclose(out["singular_values"], s, rtol=1e-10)
    assert out["O1"] == pytest.approx(np.prod(s) ** (1 / L) / math.sqrt(m), rel=1e-10)
    assert out["O2"] == pytest.approx(s[-1] / s[0], rel=1e-10)
    assert out["O3"] == pytest.approx(s[-1], rel=1e-10)
    assert out["O4"] == pytest.approx(s[-1] ** 2 / s[0], rel=1e-10)
    assert out["O5"] == pytest.approx(1 / np.sum(1 / s), rel=1e-10)
    assert out["A"] == pytest.approx(1 / np.sqrt(np.sum(1 / s**2)), rel=1e-10)


def test_rank_deficient_set_has_zero_eigenvalue_indices():
    J = np.array([[[1.0, 0.0], [0.0, 0.0], [0.0, 0.0]]])
    out = ob.observability_indices(J, reduction_=_identity_reduction(2))
    assert out["rank"] == 1
    assert out["O1"] == out["O2"] == out["O3"] == out["O4"] == out["O5"] == out["A"] == out["V"] == 0.0


def test_default_indices_do_not_depend_on_units_and_skip_the_null_direction(robot):
    q = random_configurations(robot, 40, np.random.default_rng(3))
    J = CalibrationModel(robot, q).jacobian()
    a = ob.observability_indices(J, names=robot.parameter_names)
    units = np.where(np.array(robot.parameter_units) == "rad", 1e3, 1e-3)  # mrad and metres
    b = ob.observability_indices(J / units, names=robot.parameter_names)
    for key in ob.CRITERIA:
        assert a[key] == pytest.approx(b[key], rel=1e-8), key
    assert a["singular_values"].size == 23  # d2 - d3 removed: 23 identifiable directions
    assert a["O3"] > 1e-3 * a["singular_values"][0]


@pytest.mark.parametrize("index", ob.CRITERIA)
@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_batched_candidate_scores_equal_brute_force(index, sign):
    rng = np.random.default_rng(11)
    L, M = 6, 40
    A = rng.normal(size=(M, 3, L))
    F = np.einsum("kia,kib->ab", A[:8], A[:8]) + 0.5 * np.eye(L)
    G = np.cov(rng.normal(size=(50, L)).T) + 0.1 * np.eye(L)
    blocks = A[:8] if sign < 0 else A
    m_new = 9 if sign > 0 else 7
    got = ob.candidate_scores(F, blocks, m_new, index, sign=sign, G=G)
    expected = np.array([ob.index_value(F + sign * a.T @ a, m_new, index, G) for a in blocks])
    if index == "O1":
        expected = np.log(expected)
    np.testing.assert_allclose(got, expected, rtol=1e-9)


@pytest.fixture(scope="module")
def pool(robot):
    q = random_configurations(robot, 400, np.random.default_rng(5))
    return q, CalibrationModel(robot, q).jacobian()


@pytest.mark.parametrize("index", ob.CRITERIA)
@pytest.mark.parametrize("method", ["greedy", "exchange"])
def test_selector_objective_equals_recomputation(robot, pool, index, method):
    q, J = pool
    sel = ob.select_poses(robot, q, 14, index=index, method=method, rng=np.random.default_rng(0))
    assert len(set(sel.indices.tolist())) == 14
    brute = ob.observability_indices(J[sel.indices], reduction_=sel.reduction)
    assert sel.objective == pytest.approx(brute[index], rel=1e-9)
    # the batched greedy objective history ends at the same value (greedy only: no exchanges after it)
    if method == "greedy":
        assert sel.history["greedy"][-1] == pytest.approx(brute[index], rel=1e-9)


@pytest.mark.parametrize("index", ["O1", "O3", "V"])
def test_each_greedy_step_is_the_brute_force_best(robot, pool, index):
    q, J = pool
    red = ob.reduction(J, robot.parameter_names)
    A = red.apply(J)
    sel = ob.select_from_blocks(A, 12, index=index, method="greedy", rng=np.random.default_rng(1), reduction_=red)
    chosen = list(sel.indices)
    for step in (10, 11):  # after the ridge start (ceil(23/3) = 8 poses)
        F = np.einsum("kia,kib->ab", A[chosen[:step]], A[chosen[:step]])
        values = np.array([ob.index_value(F + a.T @ a, step + 1, index, red.reference_information)
                           if k not in chosen[:step] else -np.inf for k, a in enumerate(A)])
        assert values[chosen[step]] == pytest.approx(values.max(), rel=1e-9)


def test_exchange_never_lowers_the_greedy_objective(robot, pool):
    q, _ = pool
    for index in ("O1", "O4", "A"):
        g = ob.select_poses(robot, q, 12, index=index, method="greedy", rng=np.random.default_rng(2))
        e = ob.select_poses(robot, q, 12, index=index, method="exchange", rng=np.random.default_rng(2))
        assert e.objective >= g.objective * (1 - 1e-12)
        assert np.all(np.diff(e.history["exchange"]) > 0)


@pytest.mark.parametrize("seed", range(6))
def test_selected_poses_beat_random_poses_on_the_noise_floor(robot, seed):
    """Selected N poses give a lower floor than each of 5 random N-pose draws, N = 10 and 30.

    Over 6 seeds, every comparison must hold: 60 comparisons, none tuned.
    """
    rng = np.random.default_rng(1000 + seed)
    candidates = random_configurations(robot, 600, rng)
    validation = random_configurations(robot, 150, rng)
    Jc = CalibrationModel(robot, candidates).jacobian()
    Jv = CalibrationModel(robot, validation).jacobian()
    R = 1e-4 * np.eye(3)
    for n in (10, 30):
        sel = ob.select_poses(robot, candidates, n, index="O1", method="exchange", rng=rng)
        selected = noise_floor(Jc[sel.indices], Jv, R)["rms_vs_truth"]
        for _ in range(5):
            random = noise_floor(Jc[rng.choice(len(candidates), n, replace=False)], Jv, R)["rms_vs_truth"]
            assert selected < random


def test_selector_input_errors(robot, pool):
    q, _ = pool
    with pytest.raises(ValueError, match="unknown observability index"):
        ob.select_poses(robot, q, 5, index="O9", rng=np.random.default_rng(0))
    with pytest.raises(ValueError, match="cannot select 500 poses from 400"):
        ob.select_poses(robot, q, 500, rng=np.random.default_rng(0))
    with pytest.raises(ValueError, match="method must be"):
        ob.select_poses(robot, q, 5, method="anneal", rng=np.random.default_rng(0))
    with pytest.raises(TypeError, match="rng must be a numpy.random.Generator"):
        ob.select_poses(robot, q, 5, rng=0)


# --------------------------------------------------------------------------- the pose-count experiment (chapter 5)


def test_pose_count_curve_rows_and_floors():
    from kincal.experiments import pose_count_curve

    robot = rs10n()
    rng = np.random.default_rng(3)
    pool = random_configurations(robot, 120, rng)
    qv = random_configurations(robot, 20, rng)
    rows = pose_count_curve(robot, pool, qv, [6, 12], rng=np.random.default_rng(4), n_repeats=2, estimators=("lm",))
    assert len(rows) == 2 * 2 * 2 * 2  # counts x designs x repeats x (floor, lm)
    assert {r["design"] for r in rows} == {"selected", "random"} and {r["estimator"] for r in rows} == {"floor", "lm"}
    six = [r for r in rows if r["n_poses"] == 6]
    assert all(math.isinf(r["floor_mm"]) for r in six)  # 18 equations, 23 identifiable directions
    twelve = [r for r in rows if r["n_poses"] == 12 and r["estimator"] == "lm"]
    assert all(0 < r["rms_vs_truth_mm"] < 1.0 and math.isfinite(r["floor_mm"]) for r in twelve)
    again = pose_count_curve(robot, pool, qv, [6, 12], rng=np.random.default_rng(4), n_repeats=2, estimators=("lm",))
    assert again == rows  # seeded: identical


def test_pose_count_summaries():
    from kincal.experiments.pose_count import first_at_or_below, median_table, random_equivalent

    rows = [{"design": d, "n_poses": n, "repeat": r, "estimator": "floor", "rms_vs_truth_mm": v, "floor_mm": v}
            for d, values in (("selected", {8: [0.02, 0.04], 16: [0.01, 0.01]}), ("random", {8: [np.inf, 0.2], 16: [0.03, 0.05]}))
            for n, vs in values.items() for r, v in enumerate(vs)]
    table = median_table(rows)
    floors = table.xs("floor", axis=1, level="estimator")
    assert floors.loc[8, "selected"] == pytest.approx(30.0) and floors.loc[8, "random"] == pytest.approx(200.0)  # inf left out
    assert floors.loc[16, "random"] == pytest.approx(40.0)
    assert random_equivalent(floors, 8) == "> 16"  # no random count reaches 30 µm
    assert random_equivalent(floors.assign(random=[200.0, 25.0]), 8) == 16
    assert first_at_or_below(floors, "selected", 30.0) == 8
    assert first_at_or_below(floors, "random", 10.0) == "more than 16"
