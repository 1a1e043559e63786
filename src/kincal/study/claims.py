"""The memoir's claims, tested on study data with explicit decision rules.

Nothing here is written by hand: each verdict is computed from a study table.

Paired comparisons.  Two methods of a cell see the same campaign (same data
seed), so they are compared pair by pair: for pairs ``(a_i, b_i)`` of a
positive metric (lower is better) :func:`compare` reports the median of
``a_i / b_i``, an exact one-sided sign test for "a lower than b" and for "a
higher than b" (ties dropped), and a seeded percentile bootstrap 95 % interval
of the median ratio (:func:`scipy.stats.bootstrap`).  Outcome at level ``alpha`` (default 0.05):

- ``"better"``: ``p_lower < alpha`` and median ratio < 1;
- ``"worse"``: ``p_higher < alpha`` and median ratio > 1;
- ``"too few"``: fewer pairs than a sign test needs to reach ``alpha``
  (``0.5**n >= alpha``, i.e. n ≤ 4 at 0.05);
- ``"no difference"`` otherwise.

Verdicts.  A claim is tested in groups (truth presets, noise models,
methods); over its groups, by :func:`verdict`:

- **holds** — "better" in every group;
- **partly** — "better" in some groups (the conditions are listed);
- **does not hold** — "better" in none, and "worse" or "no difference"
  with enough pairs in at least one;
- **inconclusive** — "too few" pairs in every group.

The claims that are not comparisons (rank, pose counts) state their own rule
in :func:`claims_table`'s "rule" column.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
from scipy.stats import binomtest, bootstrap, spearmanr

from kincal.study.summary import noise_name, quartile_text

ALPHA = 0.05
PAIR_KEYS = ("truth", "noise", "seed", "n_identification", "n_validation", "coverage", "robot")


def compare(a, b, *, alpha: float = ALPHA, n_boot: int = 2000, seed: int = 0) -> dict:
    """Paired comparison of a positive metric, lower is better (see module notes).

    Parameters
    ----------
    a, b : array_like, shape (n,)
        Paired values (e.g. validation RMS [mm] of two methods on the same campaigns).
    alpha : float
    n_boot : int
        Bootstrap resamples of the median ratio (percentile method, :func:`scipy.stats.bootstrap`).
    seed : int
        Seed of the bootstrap's :func:`numpy.random.default_rng`.

    Returns
    -------
    dict
        ``n``, ``n_lower`` (pairs with a < b), ``median_ratio``, ``ci`` (2,),
        ``p_lower``, ``p_higher``, ``outcome``.
    """
    a, b = np.asarray(a, float), np.asarray(b, float)
    keep = np.isfinite(a) & np.isfinite(b) & (a > 0) & (b > 0)
    a, b = a[keep], b[keep]
    n = int(a.size)
    out = {"n": n, "n_lower": int(np.sum(a < b)), "median_ratio": float("nan"), "ci": (float("nan"),) * 2,
           "p_lower": float("nan"), "p_higher": float("nan")}
    if n == 0:
        return {**out, "outcome": "too few"}
    log_ratio = np.log(a / b)
    out["median_ratio"] = float(np.exp(np.median(log_ratio)))
    if n == 1:  # every resample is the one pair
        out["ci"] = (out["median_ratio"],) * 2
    else:
        interval = bootstrap((log_ratio,), np.median, n_resamples=n_boot, method="percentile",
                             confidence_level=0.95, vectorized=True, rng=np.random.default_rng(seed))
        low, high = interval.confidence_interval
        out["ci"] = (float(np.exp(low)), float(np.exp(high)))
    lower, higher = int(np.sum(a < b)), int(np.sum(a > b))
    decided = lower + higher
    if decided:
        out["p_lower"] = float(binomtest(lower, decided, 0.5, alternative="greater").pvalue)
        out["p_higher"] = float(binomtest(higher, decided, 0.5, alternative="greater").pvalue)
    if 0.5**decided >= alpha:
        outcome = "too few"
    elif out["p_lower"] < alpha and out["median_ratio"] < 1:
        outcome = "better"
    elif out["p_higher"] < alpha and out["median_ratio"] > 1:
        outcome = "worse"
    else:
        outcome = "no difference"
    return {**out, "outcome": outcome}


def verdict(outcomes: dict) -> str:
    """Aggregate group outcomes ``{group: outcome}`` into holds / partly / does not hold / inconclusive."""
    values = list(outcomes.values())
    if not values or all(v == "too few" for v in values):
        return "inconclusive"
    if all(v == "better" for v in values):
        return "holds"
    if any(v == "better" for v in values):
        return "partly"
    return "does not hold"


def paired_values(frame, label_a: str, label_b: str, value: str, *, value_b: str | None = None, where=None):
    """Aligned values of two method variants on the same campaigns (successful trials only).

    Parameters
    ----------
    frame : pandas.DataFrame
        Study table.
    label_a, label_b : str
        Method variants (may be equal, with ``value_b`` another column).
    value : str
        Metric of ``a``; ``value_b`` that of ``b`` (default ``value``).
    where : callable, optional
        ``frame -> bool Series`` restricting the rows (e.g. one truth preset).

    Returns
    -------
    pandas.DataFrame
        Columns ``a``, ``b``, indexed by the pair keys.
    """
    if where is not None:
        frame = frame[where(frame)]
    ok = frame[(frame["status"] == "ok") & (frame["start"] == "nominal")]
    keys = [k for k in PAIR_KEYS if k in ok.columns]
    a = ok[ok["label"] == label_a].set_index(keys)[value]
    b = ok[ok["label"] == label_b].set_index(keys)[value_b or value]
    return pd.concat({"a": a, "b": b}, axis=1, join="inner")


def _describe(result: dict, what: str) -> str:
    if result["n"] == 0:
        return f"{what}: no successful pairs"
    lo, hi = result["ci"]
    return (f"{what}: median ratio {result['median_ratio']:.3g} (95 % CI {lo:.3g}–{hi:.3g}), "
            f"lower in {result['n_lower']}/{result['n']} pairs, sign test p = {result['p_lower']:.2g} → {result['outcome']}")


def _grouped(frame, label_a, label_b, value, groups: dict, *, value_b=None, alpha=ALPHA):
    outcomes, texts = {}, []
    for name, where in groups.items():
        pairs = paired_values(frame, label_a, label_b, value, value_b=value_b, where=where)
        result = compare(pairs["a"], pairs["b"], alpha=alpha)
        outcomes[name] = result["outcome"]
        texts.append(_describe(result, name))
    return verdict(outcomes), "; ".join(texts), outcomes


def _by_truth(frame):
    return {t: (lambda f, t=t: f["truth"] == t) for t in dict.fromkeys(frame["truth"])}


def _median(frame, label, value="ratio_vs_truth", where=None):
    if where is not None:
        frame = frame[where(frame)]
    values = frame.loc[(frame["label"] == label) & (frame["status"] == "ok") & (frame["start"] == "nominal"), value]
    values = values[np.isfinite(values.astype(float))]
    return float(np.median(values)) if len(values) else float("nan")


# ---------------------------------------------------------------- the claims


def claim_ekf_improves(main, *, alpha=ALPHA) -> dict:
    """The memoir's EKF (P0 = Q = R = 1e-4 I) improves accuracy: Δe after vs before (nominal)."""
    result, text, outcomes = _grouped(main, "ekf-memoir", "ekf-memoir", "val_rms_vs_truth_mm", _by_truth(main),
                                      value_b="val_rms_before_vs_truth_mm", alpha=alpha)
    floor = ", ".join(f"{t}: {_median(main, 'ekf-memoir', where=w):.3g}" for t, w in _by_truth(main).items())
    return {"verdict": result, "measured": f"Δe after / before — {text}. Median Δe / floor after: {floor}.",
            "outcomes": outcomes}


