"""Benchmark: positions-only forward kinematics, batched vs one pose at a time.

Run:  python benchmarks/bench_fk.py [--sizes 10000 100000 1000000] [--loop-poses 2000] [--numba] [--repeat 5]

Prints poses per second for the batched path (`kincal.smr_positions`, chunked so
memory stays bounded) and for a plain one-pose-at-a-time loop of 4x4 matrix
products (III.1), measured in the same run, their ratio, and the peak memory
the batched call allocated (tracemalloc).  Numbers, not assertions: the
machines are shared and noisy.

The batched rows use the default kernel (the compiled one; ``KINCAL_KINEMATICS=numpy``
for the numpy reference).  ``--numba`` adds the breakdown of the compiled kernel:
cos+sin per value (the kernel's branch-free sincos against numpy's), then per
pose the trigonometry's share (6 sincos a pose on the 6-joint arm) against
the whole serial kernel and the parallel call, for positions (chunks of
131072, as in ``bench_all.py``), the Jacobian (chunks of 16384) and 10^4
parameter sets at one pose (the bootstrap filter); medians of ``--repeat`` runs,
and the CPU time of the serial kernels (less sensitive to other processes).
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


def _median(function, repeat, clock=time.perf_counter):
    times = []
    for _ in range(repeat):
        start = clock()
        function()
        times.append(clock() - start)
    return float(np.median(times))


def numba_breakdown(robot, rng, repeat) -> None:
    """Trig against chain for the compiled kernels (see the module docstring)."""
    import numba

    from kincal.model import _fast_trig
    from kincal.model import _kinematics_numba as kernel
    from kincal.model.kinematics import identification_jacobian, use_kernel

    if not kernel.AVAILABLE:
        print("numba is not installed: no breakdown")
        return
    x = rng.uniform(-np.pi, np.pi, 6 * (1 << 14))
    c, s = np.empty_like(x), np.empty_like(x)

    @numba.njit
    def sincos_loop(x, c, s):  # the kernel's sincos over an array
        for i in range(x.shape[0]):
            c[i], s[i] = _fast_trig.sincos(x[i])

    sincos_loop(x, c, s)
    fast = _median(lambda: sincos_loop(x, c, s), repeat * 4, time.thread_time) / x.size
    libm = _median(lambda: (np.cos(x, out=c), np.sin(x, out=s)), repeat * 4, time.thread_time) / x.size
    print(f"\nnumba kernel: cos+sin of one value {fast * 1e9:.2f} ns (kernel's sincos, one thread) "
          f"vs {libm * 1e9:.2f} ns (numpy cos + sin)")
    revolute, modified, base, nominal = kernel._chain(robot)
    point = robot.tool_point
    params = np.zeros((1, robot.n_parameters))  # deviations
    print(f"{'case':>34} {'trig ns/pose':>12} {'serial ns/pose':>14} {'serial CPU':>10} {'call M/s':>9}")
    for name, m, jacobian in (("positions, 131072 poses", 1 << 17, False), ("jacobian, 16384 poses", 1 << 14, True)):
        q = rng.uniform(-np.pi, np.pi, size=(m, robot.n_joints))
        pos, jac, out = np.empty((m, 3)), np.empty((m, 3, robot.n_parameters)), np.empty((m, 3))
        n_blocks = -(-m // kernel.BLOCK)
        if jacobian:
            def serial():
                kernel._jacobian_serial(nominal, params, q, revolute, modified, base, point, pos, jac)

            def call():
                identification_jacobian(robot, q)
        else:
            def serial():
                kernel._positions_serial(nominal, params, q, revolute, modified, base, point, out, False, n_blocks)

            def call():
                kincal.smr_positions(robot, q)
        with use_kernel("numba"):
            serial(), call()  # compile or load the cache
            wall = _median(serial, repeat) / m
            cpu = _median(serial, repeat, time.thread_time) / m
            rate = m / _median(call, repeat)
        print(f"{name:>34} {6 * fast * 1e9:>12.1f} {wall * 1e9:>14.1f} {cpu * 1e9:>10.1f} {rate / 1e6:>9.2f}")
    sets = rng.normal(scale=1e-3, size=(10_000, robot.n_parameters))  # deviations
    q1 = rng.uniform(-np.pi, np.pi, size=(1, robot.n_joints))
    kernel.positions(robot, q1, sets, point)
    per_call = _median(lambda: kernel.positions(robot, q1, sets, point), repeat * 4)
    print(f"{'10^4 sets at one pose':>34} {12 * fast * 1e9:>12.1f} {'':>14} {'':>10} "
          f"{sets.shape[0] / per_call / 1e6:>9.2f}   ({per_call * 1e6:.0f} us a call; trig and M/s per set)")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--sizes", type=int, nargs="+", default=[10_000, 100_000, 1_000_000])
    parser.add_argument("--loop-poses", type=int, default=2000, help="poses timed for the loop (rate extrapolates)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--numba", action="store_true", help="also the compiled kernel's trig/chain breakdown")
    parser.add_argument("--repeat", type=int, default=5, help="runs per median in the --numba breakdown")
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
    if args.numba:
        numba_breakdown(robot, rng, args.repeat)


if __name__ == "__main__":
    main()
