"""The conclusions of chapter 4, in words chosen from the numbers, and the thresholds that choose them.

:func:`conclusions` turns an :class:`~kincal.experiments.result.ExperimentResult` into
the numbers and sentence fragments the chapter's prose glues in
(``notebooks/04_rs10n_experiments``), so the text stays true when the
parameters change.  Every comparison that picks a sentence uses one of the
constants below; :func:`thresholds_table` lists them for the book, so the page
that explains them cannot drift from the code.
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd

from kincal.experiments.parameters import DEFAULTS, MEMOIR_EKF, MEMOIR_EKF_PF, TABLE3_STEMS
from kincal.simulation import parse_noise

__all__ = ["ABOVE_FLOOR_RATIO", "CLAIM_IMPROVES_RATIO", "CLAIM_WORSE_RATIO", "EKF_IMPROVES_RATIO",
           "LINEARISATION_NOISE_RATIO", "PRIOR_TOO_NARROW_SIGMAS", "REPRODUCED_MAX_MM", "REPRODUCED_MAX_RAD",
           "CAMPAIGN_PARAMETERS", "PAGE_TITLE", "THRESHOLDS", "Z_WITHIN", "conclusions", "page_values",
           "thresholds_table"]

# The thresholds that pick the chapter's sentences; why each value: THRESHOLDS below (shown in the book).
#: EKF+PF validation RMS below this × the EKF's: the particle filter improves on the EKF.
CLAIM_IMPROVES_RATIO = 0.95
#: EKF+PF validation RMS above this × the EKF's: it makes the EKF worse (between the two: unchanged).
CLAIM_WORSE_RATIO = 1.05
#: EKF validation RMS below this × the nominal model's: the EKF improves on the nominal model.
EKF_IMPROVES_RATIO = 0.95
#: Best validation RMS below this × the noise floor: the best method is at the floor.
ABOVE_FLOOR_RATIO = 1.5
#: Largest |estimate − truth| / σ over the well-identified directions below this: within its uncertainty.
Z_WITHIN = 4.0
#: Largest true length deviation beyond this many prior σ: the memoir's prior is too narrow.
PRIOR_TOO_NARROW_SIGMAS = 5.0
#: Median linearisation error above this × the tracker σ: the linearisation at nominal matters.
LINEARISATION_NOISE_RATIO = 3.0
#: Largest length difference [mm] from the published EKF column for it to count as reproduced.
REPRODUCED_MAX_MM = 0.05
#: Largest angle difference [rad] from the published EKF column for it to count as reproduced.
REPRODUCED_MAX_RAD = 0.005

#: Every threshold: name, value, meaning, why that value (for :func:`thresholds_table` and the book).
THRESHOLDS = (
    ("CLAIM_IMPROVES_RATIO", CLAIM_IMPROVES_RATIO,
     "EKF+PF validation RMS below this × the EKF's: the particle filter improves on the EKF",
     "a change under 5 % is no improvement worth a claim; the memoir claims a clear one"),
    ("CLAIM_WORSE_RATIO", CLAIM_WORSE_RATIO,
     "EKF+PF validation RMS above this × the EKF's: it makes the EKF worse (between the two: unchanged)",
     "the same 5 % band, on the other side"),
    ("EKF_IMPROVES_RATIO", EKF_IMPROVES_RATIO,
     "EKF validation RMS below this × the nominal model's: the EKF improves on the nominal model",
     "the same 5 % margin as the claim"),
    ("ABOVE_FLOOR_RATIO", ABOVE_FLOOR_RATIO,
     "best validation RMS below this × the noise floor: the best method is at the floor",
     "one campaign's RMS scatters by 15 % (one σ) or more around the expected floor; 1.5 is about 3 σ"),
    ("Z_WITHIN", Z_WITHIN,
     "largest |estimate − truth| / σ over the well-identified directions below this: within its uncertainty",
     "23 consistent standard normal errors exceed 4 together with probability ≈ 0.15 %"),
    ("PRIOR_TOO_NARROW_SIGMAS", PRIOR_TOO_NARROW_SIGMAS,
     "largest true length deviation beyond this many prior σ: the memoir's prior is too narrow",
     "a Gaussian prior puts 6e-7 of its mass beyond 5 σ"),
    ("LINEARISATION_NOISE_RATIO", LINEARISATION_NOISE_RATIO,
     "median linearisation error above this × the tracker σ: the linearisation at nominal matters",
     "beyond 3 σ (probability 0.3 %) the model error is no longer hidden in the noise"),
    ("REPRODUCED_MAX_MM", REPRODUCED_MAX_MM,
     "largest length difference [mm] from the published EKF column for it to count as reproduced",
     "5 × the tracker σ; the memoir's random draws are unpublished, so its digits cannot be matched"),
    ("REPRODUCED_MAX_RAD", REPRODUCED_MAX_RAD,
     "largest angle difference [rad] from the published EKF column for it to count as reproduced",
     "0.29°, about 5 mm at 1 m reach: a looser test than the length one"),
)


def thresholds_table():
    """The thresholds of the conclusions, one row each (``constant``, ``value``, ``meaning``, ``why``): a DataFrame."""
    return pd.DataFrame([{"constant": name, "value": value, "meaning": meaning, "why": why}
                         for name, value, meaning, why in THRESHOLDS])


def conclusions(result) -> dict:
    """Numbers and sentence fragments, chosen from the numbers, for the chapter's prose.

    Parameters
    ----------
    result : kincal.experiments.result.ExperimentResult

    Returns
    -------
    dict
        Numbers (``*_rms_mm``, ratios, ranks, largest differences) and
        ``*_verdict`` / ``*_text`` fragments (Markdown), every one computed, so the
        text stays true when the parameters change.
    """
    ekf, pf = result.validation_rms(MEMOIR_EKF), result.validation_rms(MEMOIR_EKF_PF)
    before = result.validation_rms("before")
    best = result.best_method()
    floor = result.floor["validation_rms_vs_truth"]
    c = {"noise": result.config["noise"], "before_rms_mm": before, "ekf_rms_mm": ekf, "ekfpf_rms_mm": pf,
         "ekfpf_over_ekf": pf / ekf, "best_method": best, "best_rms_mm": result.validation_rms(best),
         "floor_rms_mm": floor, "best_over_floor": result.validation_rms(best) / floor if floor > 0 else float("nan"),
         "ekf_over_floor": ekf / floor if floor > 0 else float("nan")}
    if pf < CLAIM_IMPROVES_RATIO * ekf:
        c["claim_verdict"] = "holds: the particle filter reduces the EKF's validation error"
    elif pf <= CLAIM_WORSE_RATIO * ekf:
        c["claim_verdict"] = "does not hold: the particle filter leaves the EKF's validation error essentially unchanged"
    else:
        c["claim_verdict"] = "fails: the particle filter makes the EKF's validation error worse"
    c["claim_holds"] = bool(pf < CLAIM_IMPROVES_RATIO * ekf)
    c["ekf_improves"] = bool(ekf < before)
    c["ekf_verdict"] = ("improves on the nominal model" if ekf < EKF_IMPROVES_RATIO * before else
                        "does not improve on the nominal model")
    ratio = c["best_over_floor"]
    if not math.isfinite(ratio):
        c["best_verdict"] = f"`{best}` has the smallest validation error (the noise has no finite variance, so no floor)"
    elif ratio < ABOVE_FLOOR_RATIO:
        c["best_verdict"] = (f"`{best}` is at the noise floor ({ratio:.2f} × the expected floor; one campaign's "
                             "error scatters around that expectation)")
    else:
        c["best_verdict"] = f"`{best}` has the smallest validation error but stays {ratio:.1f} × above the noise floor"
    z = result.identifiable_error(best)
    c.update(best_max_abs_z=z["max_abs_z"], best_rank_z=z["rank"],
             best_within_4sigma=bool(z["max_abs_z"] is not None and z["max_abs_z"] < Z_WITHIN))
    c["best_z_verdict"] = (
        f"within {z['max_abs_z']:.1f} of its stated standard deviations of the truth on each of the "
        f"{z['rank']} well-identified directions" if c["best_within_4sigma"] else
        "further from the truth than its stated uncertainty allows on some well-identified direction "
        f"(largest |error|/σ = {z['max_abs_z']:.1f})" if z["max_abs_z"] is not None else "without a covariance to check")

    model = parse_noise(result.config["noise"]).describe()["model"]
    c["noise_kind"] = "Gaussian" if model in ("gaussian", "tracker") else f"non-Gaussian ({model})"
    c.update(_particle_filter(result))
    better = [(k, result.validation_rms(k)) for k in result.results if k not in (MEMOIR_EKF, MEMOIR_EKF_PF)
              and result.validation_rms(k) < CLAIM_IMPROVES_RATIO * ekf]
    c["improvers_text"] = (
        "what does reduce it on the same data is " + ", ".join(f"`{k}` ({v:.3g} mm)" for k, v in sorted(better, key=lambda kv: kv[1]))
        if better else "none of the comparison methods does better than the memoir's EKF on these data")
    c.update(_table3_comparison(result.table3()))
    c.update(_identifiability(result))
    c.update(_tuning_and_linearisation(result))
    return c


def _particle_filter(result) -> dict:
    """Whether the EKF+PF pipeline's particle cloud collapsed (``pf_*``)."""
    d = result.results[MEMOIR_EKF_PF].diagnostics.family
    n_particles = result.config["n_particles"]
    if result.config["particle_method"] != "pf-memoir":
        return {"pf_collapsed": False, "pf_min_distinct": None,
                "pf_verdict": "stays diverse: the tempered SMC sampler moves its particles at every step"}
    few = d.min_distinct
    # n // 100: the filter's collapse threshold (kincal.particles.bootstrap_filter, collapse_fraction 0.01)
    return {"pf_collapsed": bool(d.collapsed), "pf_min_distinct": few, "pf_verdict": (
        f"collapses: at some step only {few} distinct particle{'s' if few != 1 else ''} of "
        f"{n_particles} survive{'s' if few == 1 else ''}, so the estimate is the EKF "
        "estimate plus a random walk, not a posterior mean"
        if d.collapsed else f"stays diverse (no step leaves fewer than {n_particles // 100} distinct particles)")}


