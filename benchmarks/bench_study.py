"""Wall time of the Monte Carlo study, measured: a whole size, and its backends side by side.

Every run goes through :func:`kincal.study.report.run_sized_study` without a cache, as
``kincal study`` does (worker or cluster start-up included): ``--jobs 1`` (one worker, this
process), ``--jobs 2`` (loky) and ``--dask-local 2``.  With ``--dask`` the three alternate
``--repeat`` times (a slow spell of the shared machine weighs on each), each run in a fresh
process (as the commands run: no threads or workers left by the run before), and the best run
of each is kept; the VM's own two-core ceiling (:func:`bench_contention.per_call_ms`: one loop alone,
then two side by side) is printed beside the speed-ups — no scheduler beats it.

    PYTHONPATH=src python benchmarks/bench_study.py --size full                  # the full study, --jobs 2
    PYTHONPATH=src python benchmarks/bench_study.py --size book --dask --repeat 2
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import subprocess
import sys
import time

from kincal.study.report import run_sized_study

#: The execution of each backend: ``run_sized_study`` keywords.
BACKENDS = {"1 worker": {"n_jobs": 1}, "loky 2": {"n_jobs": 2}, "dask-local 2": {"dask_local": 2}}


def measure(size: str = "full", **execution) -> dict:
    """Run every trial of ``size`` once (no cache); ``wall_s``, ``trial_time_s`` (summed), ``trials``, ``failed``."""
    start = time.perf_counter()
    results = run_sized_study(size, cache_dir=None, progress_stream=False, **execution)
    frame = results["all"]
    return {"wall_s": time.perf_counter() - start, "trial_time_s": float(frame["trial_time_s"].sum()),
            "trials": int(len(frame)), "failed": int((frame["status"] != "ok").sum())}


def contention_ceiling(seconds: float = 5.0) -> float:
    """Two cores' throughput over one core's on this machine (``bench_contention``: 2.0 where cores are independent)."""
    from bench_contention import per_call_ms

    alone = per_call_ms(seconds)
    with multiprocessing.get_context("spawn").Pool(2) as pool:
        together = pool.map(per_call_ms, [seconds, seconds])
    return 2 * alone / (sum(together) / 2)


def compare_backends(size: str = "book", repeat: int = 2) -> dict:
    """Best wall time of each of :data:`BACKENDS` over ``repeat`` alternating rounds, the speed-ups and the ceiling.

    Returns
    -------
    dict
        ``size``, ``trials``, ``walls_s`` {backend: [s, …]}, ``wall_s`` {backend: best s},
        ``trial_time_s`` {backend: the trials' summed time in its best run — where it grows with the
        workers, the cores slow each other},
        ``speedup`` {backend: wall("1 worker") / wall}, ``dask_over_loky`` (wall ratio, goal ≤ 1.05),
        ``ceiling`` (:func:`contention_ceiling`).
    """
    runs: dict[str, list[dict]] = {name: [] for name in BACKENDS}
    for _ in range(max(1, int(repeat))):
        for name in BACKENDS:
            command = [sys.executable, __file__, "--size", size, "--backend", name]
            runs[name].append(json.loads(subprocess.run(command, check=True, capture_output=True, text=True).stdout))
    fastest = {name: min(r, key=lambda run: run["wall_s"]) for name, r in runs.items()}
    best = {name: run["wall_s"] for name, run in fastest.items()}
    return {"size": size, "trials": fastest["1 worker"]["trials"], "wall_s": best,
            "walls_s": {name: [run["wall_s"] for run in r] for name, r in runs.items()},
            "trial_time_s": {name: run["trial_time_s"] for name, run in fastest.items()},
            "speedup": {name: best["1 worker"] / t for name, t in best.items()},
            "dask_over_loky": best["dask-local 2"] / best["loky 2"], "ceiling": contention_ceiling()}


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--size", choices=("ci", "book", "full"), default="full")
    parser.add_argument("--jobs", type=int, default=2, help="loky workers of the whole-size run")
    parser.add_argument("--dask", action="store_true",
                        help="instead: 1 worker, loky --jobs 2 and --dask-local 2 on --size, alternating")
    parser.add_argument("--repeat", type=int, default=2, help="with --dask: rounds (the best run is kept)")
    parser.add_argument("--backend", choices=BACKENDS, help="one run of --size with this backend, as JSON")
    args = parser.parse_args(argv)
    if args.backend:
        print(json.dumps(measure(args.size, **BACKENDS[args.backend])))
        return
    if args.dask:
        r = compare_backends(args.size, args.repeat)
        print(f"size {args.size}, {r['trials']} trials, best of {args.repeat}: "
              + ", ".join(f"{name} {t:.1f} s ({r['speedup'][name]:.2f}x, trials' summed time "
                          f"{r['trial_time_s'][name]:.1f} s)" for name, t in r["wall_s"].items())
              + f"; dask-local 2 / loky 2 = {r['dask_over_loky']:.3f}; this machine's two-core ceiling "
                f"{r['ceiling']:.2f}x")
        return
    r = measure(args.size, n_jobs=args.jobs)
    print(f"size {args.size}: {r['trials']} trials ({r['failed']} failed) in {r['wall_s']:.1f} s wall on "
          f"{args.jobs} workers, {r['trial_time_s']:.1f} s of trial time")


if __name__ == "__main__":
    main()
