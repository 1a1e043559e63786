"""``kincal study``: the Monte Carlo study of every method, locally or on a Dask cluster."""

from __future__ import annotations

from pathlib import Path

from kincal.cli.arguments import add_command, add_jobs, add_output, check_output, integer, output_folder, resolve_jobs
from kincal.io.output import check_work_folder

_EPILOG = """\
sizes:
  ci     2 seeds, noise gaussian/student-t/outliers, both truth presets, every method (SMC with 100
         particles), pose sweep n = 8..100 and perturbed-start trials: a few minutes on 2 cores
  book   the full grid with 5 seeds in every sub-study: the default of the book's chapter 6
  full   50 seeds, all five noise models, default particle counts (see the book chapter
         "Monte Carlo verdicts" for the measured cost)

execution:
  --jobs N                  joblib loky workers on this machine (-1: all cores)
  --dask-local N            start a local Dask cluster of N single-threaded worker processes
  --dask-scheduler ADDRESS  run on an existing Dask cluster, e.g. tcp://10.0.0.5:8786; the workers
                            need kincal importable (same environment as this client); results come
                            back to this process, which writes the cache. Start the workers with
                            kincal.study.report.DASK_WORKER_CONFIG (the book's chapter 6 gives it
                            as a Dask configuration file): with Dask's defaults trials cost more

cache and resume: every finished trial is written at once to CACHE/<key>.json (atomically); a rerun
with the same --cache loads the finished trials and runs only the missing ones. A record's file name
is the trial's specification key and a fingerprint of the code it ran (the kincal version and the
source of the method and of the study machinery): after an upgrade or an edited method its trials
run again. A record edited by hand, or a file there that is not a trial record, is an error naming
the file (exit 2).

output: OUT/trials.csv (one row per trial), floor_ratio.csv, failures.csv, run_time.csv, poses.csv,
claims.csv, table1.csv, timing.json, figures floor_ratio/run_time/pose_counts (.png, .svg). OUT
may not contain or be inside the cache. On 130 and 143 the finished trials stay in the cache, the workers are stopped, OUT is untouched.

example:
  kincal study --size ci --jobs 2 --cache runs/study-cache --out runs/study-ci
"""


def add_parser(subparsers) -> None:
    parser = add_command(
        subparsers, "study", run, help="Monte Carlo study: every method x noise model x truth preset x seeds, cached and resumable",
        description="Run the Monte Carlo study of issue 9: simulated campaigns for every noise model, truth preset "
        "and seed, calibrated by every method, each measured against the noise floor; then the summary tables, the "
        "claims table and the memoir's Table 1 revisited.", epilog=_EPILOG)
    parser.add_argument("--size", choices=("ci", "book", "full"), default="ci",
                        help="study size (default: ci)")
    add_jobs(parser, "local joblib workers")
    where = parser.add_mutually_exclusive_group()
    where.add_argument("--dask-scheduler", metavar="ADDRESS", help="address of a running Dask scheduler")
    where.add_argument("--dask-local", type=integer(1, 4096), metavar="N", help="start a local Dask cluster of N workers")
    parser.add_argument("--seeds", type=integer(1, 10_000), metavar="K", help="replicates per cell (default: the size's)")
    parser.add_argument("--base-seed", type=integer(0, 2**63 - 1), default=0, metavar="S",
                        help="first replicate (default: 0)")
    parser.add_argument("--cache", type=Path, required=True, metavar="DIR", help="per-trial cache folder")
    add_output(parser, "OUT", "output folder for tables and figures")
    parser.add_argument("--progress-every", type=integer(1), default=20, metavar="N",
                        help="a progress line on stderr every N finished trials when stderr is not a "
                             "terminal (a terminal gets a progress bar; default: 20)")


def run(args) -> int:
    check_output(args, inputs=[args.cache])
    check_work_folder(args.cache, label="--cache")  # the output policy: a folder, not the sources, cwd or a foreign one
    from kincal.study.report import run_sized_study, write_outputs

    results = run_sized_study(args.size, cache_dir=args.cache, n_jobs=resolve_jobs(args.jobs), base_seed=args.base_seed,
                              dask_scheduler=args.dask_scheduler, dask_local=args.dask_local,
                              progress_every=args.progress_every, seeds=args.seeds,
                              progress_stream=False if args.quiet else None)
    with output_folder(args, inputs=[args.cache]) as tmp:
        written = write_outputs(results, tmp)
    timing = results["timing"]
    failed = int((results["all"]["status"] != "ok").sum())
    print(f"study {args.size}: {timing['trials']} trials ({failed} failed) in {timing['wall_s']:.0f} s wall, "
          f"{timing['trial_time_s']:.0f} s of trial time, {timing['backend']} with {timing['workers']} workers; "
          f"wrote {len(written)} files to {args.out}")
    for _, row in results["claims"].iterrows():
        print(f"  {row['verdict']:>14}  {row['claim']}")
    return 0
