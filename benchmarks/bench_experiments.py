"""Time of the memoir's experiments (kincal.experiments.run_experiment) per method.

Run:  PYTHONPATH=src python benchmarks/bench_experiments.py [--repeat 2] [--smc-particles 200 400]
Prints the wall-clock time of every method at the default parameters (best of --repeat) and
the whole run, for each SMC particle count, with the smc validation RMS against the truth.
"""

from __future__ import annotations

import argparse
import time
import warnings

from kincal.experiments import run_experiment


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=2)
    parser.add_argument("--smc-particles", type=int, nargs="+", default=[200])
    args = parser.parse_args()
    for n in args.smc_particles:
        best, result = float("inf"), None
        for _ in range(args.repeat):
            start = time.perf_counter()
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                result = run_experiment(smc_particles=n)
            best = min(best, time.perf_counter() - start)
        per_method = ", ".join(f"{k} {v.run_time_s:.2f} s" for k, v in result.results.items())
        print(f"smc_particles={n}: whole run {best:.2f} s ({per_method}); "
              f"smc validation RMS {result.validation_rms('smc'):.4f} mm, floor {result.floor['validation_rms_vs_truth']:.4f} mm")


if __name__ == "__main__":
    main()
