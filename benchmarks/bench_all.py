"""Every performance figure of issues 18 and 28 beside its reference, in one run, as ratios; JSON and a scaling plot.

Run::

    PYTHONPATH=src python benchmarks/bench_all.py [--repeat 5] [--json out.json] [--plot scaling.png]
                                                  [--blas-threads 1] [--quick] [--smc-reference] [--study]
                                                  [--dask] [--run-json runs/NAME/run.json]

What is measured (each figure ``--repeat`` times; median, best and spread are
printed; ratios are of medians, with the range best/worst in brackets):

* identification methods on 100 measurements (RS10N, realistic truth,
  σ = 0.01 mm; :func:`kincal.calibration.calibrate`, diagnostics included),
  each beside its reference: ``lm`` beside plain scipy ``least_squares(method="lm")``,
  the filters beside filterpy's EKF/UKF on the same per-pose kinematics
  (from ``bench_methods.py``), ``smc`` and ``ekf+pf`` (with ``smc``) beside
  ``lm``; validation RMS against the truth beside ``lm``'s;
  ``--smc-reference`` also times the former prior-started sampler
  (``initialisation="reference"``, tens of seconds) in the same run;
* the bootstrap particle filter, 10^4 particles × 100 measurements, beside the
  one-particle loop (extrapolated, from ``bench_particles.py``);
* positions-only forward kinematics and the identification Jacobian [poses/s]
  beside the one-pose 4×4 loop (from ``bench_fk.py``), the compiled kernel
  beside the numpy reference, and the first compiled calls of a fresh
  process (numba's on-disk cache);
* cost against the number of poses (10^2–10^5), particles (10^2–10^5; one
  likelihood pass over 100 poses, and one bootstrap step at one pose) and
  joints (2–12, random modified-DH arms, 10^5 poses), drawn in ``--plot``;
* with ``--study``: the full Monte Carlo study, run with ``--jobs 2`` (minutes);
* with ``--dask``: a study size (``--dask-size``, default ``book``) with one worker,
  loky ``--jobs 2`` and ``--dask-local 2``, alternating, beside the machine's two-core
  ceiling (``bench_study.py --dask``);
* with ``--run-json runs/NAME/run.json``: the notebook seconds of that
  ``kincal reproduce`` run;
* last, every goal of issue 28 beside this run's figure and the ratio
  (``goals`` in the JSON; a goal whose section did not run says so).

BLAS threads: every matrix here is 3×3 to 24×24, where a threaded BLAS only
adds synchronisation — on a busy machine, milliseconds per call.  The run
sets ``--blas-threads`` (default 1; 0 leaves the environment alone) *before*
numpy is imported, for ours and the references alike, and prints it.

The identification methods use the default kernel (the compiled one;
``KINCAL_KINEMATICS=numpy`` runs them on the numpy reference); the kinematics
rows time both kernels in the same run.

Numbers, never assertions: the machines are shared; compare ratios of one run.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent


def _parse(argv):
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--repeat", type=int, default=5, help="runs of every figure (median, best, spread)")
    parser.add_argument("--json", type=Path, default=None, help="write every figure here (JSON)")
    parser.add_argument("--plot", type=Path, default=None, help="cost-scaling figure (PNG)")
    parser.add_argument("--markdown", type=Path, default=None, help="the goals table as Markdown (README, book)")
    parser.add_argument("--blas-threads", type=int, default=1, help="BLAS threads (0: leave the environment alone)")
    parser.add_argument("--quick", action="store_true", help="small sizes (a smoke run, not the issue's figures)")
    parser.add_argument("--smc-reference", action="store_true", help="also time smc with initialisation='reference'")
    parser.add_argument("--study", action="store_true", help="run the full study with --jobs 2 (minutes)")
    parser.add_argument("--dask", action="store_true",
                        help="a study with 1 worker, loky --jobs 2 and --dask-local 2 (minutes)")
    parser.add_argument("--dask-size", choices=("ci", "book", "full"), default="book", help="study size of --dask")
    parser.add_argument("--dask-repeat", type=int, default=2,
                        help="alternating rounds of --dask (the best run of each backend)")
    parser.add_argument("--run-json", type=Path, default=None,
                        help="run.json of a `kincal reproduce` run: report its notebook seconds")
    parser.add_argument("--seed", type=int, default=1)
    args = parser.parse_args(argv)
    if args.repeat < 1:
        parser.error("--repeat must be at least 1")
    if args.run_json is not None and not args.run_json.is_file():
        parser.error(f"--run-json {args.run_json} is not a file")
    for path in (args.json, args.plot, args.markdown):
        if path is not None and not path.parent.exists():
            parser.error(f"folder {path.parent} does not exist")
    return args


def _set_blas_threads(n: int) -> None:
    if n > 0:
        for key in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
            os.environ[key] = str(n)


# ---------------------------------------------------------------------------
# Timing
# ---------------------------------------------------------------------------


def timed(function, repeat):
    """Run ``function`` ``repeat`` times: ``(stats, last output)``; stats in seconds."""
    import numpy as np

    times, out = [], None
    for _ in range(repeat):
        start = time.perf_counter()
        out = function()
        times.append(time.perf_counter() - start)
    t = np.asarray(times)
    median = float(np.median(t))
    return {"median_s": median, "best_s": float(t.min()), "worst_s": float(t.max()),
            "spread": float((t.max() - t.min()) / median) if median > 0 else 0.0, "times_s": t.tolist()}, out


def ratio(ours, reference):
    """Ratio of medians and its range (best/worst, worst/best) — the run-to-run noise of the ratio."""
    return {"median": ours["median_s"] / reference["median_s"],
            "low": ours["best_s"] / reference["worst_s"], "high": ours["worst_s"] / reference["best_s"]}


def _fmt_ratio(r):
    return f"{r['median']:8.3g}x [{r['low']:.3g}–{r['high']:.3g}]"


# ---------------------------------------------------------------------------
# Sections
# ---------------------------------------------------------------------------


def methods_section(args, out):
    import numpy as np

    import bench_methods
    from kincal.calibration import calibrate
    from kincal.analysis.metrics import evaluate
    from kincal.formats.robots import rs10n

    robot = rs10n()
    n = 30 if args.quick else 100
    ident, valid = bench_methods.campaign(robot, n, args.seed)
    rms = lambda x: float(evaluate(robot, valid, x)["truth"]["after"]["rms"])  # noqa: E731
    ekf_ref, ukf_ref = bench_methods.filterpy_filters(robot, ident)
    refs = {}
    for name, function in (("filterpy EKF", ekf_ref), ("filterpy UKF", ukf_ref),
                           ("scipy least_squares lm", bench_methods.scipy_lm(robot, ident))):
        function()  # warm-up
        stats, x = timed(function, args.repeat)
        refs[name] = dict(stats, rms_mm=rms(x))
    runs = [("lm", {}, "scipy least_squares lm"), ("ekf", {}, "filterpy EKF"), ("iekf", {}, "filterpy EKF"),
            ("ukf", {}, "filterpy UKF"), ("ekf-memoir", {}, "filterpy EKF"), ("smc", {}, "lm"),
            ("ekf+pf", {"particle_method": "smc"}, "lm")]
    if args.smc_reference:
        runs.append(("smc", {"initialisation": "reference"}, "lm"))
    from kincal.model.kinematics import active_kernel, use_kernel

    rows = {}
    default = active_kernel()
    kernels = [default]  # the default path (the compiled kernel; KINCAL_KINEMATICS=numpy for the reference)
    print(f"\nIdentification methods, RS10N, {n} measurements, sigma 0.01 mm, {args.repeat} runs each; "
          f"kinematics: {' then '.join(kernels)}")
    print(f"{'method':<34}{'median ms':>10}{'best ms':>9}{'spread':>8}{'RMS mm':>9}   {'reference':<24}"
          f"{'ref ms':>9}  {'ratio (ours/ref)':<26}{'RMS/lm':>7}")
    runs = [(m, o, r, k) for k in kernels for m, o, r in runs if k == default or o.get("initialisation") != "reference"]
    for method, options, reference, kernel in runs:
        label = method + ("" if not options else " " + ",".join(f"{k}={v}" for k, v in options.items()))
        label += "" if kernel == default else f" [{kernel}]"
        repeat = 1 if options.get("initialisation") == "reference" else args.repeat
        with use_kernel(kernel):
            if repeat > 1:
                calibrate(robot, ident, method, rng=0, **options)  # warm-up (caches, imports, compilation)
            stats, result = timed(lambda: calibrate(robot, ident, method, rng=0, **options), repeat)
        row = dict(stats, rms_mm=rms(result.estimate), method=method, options=options, reference=reference,
                   kinematics=kernel)
        reported = result.diagnostics.as_dict()
        if "n_likelihood_evaluations" in reported:
            row["likelihood_evaluations"] = reported["n_likelihood_evaluations"]
            row["tempering_steps"] = reported["n_steps"]
        rows[label] = row
        ref = rows["lm"] if reference == "lm" else refs[reference]
        row["ratio"] = ratio(stats, ref)
        row["rms_ratio_to_lm"] = row["rms_mm"] / rows["lm"]["rms_mm"]
        print(f"{label:<34}{1e3 * stats['median_s']:>10.1f}{1e3 * stats['best_s']:>9.1f}{stats['spread']:>8.2f}"
              f"{row['rms_mm']:>9.4f}   {reference:<24}{1e3 * ref['median_s']:>9.1f}  {_fmt_ratio(row['ratio']):<26}"
              f"{row['rms_ratio_to_lm']:>7.3f}")
    for name, ref in refs.items():
        print(f"  reference {name:<24} median {1e3 * ref['median_s']:.1f} ms, spread {ref['spread']:.2f}, "
              f"RMS {ref['rms_mm']:.4f} mm")
    out["methods"] = {"n_measurements": n, "rows": rows, "references": refs}
    if "smc initialisation=reference" in rows:
        r = ratio(rows["smc initialisation=reference"], rows["smc"])
        print(f"  smc: prior-started / Laplace-started = {_fmt_ratio(r)}")
        out["methods"]["smc_speedup_over_reference_start"] = r
    del np


def particle_filter_section(args, out):
    import bench_particles

    particles, poses = (2000, 30) if args.quick else (10_000, 100)
    r = bench_particles.bootstrap_benchmark(particles, poses, loop_particles=20 if args.quick else 100,
                                            repeats=args.repeat, seed=0, memory=False)
    import numpy as np

    t = np.asarray(r["batched_times_s"])
    stats = {"median_s": float(np.median(t)), "best_s": float(t.min()), "worst_s": float(t.max()),
             "spread": float((t.max() - t.min()) / np.median(t)), "times_s": t.tolist()}
    speedup = r["loop_s"] / stats["median_s"]
    print(f"\nBootstrap PF, {particles} particles x {poses} measurements: median {stats['median_s']:.3f} s "
          f"(best {stats['best_s']:.3f}, spread {stats['spread']:.2f}); kinematics alone {r['fk_s']:.3f} s; "
          f"one-particle loop {r['loop_s']:.1f} s (extrapolated from {r['loop_particles']}) = {speedup:.0f}x slower")
    out["bootstrap_pf"] = dict(r, **stats, loop_over_batched=speedup)


def kinematics_section(args, out):
    import numpy as np

    import bench_fk
    from kincal.model.kinematics import identification_jacobian, smr_positions
    from kincal.formats.robots import rs10n

    robot = rs10n()
    rng = np.random.default_rng(0)
    n_loop = 300 if args.quick else 2000
    q_loop = rng.uniform(-np.pi, np.pi, size=(n_loop, 6))
    loop, _ = timed(lambda: bench_fk.loop_positions(robot, q_loop), max(1, min(3, args.repeat)))
    loop_rate = n_loop / loop["median_s"]
    jac_loop, _ = timed(lambda: [identification_jacobian(robot, q) for q in q_loop[:n_loop // 4]],
                        max(1, min(3, args.repeat)))
    jac_loop_rate = (n_loop // 4) / jac_loop["median_s"]
    size = 100_000 if args.quick else 1_000_000
    q = rng.uniform(-np.pi, np.pi, size=(size, 6))
    chunk = 1 << 17

    def positions():
        for start in range(0, size, chunk):
            smr_positions(robot, q[start:start + chunk])

    def jacobians():
        for start in range(0, size, chunk // 8):
            identification_jacobian(robot, q[start:start + chunk // 8])

    from kincal.model import _kinematics_numba
    from kincal.model.kinematics import use_kernel

    n_sets = 2000 if args.quick else 10_000
    sets = rng.normal(0.0, 0.01, size=(n_sets, robot.n_parameters))

    def sets_at_one_pose():  # the bootstrap filter's call: many parameter sets at one pose
        for k in range(10):
            smr_positions(robot, q[k:k + 1], sets)

    rows = {}
    kernels = ["numpy"] + (["numba"] if _kinematics_numba.AVAILABLE else [])
    for kernel in kernels:
        with use_kernel(kernel):
            t0 = time.perf_counter()
            positions(), jacobians(), sets_at_one_pose()  # warm-up (numba compiles or loads its cache)
            warm_up = time.perf_counter() - t0
            fk, _ = timed(positions, args.repeat)
            jac, _ = timed(jacobians, args.repeat)
            one, _ = timed(sets_at_one_pose, args.repeat)
        rows[f"positions ({kernel})"] = dict(fk, poses=size, poses_per_s=size / fk["median_s"],
                                             best_poses_per_s=size / fk["best_s"], warm_up_s=warm_up,
                                             loop_poses_per_s=loop_rate, over_loop=(size / fk["median_s"]) / loop_rate)
        rows[f"jacobian ({kernel})"] = dict(jac, poses=size, poses_per_s=size / jac["median_s"],
                                            best_poses_per_s=size / jac["best_s"],
                                            loop_poses_per_s=jac_loop_rate,
                                            over_loop=(size / jac["median_s"]) / jac_loop_rate)
        rows[f"sets at one pose ({kernel})"] = dict(one, poses=10 * n_sets, poses_per_s=10 * n_sets / one["median_s"],
                                                    best_poses_per_s=10 * n_sets / one["best_s"],
                                                    loop_poses_per_s=loop_rate,
                                                    over_loop=(10 * n_sets / one["median_s"]) / loop_rate)
    if "numba" in kernels:
        for what in ("positions", "jacobian", "sets at one pose"):
            rows[f"{what} (numba)"]["over_numpy"] = ratio(rows[f"{what} (numpy)"], rows[f"{what} (numba)"])
    print(f"\nKinematics, {size} poses (chunked), {n_sets} parameter sets at one pose x 10, {args.repeat} runs; "
          "reference: the one-pose loop" + (" and the numpy path" if "numba" in kernels else " (numba not installed)"))
    for name, row in rows.items():
        extra = f"   numba/numpy speed {_fmt_ratio(row['over_numpy'])}" if "over_numpy" in row else ""
        print(f"  {name:<24} {row['poses_per_s']:>12,.0f} evaluations/s median, {row['best_poses_per_s']:>12,.0f} best"
              f" (spread {row['spread']:.2f})   one-pose loop {row['loop_poses_per_s']:>10,.0f} /s   "
              f"ratio {row['over_loop']:.0f}x{extra}")
    for kernel in kernels:
        print(f"  first calls in this run ({kernel}): {rows[f'positions ({kernel})']['warm_up_s']:.2f} s"
              + (" (compiles, or loads numba's cache)" if kernel == "numba" else ""))
    rows["first_call_s"] = first_call_seconds()
    print(f"  first call in a fresh process (numba's on-disk cache; positions, Jacobian, one ekf and one ukf): "
          f"{rows['first_call_s']:.2f} s")
    out["kinematics"] = rows


_FIRST_CALL = """
import time
import numpy as np
import kincal
from kincal.calibration import calibrate
from kincal.simulation import simulate_campaign
robot = kincal.rs10n()
ident, _ = simulate_campaign(robot, truth="realistic", n_identification=3, n_validation=1, rng=0)
q = np.zeros((600, 6))
t0 = time.perf_counter()
kincal.smr_positions(robot, q), kincal.smr_positions(robot, q[:1], np.zeros((600, 24)))
kincal.identification_jacobian(robot, q)
calibrate(robot, ident, "ekf", rng=0), calibrate(robot, ident, "ukf", rng=0)
print(time.perf_counter() - t0)
"""


def first_call_seconds() -> float:
    """Seconds of the first compiled calls in a fresh process (imports excluded): the on-disk cache's load.

    Run twice; the second is reported (the first may compile and write the cache).
    """
    import subprocess

    env = dict(os.environ, PYTHONPATH=os.pathsep.join(sys.path))
    for _ in range(2):
        result = subprocess.run([sys.executable, "-c", _FIRST_CALL], capture_output=True, text=True, env=env, check=True)
    return float(result.stdout.split()[-1])


def _random_arm(n_joints, rng):
    import numpy as np

    from kincal.model.robot import Robot

    dh = np.column_stack([rng.choice([0.0, np.pi / 2, -np.pi / 2], n_joints), rng.uniform(0, 300, n_joints),
                          rng.uniform(0, 200, n_joints), np.zeros(n_joints)])
    dh[0, :2] = 0.0
    return Robot(name=f"random {n_joints}R", convention="modified", dh=dh, joint_types="R" * n_joints,
                 joint_limits=np.tile([-np.pi, np.pi], (n_joints, 1)), smr=np.array([30.0, 20.0, 50.0]))


def scaling_section(args, out):
    import numpy as np

    import bench_methods
    from kincal.calibration.base import Problem
    from kincal.calibration.particle import CalibrationTarget
    from kincal.model.kinematics import identification_jacobian, smr_positions
    from kincal.model.error_model import CalibrationModel
    from kincal.particles.likelihood import PositionLikelihood
    from kincal.formats.robots import rs10n

    robot = rs10n()
    rng = np.random.default_rng(2)
    repeat = max(1, min(3, args.repeat))
    top = 4 if args.quick else 5
    pose_counts = [10**k for k in range(2, top + 1)]
    particle_counts = [10**k for k in range(2, top + 1)]
    joint_counts = [2, 3, 4, 6, 8, 10, 12]
    poses = {"poses": pose_counts, "positions_s": [], "jacobian_s": []}
    for m in pose_counts:
        q = rng.uniform(-np.pi, np.pi, size=(m, 6))
        poses["positions_s"].append(timed(lambda: smr_positions(robot, q), repeat)[0]["median_s"])
        poses["jacobian_s"].append(timed(lambda: identification_jacobian(robot, q), repeat)[0]["median_s"])
    ident, _ = bench_methods.campaign(robot, 100, args.seed)
    problem = Problem(model=CalibrationModel(robot, ident.joints), measured=ident.positions, mask=np.ones(24, bool),
                      rng=np.random.default_rng(0))
    target = CalibrationTarget(problem, PositionLikelihood(cov=1e-4))
    particles = {"particles": particle_counts, "likelihood_pass_100_poses_s": [], "bootstrap_step_s": []}
    for n in particle_counts:
        x = rng.normal(scale=1e-3, size=(n, 24))
        particles["likelihood_pass_100_poses_s"].append(
            timed(lambda: target.log_likelihood(x), 1 if n >= 10**5 else repeat)[0]["median_s"])
        particles["bootstrap_step_s"].append(timed(lambda: target.log_likelihood_at(0, x), repeat)[0]["median_s"])
    joints = {"joints": joint_counts, "positions_1e5_poses_s": []}
    size = 10**4 if args.quick else 10**5
    for nj in joint_counts:
        arm = _random_arm(nj, rng)
        q = rng.uniform(-np.pi, np.pi, size=(size, nj))
        joints["positions_1e5_poses_s"].append(timed(lambda: smr_positions(arm, q), repeat)[0]["median_s"])
    joints["poses"] = size
    print("\nScaling (median s)")
    print("  poses     " + "  ".join(f"{m:>9}" for m in pose_counts))
    print("  positions " + "  ".join(f"{t:9.2e}" for t in poses["positions_s"]))
    print("  jacobian  " + "  ".join(f"{t:9.2e}" for t in poses["jacobian_s"]))
    print("  particles " + "  ".join(f"{n:>9}" for n in particle_counts))
    print("  pass/100p " + "  ".join(f"{t:9.2e}" for t in particles["likelihood_pass_100_poses_s"]))
    print("  PF step   " + "  ".join(f"{t:9.2e}" for t in particles["bootstrap_step_s"]))
    print("  joints    " + "  ".join(f"{n:>9}" for n in joint_counts))
    print(f"  FK {size:>6} " + "  ".join(f"{t:9.2e}" for t in joints["positions_1e5_poses_s"]))
    out["scaling"] = {"poses": poses, "particles": particles, "joints": joints}


def plot_scaling(scaling, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from kincal.plotting import save_figure

    fig, axes = plt.subplots(1, 3, figsize=(13, 4), constrained_layout=True)
    p = scaling["poses"]
    axes[0].loglog(p["poses"], p["positions_s"], "o-", label="SMR positions")
    axes[0].loglog(p["poses"], p["jacobian_s"], "s-", label="positions + Jacobian (III.7)")
    axes[0].set(xlabel="poses (one parameter set)", ylabel="time [s]", title="Kinematics vs poses")
    q = scaling["particles"]
    axes[1].loglog(q["particles"], q["likelihood_pass_100_poses_s"], "o-", label="likelihood pass, 100 poses (SMC)")
    axes[1].loglog(q["particles"], q["bootstrap_step_s"], "s-", label="one pose (bootstrap PF step)")
    axes[1].set(xlabel="particles", ylabel="time [s]", title="Particle methods vs particles")
    j = scaling["joints"]
    axes[2].plot(j["joints"], j["positions_1e5_poses_s"], "o-", label=f"SMR positions, {j['poses']} poses")
    axes[2].set(xlabel="joints", ylabel="time [s]", title="Kinematics vs joints (random arms)")
    for ax in axes:
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
    save_figure(fig, path, formats=(path.suffix.lstrip(".") or "png",))
    plt.close(fig)


def study_section(args, out):
    import bench_study

    r = bench_study.measure("full", n_jobs=2)
    print(f"\nFull study, kincal study --size full --jobs 2: {r['trials']} trials ({r['failed']} failed) in "
          f"{r['wall_s']:.1f} s wall, {r['trial_time_s']:.1f} s of trial time")
    out["study"] = r


def dask_section(args, out):
    import bench_study

    r = bench_study.compare_backends(args.dask_size, repeat=args.dask_repeat)
    print(f"\nStudy backends, {r['trials']} trials of size {args.dask_size}, best of {args.dask_repeat}: "
          + ", ".join(f"{name} {t:.1f} s ({r['speedup'][name]:.2f}x)" for name, t in r["wall_s"].items())
          + f"; dask-local 2 / loky 2 = {r['dask_over_loky']:.3f}; two-core ceiling (bench_contention) "
            f"{r['ceiling']:.2f}x")
    out["dask"] = r


def reproduce_section(args, out):
    """Notebook seconds of a ``kincal reproduce`` run, from its ``run.json``."""
    record = json.loads(args.run_json.read_text())
    runs = [{"name": r["name"], "seconds": float(r.get("seconds") or 0.0), "executed": bool(r.get("executed"))}
            for r in record.get("runs", [])]
    total = sum(r["seconds"] for r in runs if r["executed"])
    wall = record.get("notebooks_wall_s")  # recorded since issue 18; older runs: the sum (one job)
    jobs = record.get("jobs", 1)
    print(f"\nkincal reproduce ({args.run_json}, {jobs} job(s)): notebooks {total:.1f} s summed"
          + (f", {wall:.1f} s wall" if wall is not None else "") + "; "
          + ", ".join(f"{r['name']} {r['seconds']:.1f}" for r in sorted(runs, key=lambda r: -r["seconds"])[:4]))
    out["reproduce"] = {"run_json": str(args.run_json), "notebooks_summed_s": total,
                        "notebooks_s": float(wall) if wall is not None else total, "jobs": jobs, "runs": runs,
                        "command": record.get("command"), "started": record.get("started")}


#: The goals of issue 28 (default path: the compiled kernel): (label, where in the JSON, goal,
#: "max" (at most) or "min" (at least), unit).
GOALS = [
    ("lm, 100 measurements", ("methods", "rows", "lm", "median_s"), 0.010, "max", "s"),
    ("ekf, 100 measurements", ("methods", "rows", "ekf", "median_s"), 0.004, "max", "s"),
    ("iekf, 100 measurements", ("methods", "rows", "iekf", "median_s"), 0.015, "max", "s"),
    ("ukf, 100 measurements", ("methods", "rows", "ukf", "median_s"), 0.008, "max", "s"),
    ("smc, 100 measurements", ("methods", "rows", "smc", "median_s"), 0.050, "max", "s"),
    ("smc validation RMS / lm's", ("methods", "rows", "smc", "rms_ratio_to_lm"), 1.1, "max", ""),
    ("bootstrap PF 10^4 x 100", ("bootstrap_pf", "median_s"), 0.25, "max", "s"),
    ("positions FK", ("kinematics", "positions (numba)", "poses_per_s"), 1.5e7, "min", "poses/s"),
    ("Jacobian", ("kinematics", "jacobian (numba)", "poses_per_s"), 1.2e7, "min", "poses/s"),
    ("first call (cache load)", ("kinematics", "first_call_s"), 1.0, "max", "s"),
    ("dask-local 2 / loky --jobs 2 (wall)", ("dask", "dask_over_loky"), 1.05, "max", "x"),
    ("full study wall, --jobs 2", ("study", "wall_s"), 120.0, "max", "s"),
    ("kincal reproduce notebooks (wall)", ("reproduce", "notebooks_s"), 90.0, "max", "s"),
]


def goals_table(out) -> list[dict]:
    """Every goal of issue 28 beside the figure of this run and the ratio figure/goal; printed and returned."""
    rows = []
    print("\nGoals of issue 28 (this run; ratio = figure / goal; met: at most / at least the goal)")
    print(f"  {'figure':<34}{'this run':>14}{'goal':>12}  {'ratio':>7}  met")
    for label, path, goal, kind, unit in GOALS:
        value = out
        for key in path:
            value = value.get(key) if isinstance(value, dict) else None
        if value is None:
            print(f"  {label:<34}{'not run':>14}{goal:>12.4g}  {'':>7}  -")
            continue
        met = value <= goal if kind == "max" else value >= goal
        rows.append({"figure": label, "value": float(value), "goal": goal, "kind": kind, "unit": unit,
                     "ratio": float(value) / goal, "met": bool(met)})
        print(f"  {label:<34}{value:>14.4g}{goal:>12.4g}  {value / goal:>7.3g}  {'yes' if met else 'NO'} {unit}")
    return rows


def _human(value: float, unit: str) -> str:
    if unit == "s":
        return f"{value * 1e3:.1f} ms" if value < 1 else f"{value:.1f} s"
    if unit == "poses/s":
        return f"{value / 1e6:.1f} M/s"
    if unit == "x":
        return f"{value:.2f}x"
    return f"{value:.3g}"


def goals_markdown(rows: list[dict]) -> str:
    """The goals table (:func:`goals_table`'s rows) as a Markdown table, for the README and the book."""
    lines = ["| figure | this run | goal | met |", "|---|---|---|---|"]
    for row in rows:
        bound = "≤" if row["kind"] == "max" else "≥"
        lines.append(f"| {row['figure']} | {_human(row['value'], row['unit'])} | {bound} "
                     f"{_human(row['goal'], row['unit'])} | {'yes' if row['met'] else '**no**'} |")
    return "\n".join(lines) + "\n"


def main(argv=None):
    args = _parse(argv)
    _set_blas_threads(args.blas_threads)
    sys.path.insert(0, str(HERE))
    import numpy as np

    out = {"environment": {
        "python": platform.python_version(), "numpy": np.__version__, "machine": platform.machine(),
        "cpu_count": os.cpu_count(), "load_average_1min": os.getloadavg()[0] if hasattr(os, "getloadavg") else None,
        "blas_threads": args.blas_threads or os.environ.get("OPENBLAS_NUM_THREADS", "default"),
        "kinematics_kernel": os.environ.get("KINCAL_KINEMATICS", "default"),
        "repeat": args.repeat, "quick": args.quick}}
    print(f"bench_all: {args.repeat} runs per figure, BLAS threads {out['environment']['blas_threads']}, "
          f"kinematics {out['environment']['kinematics_kernel']} (KINCAL_KINEMATICS), "
          f"load average {out['environment']['load_average_1min']}, {os.cpu_count()} CPUs"
          + (" (QUICK sizes)" if args.quick else ""))
    methods_section(args, out)
    particle_filter_section(args, out)
    kinematics_section(args, out)
    scaling_section(args, out)
    if args.study:
        study_section(args, out)
    if args.dask:
        dask_section(args, out)
    if args.run_json is not None:
        reproduce_section(args, out)
    out["goals"] = goals_table(out)
    out["environment"]["load_average_1min_end"] = os.getloadavg()[0] if hasattr(os, "getloadavg") else None
    if args.plot is not None:
        plot_scaling(out["scaling"], args.plot)
        print(f"\nwrote {args.plot}")
    if args.markdown is not None:
        args.markdown.write_text(goals_markdown(out["goals"]), encoding="utf-8")
        print(f"wrote {args.markdown}")
    if args.json is not None:
        from kincal.io.json import to_jsonable

        tmp = args.json.with_suffix(args.json.suffix + ".tmp")
        tmp.write_text(json.dumps(to_jsonable(out), indent=2))
        tmp.replace(args.json)
        print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
