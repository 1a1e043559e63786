"""Decision rules of the claims table, on synthetic study tables with known answers."""

import numpy as np
import pandas as pd
import pytest

from kincal.study import claims
from kincal.study.claims import claims_table, compare, verdict

NOISES = {"gaussian": "gaussian:0.01", "student-t": "student-t:0.01:3", "outliers": "outliers:0.01:0.05:1.0"}


def frame(rows):
    base = dict(status="ok", start="nominal", n_identification=100, n_validation=100, coverage="large",
                robot="rs10n", error="", rank=23, rank_at_truth=24, condition_at_truth=1e3,
                null_directions=("d2 - d3",), run_time_s=0.01, trial_time_s=0.02)
    out = pd.DataFrame([{**base, **r} for r in rows])
    out["data_seed"] = out.groupby(["truth", "noise", "seed"], sort=False).ngroup()
    return out


def main_table(rng, ratios: dict, seeds=8, truths=("realistic", "memoir"), noises=tuple(NOISES)):
    """Rows for every label in ``ratios``: value = base(campaign) × ratios[label](truth, noise) × jitter."""
    rows = []
    for truth in truths:
        for noise in noises:
            for seed in range(seeds):
                base = rng.uniform(0.5, 2.0)
                for label, factor in ratios.items():
                    v = base * factor(truth, noise) * rng.uniform(0.97, 1.03)
                    rows.append(dict(label=label, truth=truth, noise=NOISES[noise], seed=seed,
                                     val_rms_vs_truth_mm=0.01 * v, val_rms_before_vs_truth_mm=0.01 * base * 3.0,
                                     ratio_vs_truth=v, floor_vs_truth_mm=0.01))
    return frame(rows)


def test_compare_outcomes():
    rng = np.random.default_rng(1)
    b = rng.uniform(1, 2, 12)
    assert compare(0.5 * b, b)["outcome"] == "better"
    assert compare(2.0 * b, b)["outcome"] == "worse"
    assert compare(b * np.tile([0.8, 1.25], 6), b)["outcome"] == "no difference"  # 6 lower, 6 higher
    assert compare(0.5 * b[:4], b[:4])["outcome"] == "too few"  # 0.5**4 = 0.0625 >= 0.05
    assert compare(0.5 * b[:5], b[:5])["outcome"] == "better"  # 0.5**5 = 0.031
    result = compare(0.5 * b, b)
    assert result["median_ratio"] == pytest.approx(0.5)
    assert result["ci"][0] <= 0.5 <= result["ci"][1]
    assert result == compare(0.5 * b, b)  # seeded bootstrap
    assert compare([np.nan, 1.0], [1.0, np.nan])["n"] == 0


def test_compare_sign_test_matches_binomial():
    a = np.array([1, 1, 1, 1, 1, 1, 1, 3.0])
    b = np.full(8, 2.0)
    result = compare(a, b)
    # 7 of 8 lower: P(X >= 7 | n = 8, 1/2) = 9/256
    assert result["p_lower"] == pytest.approx(9 / 256)
    assert result["outcome"] == "better"


def test_verdict_aggregation():
    assert verdict({"a": "better", "b": "better"}) == "holds"
    assert verdict({"a": "better", "b": "no difference"}) == "partly"
    assert verdict({"a": "better", "b": "worse"}) == "partly"
    assert verdict({"a": "worse", "b": "no difference"}) == "does not hold"
    assert verdict({"a": "no difference"}) == "does not hold"
    assert verdict({"a": "too few", "b": "too few"}) == "inconclusive"
    assert verdict({"a": "too few", "b": "worse"}) == "does not hold"
    assert verdict({}) == "inconclusive"


