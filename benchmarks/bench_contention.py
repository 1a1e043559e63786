"""Do this machine's cores slow each other down?  One calibration loop alone, then two side by side.

Runs ``calibrate(rs10n(), campaign, "ekf")`` on 100 simulated measurements for
``--seconds`` in one process, then in two processes at once (one per core),
and prints the time per call of each.  On a machine whose cores are
independent the two side-by-side figures equal the one alone; where they are
higher (shared caches, memory bandwidth, a VM's virtual CPUs), no parallel
run — joblib, Dask — can be twice as fast on two cores as on one, whatever
its scheduling.  ``bench_study.py --dask`` prints the same effect on the
study itself (the trials' summed time with 1 and with 2 workers).

    PYTHONPATH=src OPENBLAS_NUM_THREADS=1 python benchmarks/bench_contention.py [--seconds 10]
"""

from __future__ import annotations

import argparse
import multiprocessing
import time


def per_call_ms(seconds: float) -> float:
    """Mean milliseconds per ``ekf`` calibration over ``seconds`` of wall time (after one warm-up call)."""
    from kincal.calibration import calibrate
    from kincal.formats.robots import rs10n
    from kincal.simulation import simulate_campaign

    robot = rs10n()
    ident, _ = simulate_campaign(robot, truth="realistic", n_identification=100, n_validation=1, rng=1)
    calibrate(robot, ident, "ekf", rng=0)
    start, calls = time.perf_counter(), 0
    while time.perf_counter() - start < seconds:
        calibrate(robot, ident, "ekf", rng=0)
        calls += 1
    return (time.perf_counter() - start) / calls * 1e3


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seconds", type=float, default=10.0, help="wall time of each loop")
    args = parser.parse_args(argv)
    alone = per_call_ms(args.seconds)
    with multiprocessing.get_context("spawn").Pool(2) as pool:
        together = pool.map(per_call_ms, [args.seconds, args.seconds])
    again = per_call_ms(args.seconds)
    slowdown = sum(together) / len(together) / ((alone + again) / 2)
    print(f"ekf, 100 measurements: alone {alone:.2f} ms and {again:.2f} ms per call; two side by side "
          f"{together[0]:.2f} and {together[1]:.2f} ms; each {100 * (slowdown - 1):+.0f} % -> two cores give "
          f"at most {2 / slowdown:.2f}x one core's throughput")


if __name__ == "__main__":
    main()
