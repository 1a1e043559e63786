"""Validation RMS (vs truth) of ekf/iekf/ukf/smc under the two candidate default priors.

Usage: python benchmarks/prior_default.py [n_seeds]
Candidates: "kalman" = 1 mm / 0.01 rad (the former Kalman default), "particle" = 2 mm / 0.05 rad
(the former particle default, now kincal.calibration.DEFAULT_PRIOR_STD for every method).
Gaussian noise 0.01 mm, 100 identification + 100 validation poses (kincal.study trials, seeds 0..n-1),
truths memoir and realistic; prints the validation RMS against the noise-free positions [mm].

Result (4 seeds, 2026-12-16; mean):
    memoir    ekf   0.2660 | 0.3208     realistic ekf   0.0056 | 0.0056
    memoir    iekf  0.0048 | 0.0048     realistic iekf  0.0056 | 0.0056
    memoir    ukf   0.1631 | 0.0224     realistic ukf   0.0057 | 0.0062
    memoir    smc   0.0049 | 0.0049     realistic smc   0.0055 | 0.0055
"""
import sys
import numpy as np
from kincal.study.spec import trial
from kincal.study.trial import run_trial

CANDIDATES = {"kalman": {"mm": 1.0, "rad": 0.01}, "particle": {"mm": 2.0, "rad": 0.05}}
n_seeds = int(sys.argv[1]) if len(sys.argv) > 1 else 4
for truth in ("memoir", "realistic"):
    for method in ("ekf", "iekf", "ukf", "smc"):
        row = []
        for name, std in CANDIDATES.items():
            # one vocabulary: the same prior_std for a Kalman filter and for smc
            options = {"prior_std": std, **({"n_particles": 200, "max_moves": 10} if method == "smc" else {})}
            vals = []
            for seed in range(n_seeds):
                rec = run_trial(trial("gaussian", truth, method, seed=seed, options=options))
                vals.append(rec["val_rms_vs_truth_mm"] if rec["status"] == "ok" else float("nan"))
            row.append(f"{name}: " + " ".join(f"{v:.4f}" for v in vals) + f" (mean {np.nanmean(vals):.4f})")
        print(f"{truth:9s} {method:5s} | " + " | ".join(row), flush=True)
