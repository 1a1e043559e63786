"""Pose selection (kincal.analysis.observability.select_poses): 50 of 5000 candidates.

Run:  PYTHONPATH=src python benchmarks/bench_pose_selection.py [--candidates 5000] [--n 50] [--repeat 3]
Prints one line per (index, method): the best of --repeat runs, split into the Jacobian and
reduction (done once per pool) and the selection itself, and the number of exchanges.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from kincal.analysis import observability as ob
from kincal.model.error_model import CalibrationModel
from kincal.formats.robots import rs10n
from kincal.simulation.configurations import random_configurations


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--candidates", type=int, default=5000)
    parser.add_argument("--n", type=int, default=50)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--index", nargs="+", default=["O1", "O3", "O5", "V"])
    parser.add_argument("--method", nargs="+", default=["greedy", "exchange"])
    args = parser.parse_args()
    robot = rs10n()
    pool = random_configurations(robot, args.candidates, np.random.default_rng(0))
    for index in args.index:
        for method in args.method:
            best_prep, best_sel, result = np.inf, np.inf, None
            for r in range(args.repeat):
                start = time.perf_counter()
                J = CalibrationModel(robot, pool).jacobian()
                red = ob.reduction(J, robot.parameter_names)
                blocks = red.apply(J)
                middle = time.perf_counter()
                result = ob.select_from_blocks(blocks, args.n, index=index, method=method,
                                               rng=np.random.default_rng(r), reduction_=red)
                end = time.perf_counter()
                best_prep, best_sel = min(best_prep, middle - start), min(best_sel, end - middle)
            print(f"select {args.n} of {args.candidates} index={index:2s} method={method:8s}: "
                  f"Jacobian+reduction {best_prep:.2f} s, selection {best_sel:.2f} s "
                  f"({result.n_exchanges} exchanges, objective {result.objective:.4g})")


if __name__ == "__main__":
    main()
