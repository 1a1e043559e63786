"""Cost of the Monte Carlo study: measure one replicate of a size, extrapolate to all of it.

Runs every distinct kind of trial of the design once (one seed: every
sub-study × method × noise × truth × pose count), sequentially and without a
cache so each time is one trial on one core, then multiplies the mean time of
each (sub-study, method, n_identification) kind by the number of such trials
in the whole design.  Prints the measured and the extrapolated times.

    PYTHONPATH=src python benchmarks/bench_study.py --size full [--workers 2]
    PYTHONPATH=src python benchmarks/bench_study.py --size ci --dask   # 1 vs 2 Dask workers, measured
    PYTHONPATH=src python benchmarks/bench_study.py --size book --dask --repeat 3   # alternating, medians
"""

from __future__ import annotations

import argparse
import collections
import time

from kincal.study.design import all_trials, design, settings
from kincal.study.engine import run_study


def estimate(size: str = "full", workers: int = 2, progress_every: int = 25) -> dict:
    """Measure one replicate of every trial kind of ``size`` and extrapolate to the whole design.

    Returns
    -------
    dict
        ``size``, ``trials`` (whole design), ``sample_trials``, ``measured_s`` (wall, one core),
        ``sample_trial_time_s``, ``total_trial_time_s`` (extrapolated), ``wall_s`` (on ``workers``
        cores, assuming perfect sharing), ``per_method_s`` (extrapolated trial time by method label).
    """
    full = design(size)
    one = design(size, seeds=1, pose_seeds=1, start_seeds=1)
    sample = all_trials(one)
    start = time.perf_counter()
    frame = run_study(sample, n_jobs=1, progress_every=progress_every)
    measured = time.perf_counter() - start
    kind = lambda s: (s.label, s.n_identification, s.start != "nominal")  # noqa: E731
    mean = frame.assign(kind=[kind(s) for s in sample]).groupby("kind")["trial_time_s"].mean()
    counts = collections.Counter(kind(s) for s in all_trials(full))
    total = sum(mean[k] * n for k, n in counts.items())
    per_method = collections.defaultdict(float)
    for k, n in counts.items():
        per_method[k[0]] += float(mean[k] * n)
    return dict(size=size, trials=sum(counts.values()), sample_trials=len(sample), measured_s=measured,
                sample_trial_time_s=float(frame["trial_time_s"].sum()), total_trial_time_s=float(total),
                workers=int(workers), wall_s=float(total / workers), per_method_s=dict(per_method))


def _warm(module="kincal.study.trial"):
    import importlib

    importlib.import_module(module)
    return True


def dask_speedup(size: str = "ci", workers=(1, 2), seeds: int | None = None, repeat: int = 1) -> dict:
    """Wall time of the trials of ``size`` on a local Dask cluster of each worker count, no cache.

    Each cluster is started and its workers import kincal before the clock
    starts (cluster start-up is not the study's cost); the same trials run on
    every cluster.  With ``repeat`` > 1 the worker counts alternate
    (1, 2, 1, 2, …) so that a slow spell of the shared machine weighs on both,
    and the medians are compared.  Returns ``{"trials", "size", "wall_s":
    {workers: median s}, "walls_s": {workers: [s, …]}, "speedup": wall(1) /
    wall(max)}`` (``speedup`` only when 1 is among ``workers``).
    """
    import statistics

    from distributed import Client, LocalCluster
    from joblib import parallel_backend

    overrides = {} if seeds is None else {"seeds": seeds}
    specs = all_trials(design(size, **overrides))
    walls: dict[int, list[float]] = {int(n): [] for n in workers}
    trial_time: dict[int, list[float]] = {int(n): [] for n in workers}
    for _ in range(max(1, int(repeat))):
        for n in workers:
            with LocalCluster(n_workers=int(n), threads_per_worker=1, processes=True, dashboard_address=None) as cluster, \
                    Client(cluster) as client:
                client.run(_warm)
                with parallel_backend("dask"):
                    start = time.perf_counter()
                    frame = run_study(specs, n_jobs=-1, progress_stream=False)
                    walls[int(n)].append(time.perf_counter() - start)
                trial_time[int(n)].append(float(frame["trial_time_s"].sum()))
    medians = {n: statistics.median(t) for n, t in walls.items()}
    # The trials' own summed time per worker count: if it grows with the workers, the cores slow each
    # other (shared caches, memory bandwidth, a VM's vCPUs) and no scheduler can give a linear speed-up.
    out = {"size": size, "trials": len(specs), "wall_s": medians, "walls_s": walls,
           "trial_time_s": {n: statistics.median(t) for n, t in trial_time.items()}}
    if 1 in medians:
        out["speedup"] = medians[1] / medians[max(medians)]
    return out


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--size", choices=("ci", "book", "full"), default="full")
    parser.add_argument("--workers", type=int, default=2, help="cores the wall time is extrapolated to")
    parser.add_argument("--dask", action="store_true",
                        help="instead: run the trials of --size on a local Dask cluster of 1 and of --workers workers")
    parser.add_argument("--repeat", type=int, default=1, help="with --dask: alternating runs per worker count (medians)")
    args = parser.parse_args(argv)
    if args.dask:
        r = dask_speedup(args.size, workers=(1, args.workers), repeat=args.repeat)
        print(f"size {args.size}, {r['trials']} trials on a local Dask cluster: "
              + ", ".join(f"{n} worker(s) {t:.1f} s (trials' summed time {r['trial_time_s'][n]:.1f} s)"
                          for n, t in r["wall_s"].items())
              + f"; speed-up {r['speedup']:.2f}x")
        return
    r = estimate(args.size, args.workers)
    s = settings(args.size)
    print(f"size {args.size}: {s['seeds']} seeds x {len(s['noises'])} noise models x {len(s['truths'])} truths x "
          f"{len(s['methods'])} methods + pose sweep ({s['pose_seeds']} seeds) + start study ({s['start_seeds']} seeds)")
    print(f"measured: {r['sample_trials']} trials (one replicate) in {r['measured_s']:.0f} s on one core "
          f"({r['sample_trial_time_s']:.0f} s of trial time)")
    total = r["total_trial_time_s"]
    print(f"extrapolated: {r['trials']} trials, {total:.0f} s = {total / 3600:.2f} h of trial time; "
          f"{total / args.workers / 3600:.2f} h wall on {args.workers} cores")
    for label, seconds in sorted(r["per_method_s"].items(), key=lambda kv: -kv[1]):
        print(f"  {label:>11}: {seconds / 3600:6.2f} h")


if __name__ == "__main__":
    main()