def claim_ekf_pf_improves_further(main, *, alpha=ALPHA) -> dict:
    """EKF+PF is more accurate than the EKF alone (the memoir's pipeline against its EKF)."""
    result, text, outcomes = _grouped(main, "ekf+pf", "ekf-memoir", "val_rms_vs_truth_mm", _by_truth(main), alpha=alpha)
    return {"verdict": result, "measured": f"Δe EKF+PF / EKF — {text}.", "outcomes": outcomes}


NON_GAUSSIAN = ("student-t", "outliers", "laplace")


def claim_pf_non_gaussian(main, *, alpha=ALPHA) -> dict:
    """On non-Gaussian noise the particle methods beat their Kalman counterparts (Δe / floor)."""
    non_gaussian = lambda f: f["noise"].map(noise_name).isin(NON_GAUSSIAN)  # noqa: E731
    outcomes, texts = {}, []
    for a, b in (("ekf+pf", "ekf-memoir"), ("smc", "ekf")):
        _, text, outcome = _grouped(main, a, b, "ratio_vs_truth", {f"{a} vs {b}": non_gaussian}, alpha=alpha)
        outcomes.update(outcome)
        per_noise = ", ".join(
            f"{n}: {_median(main, a, where=lambda f, n=n: f['noise'].map(noise_name) == n):.3g} vs "
            f"{_median(main, b, where=lambda f, n=n: f['noise'].map(noise_name) == n):.3g}"
            for n in dict.fromkeys(main["noise"].map(noise_name)) if n in NON_GAUSSIAN)
        texts.append(f"{text} (median Δe/floor {per_noise})")
    return {"verdict": verdict(outcomes), "measured": "; ".join(texts) + ".", "outcomes": outcomes}