def _table3_comparison(t) -> dict:
    """Largest differences of Table 3's columns (``*_vs_published``, ``*_vs_truth``, ``published_gap``)."""
    c = {}
    mm = [s for s in TABLE3_STEMS if s.endswith("_mm")]
    rad = [s for s in TABLE3_STEMS if s.endswith("_rad")]
    for key, prefix, ref in (("ekf_vs_published", "ekf", "published_ekf"), ("ekfpf_vs_published", "ekfpf", "published_ekfpf"),
                             ("ekf_vs_truth", "ekf", "truth"), ("ekfpf_vs_truth", "ekfpf", "truth"),
                             ("published_gap", "published_ekf", "published_ekfpf")):
        diff = {s: (t[f"{prefix}_{s}"] - t[f"{ref}_{s}"]).abs().max() for s in TABLE3_STEMS}
        c[f"{key}_max_mm"] = float(max(diff[s] for s in mm))
        c[f"{key}_max_rad"] = float(max(diff[s] for s in rad))
    reproduced = c["ekf_vs_published_max_mm"] < REPRODUCED_MAX_MM and c["ekf_vs_published_max_rad"] < REPRODUCED_MAX_RAD
    c["ekf_reproduced"] = bool(reproduced)
    c["ekf_reproduced_verdict"] = ("reproduces the published EKF column" if reproduced else
                                   "does not reproduce the published EKF column")
    return c


