"""Valid measurement configurations per second (kincal.simulation.configurations).

Run:  PYTHONPATH=src python benchmarks/bench_configurations.py [--n 10000] [--repeat 3]
Prints one line per coverage preset: the best of --repeat runs.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from kincal.formats.robots import rs10n
from kincal.simulation.configurations import random_configurations


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=10_000, help="valid configurations per run")
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--coverage", nargs="+", default=["large", "small"])
    args = parser.parse_args()
    robot = rs10n()
    for coverage in args.coverage:
        best, stats = np.inf, None
        for r in range(args.repeat):
            rng = np.random.default_rng(r)
            start = time.perf_counter()
            _, stats = random_configurations(robot, args.n, rng, coverage=coverage, return_stats=True,
                                             max_candidates=10**9)
            best = min(best, time.perf_counter() - start)
        print(f"rs10n coverage={coverage:5s} n={args.n}: {best:.2f} s, {args.n / best:,.0f} valid configurations/s "
              f"(acceptance {stats['acceptance']:.2%}, {stats['candidates']:,} candidates)")


if __name__ == "__main__":
    main()
