"""``kincal plan``: propose the poses of a calibration campaign and predict its result."""

from __future__ import annotations

from pathlib import Path

from kincal.cli.arguments import (EXIT_FAILURE, CommandError, add_command, add_identify, add_number_list, add_output,
                                  add_robot, add_seed, check_output, integer, joint_unit_names, joints_in_degrees,
                                  noise_spec, output_folder, robot_inputs)
from kincal.io.csv import write_csv

_EPILOG = """\
what it does:
  1. a pool of valid configurations (--candidates) from the simulator's sampler: joint limits,
     floor, self-collision, keep-out zone around the base, SMR facing the tracker, clear beam;
     and validation poses (--n-validation) from an independent stream;
  2. the N poses of the pool that minimise the predicted validation error of a calibration of
     the --identify groups at the assumed tracker --noise (I-optimal selection, greedy then
     exchanges, kincal.analysis.observability);
  3. the prediction: the noise floor (first-order validation RMS of an efficient estimator,
     against the true positions) of the plan, of random sets of N pool poses, and the curve of
     both against N.

workcell FILE (TOML; every key optional, defaults scaled on the robot's reach):
  tracker_position_mm = [3300.0, 0.0, 0.0]    floor_z_mm = -490.0
  keepout_radius_mm = 330.0    keepout_top_mm = 160.0    link_radius_mm = 82.0
  tool_radius_mm = 19.05    acceptance_angle_deg = 30.0    clearance_mm = 0.0
  line_of_sight = true    coverage = "large"          (or "small", "full")
--tracker X,Y,Z overrides the file's tracker position (world frame, mm).

output folder DIR:
  poses.csv             planned poses in measuring order: pose, q1_deg..qN_deg (full precision)
  poses.txt             the same as a plain list a controller program steps through
                        (one pose a line: name q1 ... qN, degrees; mm for prismatic joints)
  validation_poses.csv  validation poses (measure them too), and validation_poses.txt
  curve.csv             predicted error against the number of poses, planned and random
  plan.json             settings, prediction, random comparison, parameters, workcell
  report.md             the same for a reader
exit code 1: not enough valid configurations in the workcell.

example:
  kincal plan rs10n --n 30 --tracker 3300,0,0 --seed 1 --out runs/plan-rs10n
"""


def add_parser(subparsers) -> None:
    parser = add_command(
        subparsers, "plan", run, help="propose N measurement poses for a workcell and predict the calibration error",
        description="Propose N measurement poses, valid in the workcell and most informative for the parameters the "
        "chosen groups can identify; predict the validation error after calibration at the assumed tracker noise, "
        "against random poses, and its curve against N.", epilog=_EPILOG)
    add_robot(parser)
    parser.add_argument("--n", type=integer(1, 100_000), required=True, metavar="N", help="number of poses to measure")
    parser.add_argument("--workcell", type=Path, metavar="FILE", help="workcell file (TOML, see below)")
    add_number_list(parser, "--tracker", n=3, metavar="X,Y,Z", help="tracker position in the world frame [mm]")
    add_identify(parser, "groups that will be calibrated, as kincal calibrate")
    parser.add_argument("--noise", type=noise_spec, default="gaussian:0.01", metavar="SPEC",
                        help="assumed tracker noise, as kincal simulate (default gaussian:0.01)")
    parser.add_argument("--coverage", choices=("small", "large", "full"), default=None,
                        help="workspace region of the SMR (default: the workcell file's, else large)")
    parser.add_argument("--candidates", type=integer(1, 1_000_000), default=2000, metavar="M",
                        help="candidate pool size (default 2000)")
    parser.add_argument("--n-validation", type=integer(1, 100_000), default=100, metavar="MV",
                        help="validation poses (default 100)")
    add_seed(parser, "seed of the candidate and validation poses")
    add_output(parser)


def write_plan(folder: Path, plan, inputs: dict) -> None:
    """Write the plan's files (see the command's help) into ``folder``."""
    from kincal.io.json import dumps

    robot = plan.robot
    names = [f"q{i + 1}_{unit}" for i, unit in enumerate(joint_unit_names(robot.joint_types))]
    for stem, joints, label in (("poses", plan.joints, "P"), ("validation_poses", plan.validation_joints, "V")):
        values = joints_in_degrees(joints, robot.joint_types)
        write_csv(folder / f"{stem}.csv", ["pose"] + names,
                  ([f"{label}{k + 1:03d}"] + [repr(float(v)) for v in row] for k, row in enumerate(values)))
        text = [f"# {robot.name}: {len(values)} {'measurement' if label == 'P' else 'validation'} poses, "
                f"joint values in degrees (mm for prismatic joints), in measuring order"]
        text += [f"{label}{k + 1:03d} " + " ".join(f"{v:.6f}" for v in row) for k, row in enumerate(values)]
        (folder / f"{stem}.txt").write_text("\n".join(text) + "\n", encoding="utf-8")
    columns = ("n_poses", "planned_mm", "random_median_mm", "random_p10_mm", "random_p90_mm")
    write_csv(folder / "curve.csv", columns, ([str(c["n_poses"])] + [repr(float(c[k])) for k in columns[1:]]
                                              for c in plan.curve))
    summary = {"schema": "kincal-plan/1", "inputs": inputs, **plan.summary()}
    (folder / "plan.json").write_text(dumps(summary, indent=2) + "\n", encoding="utf-8")
    (folder / "report.md").write_text(report_text(plan, inputs), encoding="utf-8")