def test_ekf_pf_claim_holds_partly_or_not():
    rng = np.random.default_rng(2)
    better = main_table(rng, {"ekf-memoir": lambda t, n: 1.0, "ekf+pf": lambda t, n: 0.5})
    assert claims.claim_ekf_pf_improves_further(better)["verdict"] == "holds"
    partly = main_table(rng, {"ekf-memoir": lambda t, n: 1.0, "ekf+pf": lambda t, n: 0.5 if t == "realistic" else 1.0})
    result = claims.claim_ekf_pf_improves_further(partly)
    assert result["verdict"] == "partly"
    assert result["outcomes"] == {"realistic": "better", "memoir": "no difference"}
    worse = main_table(rng, {"ekf-memoir": lambda t, n: 1.0, "ekf+pf": lambda t, n: 30.0})
    assert claims.claim_ekf_pf_improves_further(worse)["verdict"] == "does not hold"
    few = main_table(rng, {"ekf-memoir": lambda t, n: 1.0, "ekf+pf": lambda t, n: 0.5}, seeds=1, noises=("gaussian",))
    assert claims.claim_ekf_pf_improves_further(few)["verdict"] == "inconclusive"


def test_failed_trials_are_not_paired():
    rng = np.random.default_rng(3)
    table = main_table(rng, {"ekf-memoir": lambda t, n: 1.0, "ekf+pf": lambda t, n: 0.5})
    table.loc[table["label"] == "ekf+pf", "status"] = "error"
    assert claims.claim_ekf_pf_improves_further(table)["verdict"] == "inconclusive"


def test_ekf_improves_uses_before_and_after():
    rng = np.random.default_rng(4)
    table = main_table(rng, {"ekf-memoir": lambda t, n: 1.0})  # after = base, before = 3 base
    assert claims.claim_ekf_improves(table)["verdict"] == "holds"
    table["val_rms_before_vs_truth_mm"] = table["val_rms_vs_truth_mm"] / 3.0
    assert claims.claim_ekf_improves(table)["verdict"] == "does not hold"


def test_pf_non_gaussian_claim_looks_at_non_gaussian_noise_only():
    rng = np.random.default_rng(5)
    # PF better only on Gaussian noise: the claim must not hold
    table = main_table(rng, {"ekf-memoir": lambda t, n: 1.0, "ekf": lambda t, n: 1.0,
                             "ekf+pf": lambda t, n: 0.3 if n == "gaussian" else 1.5,
                             "smc": lambda t, n: 0.3 if n == "gaussian" else 1.5})
    assert claims.claim_pf_non_gaussian(table)["verdict"] == "does not hold"
    table = main_table(rng, {"ekf-memoir": lambda t, n: 1.0, "ekf": lambda t, n: 1.0,
                             "ekf+pf": lambda t, n: 1.0, "smc": lambda t, n: 1.0 if n == "gaussian" else 0.4})
    result = claims.claim_pf_non_gaussian(table)
    assert result["verdict"] == "partly"
    assert result["outcomes"]["smc vs ekf"] == "better"


def test_identifiability_claim_from_ranks():
    rng = np.random.default_rng(6)
    table = main_table(rng, {"lm": lambda t, n: 1.0})
    result = claims.claim_all_identified(table)
    assert result["verdict"] == "does not hold" and "d2 - d3" in result["measured"]
    table["rank"] = 24
    assert claims.claim_all_identified(table)["verdict"] == "holds"
    table.loc[table["data_seed"] == 0, "rank"] = 23
    assert claims.claim_all_identified(table)["verdict"] == "partly"


def pose_table(rng, error_of_n, seeds=6, labels=("lm", "ekf")):
    rows = []
    for truth in ("realistic", "memoir"):
        for seed in range(seeds):
            for n in (8, 12, 25, 50, 100):
                for label in labels:
                    e = error_of_n(n) * rng.uniform(0.9, 1.1)
                    rows.append(dict(label=label, truth=truth, noise="gaussian:0.01", seed=seed, n_identification=n,
                                     val_rms_vs_truth_mm=e, param_error_identifiable=e, ratio_vs_truth=1.0))
    return frame(rows)