def claim_all_identified(main, n_params: int = 24) -> dict:
    """All 24 parameters are identified: rank of the identification Jacobian of every campaign."""
    campaigns = main.drop_duplicates("data_seed")
    campaigns = campaigns[campaigns["rank"].notna()]
    ranks = campaigns["rank"].astype(int)
    full = int((ranks == n_params).sum())
    result = verdict({i: "better" if rank == n_params else "worse" for i, rank in enumerate(ranks)})
    nulls = sorted({d for dirs in campaigns["null_directions"] for d in dirs})
    cond = campaigns["condition_at_truth"].astype(float)
    at_truth = campaigns["rank_at_truth"].astype(int)
    text = (f"rank at the nominal model {ranks.min()}–{ranks.max()} of {n_params} in {len(ranks)} campaigns "
            f"(full rank in {full}); unidentifiable: {', '.join(nulls) or 'none'}. At the true arms rank "
            f"{at_truth.min()}–{at_truth.max()}, scaled condition number median {np.median(cond):.3g} "
            f"(max {cond.max():.3g}): a direction that is exactly unidentifiable at the nominal model is "
            f"resolved only through the arm's small deviations from it")
    return {"verdict": result, "measured": text + ".", "outcomes": {}}


def claim_eight_suffice(poses, *, reference: str = "lm", factor: float = 2.0) -> dict:
    """Eight measurements suffice: at n = 8, full attainable rank and Δe within ``factor`` of the largest n."""
    outcomes, texts = {}, []
    for truth in dict.fromkeys(poses["truth"]):
        sel = poses[(poses["label"] == reference) & (poses["truth"] == truth) & (poses["status"] == "ok")]
        med = sel.groupby("n_identification")["val_rms_vs_truth_mm"].median().sort_index()
        ranks = poses[poses["truth"] == truth].groupby("n_identification")["rank"].min()
        if 8 not in med.index or len(med) < 2:
            outcomes[truth] = "too few"
            continue
        n_max = med.index.max()
        rank_ok = ranks.get(8) == ranks.max()
        within = med <= factor * med[n_max]
        needed = next((int(n) for n in med.index if within.loc[n:].all()), None)
        outcomes[truth] = "better" if (rank_ok and within[8]) else "worse"
        texts.append(f"{truth}: at n = 8 rank {ranks.get(8)} (max {ranks.max()}), median Δe {med[8]:.3g} mm "
                     f"= {med[8] / med[n_max]:.3g} × the n = {n_max} value ({med[n_max]:.3g} mm); "
                     f"within {factor:g}× from n = {needed}")
    return {"verdict": verdict(outcomes), "measured": f"{reference}: " + "; ".join(texts) + ".", "outcomes": outcomes}


