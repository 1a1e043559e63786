"""Validation RMS (vs truth) of ekf/iekf/ukf/smc under the two candidate default priors.

Usage: python benchmarks/prior_default.py [n_seeds]
Candidates: "kalman" = 1 mm / 0.01 rad (old Kalman default), "particle" = 2 mm / 0.05 rad (old particle default).
Gaussian noise 0.01 mm, 100 identification + 100 validation poses, truths memoir and realistic.
"""
import sys
import numpy as np
from kincal.robot import load_robot
from kincal.study.spec import trial
from kincal.study.trial import run_trial

CANDIDATES = {"kalman": {"mm": 1.0, "rad": 0.01}, "particle": {"mm": 2.0, "rad": 0.05}}
units = np.array(load_robot("rs10n").parameter_units)
n_seeds = int(sys.argv[1]) if len(sys.argv) > 1 else 4
for truth in ("memoir", "realistic"):
    for method in ("ekf", "iekf", "ukf", "smc"):
        row = []
        for name, std in CANDIDATES.items():
            sd = np.where(units == "mm", std["mm"], std["rad"])
            if method == "smc":
                options = {"prior_cov": (sd**2).tolist(), "n_particles": 200, "max_moves": 10}
            else:
                options = {"prior_std": sd.tolist()}
            vals = []
            for seed in range(n_seeds):
                rec = run_trial(trial("gaussian", truth, method, seed=seed, options=options))
                vals.append(rec["val_rms_vs_truth_mm"] if rec["status"] == "ok" else float("nan"))
            row.append(f"{name}: " + " ".join(f"{v:.4f}" for v in vals) + f" (mean {np.nanmean(vals):.4f})")
        print(f"{truth:9s} {method:5s} | " + " | ".join(row), flush=True)