def _identifiability(result) -> dict:
    """Rank, null directions, Δθ6 and Δd2 + Δd3 (``rank_*``, ``null_*``, ``theta6_*``, ``d2_plus_d3_*``)."""
    names = result.names
    nominal = result.identifiability["nominal"]
    nulls = nominal.null_directions()
    c = {"rank_nominal": int(nominal.rank), "null_directions": nulls,
         "null_text": ", ".join(f"Δ({d})" for d in nulls) or "none",
         "theta6_visible": not any(dir_.strip() == "theta6" for dir_ in nulls)}
    c["theta6_verdict"] = (
        "the SMR sits off the joint-6 axis, so Δθ6 moves the measured point and is identified"
        if c["theta6_visible"] else
        "the SMR sits on the joint-6 axis, so Δθ6 moves no measured point and cannot be identified")
    at_truth = result.identifiability["truth"]
    sv = at_truth.singular_values[: at_truth.rank]
    ekf_est = result.results[MEMOIR_EKF].estimate
    return {**c, "rank_truth": int(at_truth.rank), "weakest_truth": at_truth.weakest_direction(),
            "weakest_truth_ratio": float(sv[-1] / sv[-2]) if sv.size >= 2 else float("nan"),
            "d2_plus_d3_truth": float(result.truth[names.index("d2")] + result.truth[names.index("d3")]),
            "d2_plus_d3_ekf": float(ekf_est[names.index("d2")] + ekf_est[names.index("d3")])}


