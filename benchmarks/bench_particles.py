"""Benchmark: 10^4 particles through 100 measurements (10^6 pose evaluations).

Runs the memoir's bootstrap filter (:func:`kincal.particles.bootstrap_filter`,
Gaussian weight (III.20), random walk U, systematic resampling) on a simulated
RS10N campaign in the same process:

* **batched** — at measurement k the positions of all N particles at pose k
  come from one call ``smr_positions(robot, q[k:k+1], particles (N, 24))``
  (chunked by ``kinematics.DEFAULT_CHUNK`` evaluations to bound memory); the
  default kernel (compiled; ``KINCAL_KINEMATICS=numpy`` for the reference) and the
  filter's counter-based random walk;
* **loop** — the same filter with the positions computed one particle at a
  time (``smr_positions(robot, q[k:k+1], particles[i])``).  The loop is timed
  on a subset of the particles and extrapolated linearly to N (its cost is
  N independent calls); the script says so in its output.

Prints wall time, peak traced memory (tracemalloc, numpy buffers included) and
the speed-up.  Usage::

    PYTHONPATH=src python benchmarks/bench_particles.py [--particles 10000] [--poses 100] [--loop-particles 100]
        [--repeats 3]
"""

from __future__ import annotations

import argparse
import time
import tracemalloc
import warnings

import numpy as np

from kincal.model.kinematics import DEFAULT_CHUNK, smr_positions
from kincal.particles import Gaussian, ParticleCollapseWarning, PositionLikelihood, bootstrap_filter
from kincal.formats.robots import rs10n
from kincal.simulation import simulate_campaign


def bootstrap_benchmark(particles=10_000, poses=100, loop_particles=100, repeats=3, seed=0, memory=True) -> dict:
    """Time the batched bootstrap filter, its kinematics alone and the one-particle loop (extrapolated).

    Returns
    -------
    dict
        ``batched_s`` (best of ``repeats``), ``batched_times_s``, ``fk_s``, ``loop_s`` (extrapolated to
        ``particles``), ``loop_measured_s``, ``loop_particles``, ``peak_batched_mib``, ``peak_loop_mib``.
    """
    robot = rs10n()
    ident, _ = simulate_campaign(robot, truth="realistic", n_identification=poses, n_validation=1, rng=seed)
    q, measured = ident.joints, ident.positions
    like = PositionLikelihood(cov=1e-4)
    n, m = int(particles), q.shape[0]
    start = Gaussian(np.zeros(robot.n_parameters), np.diag(np.where(np.array(robot.parameter_units) == "mm", 0.04, 1e-6)))

    def batched(k, x):
        return like(measured[k] - smr_positions(robot, q[k : k + 1], x)[:, 0, :])

    def looped(k, x):
        out = np.empty(x.shape[0])
        for i in range(x.shape[0]):
            out[i] = like(measured[k] - smr_positions(robot, q[k : k + 1], x[i])[0])
        return out

    def run(evaluate, n_particles):
        rng = np.random.default_rng(seed)
        cloud = start.sample(n_particles, rng)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ParticleCollapseWarning)
            return bootstrap_filter(evaluate, m, cloud, rng, process_cov=1e-8)

    run(batched, 1000)  # warm-up (imports, compilation or the on-disk cache; above the kernels' parallel threshold)
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        run(batched, n)
        times.append(time.perf_counter() - t0)
    t_batched = min(times)
    peak_batched = np.nan
    if memory:
        tracemalloc.start()
        run(batched, n)
        _, peak_batched = tracemalloc.get_traced_memory()
        tracemalloc.stop()

    # Kinematics alone (the 10^6 pose evaluations without the filter's bookkeeping).
    x = start.sample(n, np.random.default_rng(1))
    t0 = time.perf_counter()
    for k in range(m):
        smr_positions(robot, q[k : k + 1], x)
    t_fk = time.perf_counter() - t0

    n_loop = min(loop_particles, n)
    t0 = time.perf_counter()
    run(looped, n_loop)
    t_loop_subset = time.perf_counter() - t0
    t_loop = t_loop_subset * n / n_loop
    peak_loop = np.nan
    if memory:
        tracemalloc.start()
        run(looped, n_loop)
        _, peak_loop = tracemalloc.get_traced_memory()
        tracemalloc.stop()
    return dict(particles=n, poses=m, batched_s=t_batched, batched_times_s=times, fk_s=t_fk, loop_s=t_loop,
                loop_measured_s=t_loop_subset, loop_particles=n_loop, peak_batched_mib=peak_batched / 2**20,
                peak_loop_mib=peak_loop / 2**20)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--particles", type=int, default=10_000)
    parser.add_argument("--poses", type=int, default=100)
    parser.add_argument("--loop-particles", type=int, default=100, help="particles timed in the one-at-a-time loop")
    parser.add_argument("--repeats", type=int, default=3, help="batched runs (best time reported)")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    r = bootstrap_benchmark(args.particles, args.poses, args.loop_particles, args.repeats, args.seed)
    n, m, n_loop = r["particles"], r["poses"], r["loop_particles"]
    t_batched, t_fk, t_loop, t_loop_subset = r["batched_s"], r["fk_s"], r["loop_s"], r["loop_measured_s"]
    peak_batched, peak_loop = r["peak_batched_mib"] * 2**20, r["peak_loop_mib"] * 2**20
    evals = n * m
    print(f"bootstrap filter, RS10N, {n} particles x {m} measurements = {evals:.3g} pose evaluations")
    print(f"  chunk bound: {DEFAULT_CHUNK} evaluations per numpy pass")
    print(f"  batched : {t_batched:8.3f} s  (best of {args.repeats}; {1e6 * t_batched / evals:.2f} us/evaluation)"
          f"   peak traced memory {peak_batched / 2**20:7.1f} MiB")
    print(f"            of which forward kinematics alone: {t_fk:.3f} s")
    print(f"            all runs: {', '.join(f'{t:.3f}' for t in r['batched_times_s'])} s")
    print(f"  loop    : {t_loop:8.1f} s  EXTRAPOLATED from {n_loop} particles ({t_loop_subset:.2f} s measured) x {n / n_loop:g}"
          f"   peak traced memory {peak_loop / 2**20:7.1f} MiB (for {n_loop} particles)")
    print(f"  speed-up: {t_loop / t_batched:8.0f} x   (targets: batched < 2 s, speed-up >= 50 x)")


if __name__ == "__main__":
    main()