def claim_more_stabilise(poses, *, alpha=ALPHA) -> dict:
    """More measurements stabilise the estimates: parameter error (identifiable part) falls with n."""
    outcomes, texts = {}, []
    for label in dict.fromkeys(poses["label"]):
        for truth in dict.fromkeys(poses["truth"]):
            sel = poses[(poses["label"] == label) & (poses["truth"] == truth) & (poses["status"] == "ok")]
            sel = sel[np.isfinite(sel["param_error_identifiable"].astype(float))]
            name = f"{label}/{truth}"
            if sel["n_identification"].nunique() < 2 or len(sel) < 5:
                outcomes[name] = "too few"
                continue
            rho, p_less = spearmanr(sel["n_identification"], sel["param_error_identifiable"], alternative="less")
            _, p_greater = spearmanr(sel["n_identification"], sel["param_error_identifiable"], alternative="greater")
            outcomes[name] = "better" if p_less < alpha else ("worse" if p_greater < alpha else "no difference")
            med = sel.groupby("n_identification")["param_error_identifiable"].median()
            texts.append(f"{name}: Spearman ρ = {rho:.2f} (p = {p_less:.2g}), median error "
                         f"{med.iloc[0]:.3g} at n = {med.index[0]} → {med.iloc[-1]:.3g} at n = {med.index[-1]}")
    return {"verdict": verdict(outcomes), "measured": "; ".join(texts) + ".", "outcomes": outcomes}


CLAIMS = (
    ("The EKF, with the memoir's tuning, improves the accuracy of the arm",
     "III.7, Figure 24",
     "main study: Δe (III.24) on 100 validation poses against the truth, after ekf-memoir vs before (nominal model), "
     "paired per campaign, per truth preset",
     "holds if Δe after < before with a one-sided sign test p < α in every truth preset; partly in some",
     claim_ekf_improves, "main"),
    ("EKF+PF improves the accuracy further",
     "III.7, Figure 24",
     "main study: Δe of ekf+pf vs ekf-memoir on the same campaigns, per truth preset",
     "holds if EKF+PF is lower with sign test p < α in every truth preset; partly in some",
     claim_ekf_pf_improves_further, "main"),
    ("The particle filter handles non-Gaussian noise better than the EKF",
     "II, Table 1",
     "main study, non-Gaussian noise models: Δe/floor of ekf+pf vs ekf-memoir (the memoir's pair) and smc vs ekf "
     "(the modern pair), paired per campaign",
     "holds if the particle method is lower with sign test p < α for both pairs; partly for one",
     claim_pf_non_gaussian, "main"),
    ("All 24 parameters are identified",
     "III.7, Table 3",
     "rank of the identification Jacobian (III.7) of every campaign (kincal.analysis.identifiability, rtol 1e-9)",
     "holds if the rank is 24 in every campaign; does not hold if in none; partly otherwise",
     claim_all_identified, "main"),
    ("Eight measurements suffice (24 parameters, 3 equations each)",
     "III.7",
     "pose sub-study: n_identification ∈ {8, …, 100}, Gaussian noise, lm (the efficient reference estimator)",
     "holds if at n = 8 the rank is the largest attainable and the median Δe is within 2× of the n = 100 value, "
     "in every truth preset; partly in some",
     claim_eight_suffice, "poses"),
    ("More measurements stabilise the estimates",
     "III.7",
     "pose sub-study: parameter error on the identifiable subspace against n, per method and truth preset",
     "holds if the error falls with n (one-sided Spearman p < α) for every method and truth preset; partly for some",
     claim_more_stabilise, "poses"),
)


def claims_table(sub_studies: dict, *, alpha: float = ALPHA):
    """The claims table: claim → where the memoir makes it → experiment → rule → measured → verdict.

    Parameters
    ----------
    sub_studies : dict of str to DataFrame
        ``"main"`` and ``"poses"`` tables (:func:`~kincal.study.design.run_design`).
    alpha : float

    Returns
    -------
    pandas.DataFrame
    """
    rows = []
    for claim, where, experiment, rule, function, data in CLAIMS:
        frame = sub_studies.get(data)
        if frame is None or len(frame) == 0:
            outcome = {"verdict": "not tested", "measured": f"no {data} sub-study in this run"}
        else:
            kwargs = {"alpha": alpha} if "alpha" in function.__code__.co_varnames else {}
            outcome = function(frame, **kwargs)
        rows.append({"claim": claim, "memoir": where, "experiment": experiment, "rule": rule,
                     "measured": outcome["measured"], "verdict": outcome["verdict"]})
    return pd.DataFrame(rows)


# ---------------------------------------------------------------- Table 1 revisited

