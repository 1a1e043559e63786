"""Benchmark: positions-only forward kinematics, batched vs one pose at a time.

Run:  python benchmarks/bench_fk.py [--sizes 10000 100000 1000000] [--loop-poses 2000]

Prints poses per second for the batched path (`kincal.smr_positions`, chunked so
memory stays bounded) and for a plain one-pose-at-a-time loop of 4x4 matrix
products (III.1), measured in the same run, their ratio, and the peak memory
the batched call allocated (tracemalloc).  Numbers, not assertions: the
machines are shared and noisy.
"""

from __future__ import annotations

import argparse
import time
import tracemalloc

import numpy as np

import kincal


def _link(alpha, a, theta, d):
    ca, sa, ct, st = np.cos(alpha), np.sin(alpha), np.cos(theta), np.sin(theta)
    # RotX(alpha) TransX(a) RotZ(theta) TransZ(d), Craig's (III.1)
    return np.array(
        [[ct, -st, 0.0, a], [st * ca, ct * ca, -sa, -sa * d], [st * sa, ct * sa, ca, ca * d], [0.0, 0.0, 0.0, 1.0]]
    )


def loop_positions(robot, q):
    """The reference an engineer would write first: one pose, one 4x4 product per link."""
    out = np.empty((q.shape[0], 3))
    tool = np.append(robot.smr, 1.0)
    for k in range(q.shape[0]):
        T = np.eye(4)
        for i in range(robot.n_joints):
            alpha, a, d, theta = robot.dh[i]
            T = T @ _link(alpha, a, theta + q[k, i], d)
        out[k] = (T @ tool)[:3]
    return out


def best_of(function, repeat):
    best = np.inf
    for _ in range(repeat):
        start = time.perf_counter()
        function()
        best = min(best, time.perf_counter() - start)
    return best


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--sizes", type=int, nargs="+", default=[10_000, 100_000, 1_000_000])
    parser.add_argument("--loop-poses", type=int, default=2000, help="poses timed for the loop (rate extrapolates)")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    robot = kincal.rs10n()
    rng = np.random.default_rng(args.seed)
    q_loop = rng.uniform(-np.pi, np.pi, size=(args.loop_poses, 6))
    loop_time = best_of(lambda: loop_positions(robot, q_loop), 3)
    loop_rate = args.loop_poses / loop_time
    np.testing.assert_allclose(loop_positions(robot, q_loop[:50]), kincal.smr_positions(robot, q_loop[:50]), atol=1e-9)
    print(f"one-pose-at-a-time 4x4 loop: {loop_rate:,.0f} poses/s ({args.loop_poses} poses timed)")
    print(f"{'poses':>10} {'batched poses/s':>16} {'ratio vs loop':>14} {'peak MiB':>9}")
    for size in args.sizes:
        q = rng.uniform(-np.pi, np.pi, size=(size, 6))
        # Poses are the batch axis here; chunk by rows of q to bound memory.
        chunk = 1 << 17

        def batched():
            out = np.empty((size, 3))
            for start in range(0, size, chunk):
                out[start : start + chunk] = kincal.smr_positions(robot, q[start : start + chunk])
            return out

        seconds = best_of(batched, 3)
        tracemalloc.start()
        batched()
        peak = tracemalloc.get_traced_memory()[1] / 2**20
        tracemalloc.stop()
        rate = size / seconds
        print(f"{size:>10,} {rate:>16,.0f} {rate / loop_rate:>13.0f}x {peak:>9.1f}")


if __name__ == "__main__":
    main()