def _tuning_and_linearisation(result) -> dict:
    """The memoir's prior against the truth's size, and the linearisation error against the noise."""
    units = np.asarray(result.units)
    sigma0 = math.sqrt(result.config["ekf_p0"])
    c = {"p0_sigma": sigma0}
    for unit in ("mm", "rad"):
        c[f"truth_max_{unit}"] = float(np.abs(result.truth[units == unit]).max()) if np.any(units == unit) else 0.0
    c.update(truth_mm_in_prior_sigma=c["truth_max_mm"] / sigma0, truth_rad_in_prior_sigma=c["truth_max_rad"] / sigma0)
    c["tuning_verdict"] = (
        f"the prior puts the largest true length deviation {c['truth_mm_in_prior_sigma']:.0f} σ away"
        if c["truth_mm_in_prior_sigma"] > PRIOR_TOO_NARROW_SIGMAS else "the prior is wide enough for the true deviations")
    c.update(linearisation_median_mm=float(result.linearisation["median"]),
             linearisation_max_mm=float(result.linearisation["max"]),
             linearisation_over_noise=float(result.linearisation["median"]) / math.sqrt(result.config["ekf_r"]))
    c["linearisation_verdict"] = (
        f"the linearisation at nominal errs by {c['linearisation_median_mm']:.2g} mm (median) — "
        f"{c['linearisation_over_noise']:.0f} times the tracker noise the filter is told about"
        if c["linearisation_over_noise"] > LINEARISATION_NOISE_RATIO else
        f"the linearisation error ({c['linearisation_median_mm']:.2g} mm median) is below the noise")
    return c


#: The page title of chapter 4; a run with other noise names it.
PAGE_TITLE = "The memoir's experiments, re-run: Table 3 and Figures 23–24"

#: The parameters that make the simulated campaign (with the defaults: the canonical one).
CAMPAIGN_PARAMETERS = ("seed", "truth", "noise", "n_identification", "n_validation", "smr_offset_mm")


def page_values(config: dict) -> dict:
    """The run's parameters as the chapter's prose glues them (Markdown fragments and numbers).

    Parameters
    ----------
    config : dict
        Normalised parameters (:func:`~kincal.experiments.parameters.check_parameters`).

    Returns
    -------
    dict
        ``page_title``, ``noise_spec``, ``seed``, ``n_identification``, ``n_validation``,
        ``truth_preset``, ``smr_text``, ``particle_method_name``, ``n_particles``, ``p0``,
        ``q``, ``r`` and ``canonical_text`` (a sentence when the campaign is the canonical
        ``data/campaigns/rs10n-memoir``, empty otherwise).
    """
    canonical = all(config[k] == DEFAULTS[k] for k in CAMPAIGN_PARAMETERS)
    default_noise = config["noise"] == DEFAULTS["noise"]
    return {
        "page_title": PAGE_TITLE if default_noise else f"{PAGE_TITLE}, with {config['noise']} noise",
        "noise_spec": f"`{config['noise']}`", "seed": config["seed"], "n_identification": config["n_identification"],
        "n_validation": config["n_validation"], "truth_preset": f"`{config['truth']}`",
        "smr_text": "(" + ", ".join(f"{v:g}" for v in config["smr_offset_mm"]) + ")",
        "particle_method_name": f"`{config['particle_method']}`", "n_particles": config["n_particles"],
        "p0": config["ekf_p0"], "q": config["ekf_q"], "r": config["ekf_r"],
        "canonical_text": "These are the settings of the canonical campaign `data/campaigns/rs10n-memoir`, so the data "
                          "are that campaign (a test checks they are identical)." if canonical else "",
    }