def report_text(plan, inputs: dict) -> str:
    """The plan as Markdown."""
    s = plan.summary()
    pred, rand = s["predicted_validation_error_mm"], s["random_poses_same_count_mm"]
    lines = [
        f"# Calibration campaign plan: {plan.robot.name}",
        "",
        f"{s['n_poses']} poses to measure (`poses.csv`, `poses.txt`) and {s['n_validation']} validation poses "
        f"(`validation_poses.csv`), all valid in the workcell (tracker at "
        f"{', '.join(f'{v:.0f}' for v in plan.workcell.tracker_position)} mm).",
        f"Groups calibrated: {', '.join(plan.settings['identify'])}; assumed tracker noise `{plan.settings['noise']}`.",
        "",
        "## Predicted validation error after calibration",
        "",
        "| poses | RMS vs true positions [mm] | RMS vs measured positions [mm] |",
        "|---|---|---|",
        f"| planned ({s['n_poses']}) | {pred['rms_vs_truth_mm']:.4f} | {pred['rms_vs_measured_mm']:.4f} |",
        f"| random, same count (median of {rand['n_sets']} sets; 10-90 %: {rand['p10_mm']:.4f}-{rand['p90_mm']:.4f}) "
        f"| {rand['median_mm']:.4f} | |",
        "",
        "The prediction is the noise floor: the validation RMS an efficient estimator reaches to first order "
        "(kincal.analysis.metrics.noise_floor), assuming the model covers the arm's real errors and the noise is as stated.",
        "",
        "## Predicted error against the number of poses",
        "",
        "| N | planned [mm] | random, median [mm] |",
        "|---|---|---|",
    ]
    lines += [f"| {c['n_poses']} | {c['planned_mm']:.4f} | {c['random_median_mm']:.4f} |" for c in s["curve"]]
    lines += ["", f"Identified parameters ({len(s['parameters']['identified'])}): "
              + ", ".join(s["parameters"]["identified"]), "",
              f"Fixed or merged (not identifiable from positions): {', '.join(s['parameters']['fixed']) or 'none'}", "",
              f"Measuring order: nearest neighbour in joint space, {s['joint_travel_deg']:.0f} deg of largest-joint "
              "travel in all; the moves between poses are not collision-checked.", ""]
    return "\n".join(lines)


def run(args) -> int:
    inputs = robot_inputs(args.robot) + [p for p in (args.workcell,) if p is not None and p.exists()]
    check_output(args, inputs=inputs)
    from kincal.arm.planning import plan_campaign, read_workcell
    from kincal.formats.robots import load_robot
    from kincal.simulation.configurations import ConfigurationError, default_workcell

    robot = load_robot(args.robot)
    noise = args.noise
    workcell, coverage = read_workcell(args.workcell, robot) if args.workcell else (default_workcell(robot), "large")
    if args.tracker is not None:
        workcell = workcell.replace(tracker_position=args.tracker)
    try:
        plan = plan_campaign(robot, args.n, rng=args.seed, workcell=workcell, coverage=args.coverage or coverage,
                             identify=args.identify, noise=noise, n_candidates=args.candidates,
                             n_validation=args.n_validation)
    except ConfigurationError as exc:
        raise CommandError(str(exc), EXIT_FAILURE) from None
    with output_folder(args, inputs=inputs) as tmp:
        write_plan(tmp, plan, {"robot": str(args.robot), "workcell": None if args.workcell is None else str(args.workcell),
                               "tracker_mm": args.tracker, "seed": args.seed})
    s = plan.summary()
    print(f"{s['n_poses']} poses planned for {robot.name}: predicted validation error "
          f"{plan.predicted['rms_vs_truth_mm']:.4f} mm RMS vs truth ({plan.predicted['rms_vs_measured_mm']:.4f} mm vs "
          f"measured) at noise {noise.spec}; {s['n_poses']} random poses: {plan.random['median_mm']:.4f} mm (median "
          f"of {plan.random['n_sets']})")
    print(f"wrote {args.out}/ (poses.csv, poses.txt, validation_poses.csv, curve.csv, plan.json, report.md)")
    return 0