FAMILIES = {
    "ekf-memoir": "Kalman (memoir)", "ekf": "Kalman", "iekf": "Kalman", "ukf": "Kalman",
    "pf-memoir": "particle (memoir)", "smc": "particle", "ekf+pf": "particle (memoir)",
    "lse": "least squares", "lm": "least squares", "lm-robust": "least squares",
}

NO_START = {
    "lse": "n/a — linear at the nominal model",
    "ekf-memoir": "n/a — linearised at the nominal model",
    "ekf+pf": "n/a — starts from its EKF",
}


def robustness(main, label: str) -> float:
    """Median over campaigns of (Δe/floor on non-Gaussian noise) / (Δe/floor on Gaussian noise), paired by truth and seed."""
    ok = main[(main["label"] == label) & (main["status"] == "ok") & (main["start"] == "nominal")]
    model = ok["noise"].map(noise_name)
    gauss = ok[model == "gaussian"].set_index(["truth", "seed"])["ratio_vs_truth"]
    other = ok[model.isin(NON_GAUSSIAN)]
    ref = gauss.reindex(pd.MultiIndex.from_frame(other[["truth", "seed"]])).to_numpy(float)
    keep = np.isfinite(ref) & (ref > 0)
    return float(np.median(other["ratio_vs_truth"].to_numpy(float)[keep] / ref[keep])) if keep.any() else float("nan")


def start_sensitivity(main, start, label: str) -> float:
    """Median over campaigns of Δe from a perturbed start / Δe from the nominal start (Gaussian noise)."""
    ok = start[(start["label"] == label) & (start["status"] == "ok")]
    ref = main[(main["label"] == label) & (main["status"] == "ok") & (main["start"] == "nominal")]
    keys = [k for k in PAIR_KEYS if k in ok.columns]
    joined = ok.set_index(keys)["val_rms_vs_truth_mm"].to_frame("perturbed").join(
        ref.set_index(keys)["val_rms_vs_truth_mm"].to_frame("nominal"), how="inner")
    if joined.empty:
        return float("nan")
    return float(np.median(joined["perturbed"] / joined["nominal"]))


def table1(main, start=None, *, methods=("ekf-memoir", "ekf", "iekf", "ukf", "pf-memoir", "smc", "ekf+pf",
                                           "lse", "lm", "lm-robust")):
    """The memoir's Table 1 (EKF against PF, qualitative) with measured columns.

    Columns: family; accuracy, median [IQR] of Δe/floor on Gaussian noise and
    on the non-Gaussian models; robustness (:func:`robustness`: 1 = no worse
    relative to the floor than on Gaussian noise); median run time [s];
    sensitivity to the initial value (:func:`start_sensitivity`: 1 = none);
    failures (of trials).
    """
    gaussian = lambda f: f["noise"].map(noise_name) == "gaussian"  # noqa: E731
    non_gaussian = lambda f: f["noise"].map(noise_name).isin(NON_GAUSSIAN)  # noqa: E731
    rows = []
    present = [m for m in methods if m in set(main["label"])]
    for label in present:
        mine = main[main["label"] == label]

        def quartiles(where):
            v = mine[where(mine) & (mine["status"] == "ok")]["ratio_vs_truth"].astype(float)
            q25, median, q75 = np.quantile(v[np.isfinite(v)], [0.25, 0.5, 0.75]) if np.isfinite(v).any() else [np.nan] * 3
            return quartile_text(median, q25, q75)

        if label in NO_START or start is None:
            sensitivity = NO_START.get(label, "not run")
        else:
            value = start_sensitivity(main, start, label)
            sensitivity = "not run" if not np.isfinite(value) else f"{value:.3g}"
        times = mine.loc[mine["status"] == "ok", "run_time_s"].astype(float)
        rows.append({
            "method": label,
            "family": FAMILIES.get(label, ""),
            "Δe/floor, Gaussian": quartiles(gaussian),
            "Δe/floor, non-Gaussian": quartiles(non_gaussian),
            "robustness (non-Gaussian/Gaussian)": f"{robustness(main, label):.3g}",
            "run time [s]": f"{np.median(times):.3g}" if len(times) else "—",
            "start sensitivity (perturbed/nominal)": sensitivity,
            "failures": f"{int((mine['status'] != 'ok').sum())}/{len(mine)}",
        })
    return pd.DataFrame(rows).set_index("method")