def test_eight_measurements_rule():
    rng = np.random.default_rng(7)
    steep = pose_table(rng, lambda n: 1.0 / n)  # 12.5x worse at 8 than at 100
    result = claims.claim_eight_suffice(steep)
    assert result["verdict"] == "does not hold"
    assert "within 2× from n = 50" in result["measured"]
    flat = pose_table(rng, lambda n: 1.0 + 1.0 / n)
    assert claims.claim_eight_suffice(flat)["verdict"] == "holds"
    flat.loc[flat["n_identification"] == 8, "rank"] = 20  # rank lost at 8 poses
    assert claims.claim_eight_suffice(flat)["verdict"] == "does not hold"


def test_more_measurements_rule():
    rng = np.random.default_rng(8)
    assert claims.claim_more_stabilise(pose_table(rng, lambda n: 1.0 / np.sqrt(n)))["verdict"] == "holds"
    assert claims.claim_more_stabilise(pose_table(rng, lambda n: 1.0))["verdict"] == "does not hold"
    mixed = pose_table(rng, lambda n: 1.0 / np.sqrt(n))
    grow = mixed["label"] == "ekf"
    mixed.loc[grow, "param_error_identifiable"] = mixed.loc[grow, "n_identification"] * 0.01
    result = claims.claim_more_stabilise(mixed)
    assert result["verdict"] == "partly"
    assert result["outcomes"]["ekf/realistic"] == "worse" and result["outcomes"]["lm/memoir"] == "better"


def test_claims_table_and_table1():
    rng = np.random.default_rng(9)
    labels = {m: (lambda t, n: 1.0) for m in ("ekf-memoir", "ekf", "ekf+pf", "smc", "lm")}
    main = main_table(rng, labels, seeds=3)
    table = claims_table({"main": main})
    assert list(table.columns) == ["claim", "memoir", "experiment", "rule", "measured", "verdict"]
    assert len(table) == len(claims.CLAIMS)
    assert (table.loc[table["experiment"].str.startswith("pose"), "verdict"] == "not tested").all()
    start = main[main["label"].isin(["ekf", "lm"])].copy()
    start["start"] = "perturbed:2"
    start["val_rms_vs_truth_mm"] *= 2.0
    t1 = claims.table1(main, start[start["noise"] == "gaussian:0.01"])
    assert list(t1.index) == ["ekf-memoir", "ekf", "smc", "ekf+pf", "lm"]
    assert float(t1.loc["ekf", "start sensitivity (perturbed/nominal)"]) == pytest.approx(2.0)
    assert t1.loc["ekf-memoir", "start sensitivity (perturbed/nominal)"].startswith("n/a")
    assert float(t1.loc["lm", "robustness (non-Gaussian/Gaussian)"]) == pytest.approx(1.0, rel=0.1)


def test_median_ratio_and_warned_percent_read_the_successful_trials_of_one_method():
    from kincal.study.summary import median_ratio, warned_percent

    table = pd.DataFrame({
        "label": ["pf-memoir", "pf-memoir", "pf-memoir", "pf-memoir", "lm"],
        "noise": ["gaussian:0.01", "gaussian:0.01", "gaussian:0.01", "student-t:0.01:3", "gaussian:0.01"],
        "status": ["ok", "ok", "error", "ok", "ok"],
        "ratio_vs_truth": [1.0, 3.0, 100.0, 7.0, 2.0],
        "warnings": [("ParticleCollapseWarning: cloud collapse",), (), (), ("collapse",), ()],
    })
    assert median_ratio(table, "pf-memoir") == 2.0  # the failed trial and the Student-t one left out
    assert median_ratio(table, "pf-memoir", noise=None) == 3.0
    assert median_ratio(table, "pf-memoir", noise="student-t") == 7.0
    assert np.isnan(median_ratio(table, "smc"))
    assert warned_percent(table, "pf-memoir", "collapse") == 50.0
    assert warned_percent(table, "lm", "collapse") == 0.0
    assert np.isnan(warned_percent(table, "smc", "collapse"))
