"""``kincal compensate``: joints and corrected controller targets from a calibrated arm."""

from __future__ import annotations

import math
from pathlib import Path

from kincal.cli.arguments import (ROBOT_HELP, add_angle_unit, add_command, add_number_list, add_output, add_robot,
                                  check_output, joint_unit_names, joints_in_degrees, output_folder, robot_inputs)
from kincal.cli.fk import joint_values
from kincal.errors import InputError
from kincal.io.csv import write_csv

_EPILOG = """\
what it does, per target (batched over all targets):
  1. the nominal solution: the joints the controller itself uses (q1_deg.. columns of
     TARGETS.csv), or damped least squares on the nominal model from --reference, or from
     the nearest of 4096 seeded configurations;
  2. the calibrated solution: damped least squares on CALIBRATED_ROBOT from the nominal
     one (same configuration); position targets keep the nominal solution's tool orientation;
  3. the corrected target: the nominal model's pose at those joints, which the controller
     must be sent so that the real arm lands on the target.
The nominal model is placed in the calibrated arm's base frame (the world frame of the
targets); corrected targets are written in that world frame and in the robot base frame.

TARGETS.csv columns (units in the names): x_mm,y_mm,z_mm (or _m), optional
rx_deg,ry_deg,rz_deg (or _rad; R = Rz(rz) Ry(ry) Rx(rx)), optional q1_deg..qN_deg (the
controller's joints), optional name.

output folder DIR:
  compensated.csv   per target: target, nominal and calibrated joints, corrected target
                    (world and base frame), correction, residual, flags
  commands.txt      corrected targets in the robot base frame, one per line: name x y z rx ry rz
                    (mm, deg), what a nominal controller program steps through
  joints.txt        the calibrated joints, one target per line (deg; mm for prismatic joints)
  summary.json      counts, statistics, settings, inputs
flags (each counted in summary.json, each named in the CSV's flags column):
  out_of_reach          the calibrated or the nominal arm cannot reach the target
  outside_limits        the calibrated joints leave the joint limits
  configuration_change  the calibrated joints lie in another shoulder/elbow/wrist
                        configuration than the program's (from the nominal arm's geometry;
                        a controller keeping the program's configuration would reach the
                        mirror solution); the joint motion itself is the column
                        joint_change_deg_or_mm, never a flag
  near_singular         reached, but small target errors mean large joint motions
  nominal_failed        the nominal model cannot reach the target (also out_of_reach)

targets out of reach or outside the joint limits are bad input (exit 2) unless --keep-unreachable
(then they are written with their flags).

example:
  kincal compensate runs/my-ur5/robot.toml targets.csv --nominal data/examples/ur5.toml \\
      --out runs/my-ur5-compensated
"""


def add_parser(subparsers) -> None:
    parser = add_command(
        subparsers, "compensate", run,
        help="joints and corrected controller targets that make the calibrated arm reach Cartesian targets",
        description="For Cartesian targets (tool-point positions or full poses, world frame), compute the joints that "
        "reach them on the calibrated arm and the corrected targets to send to a controller that only knows the "
        "nominal model.", epilog=_EPILOG)
    add_robot(parser, "calibrated", "CALIBRATED_ROBOT", "the calibrated arm: " + ROBOT_HELP
              + " (e.g. DIR/robot.toml of kincal calibrate)")
    parser.add_argument("targets", metavar="TARGETS.csv", type=Path, help="Cartesian targets (see below)")
    parser.add_argument("--nominal", required=True, metavar="NOMINAL_ROBOT",
                        help="the controller's nominal model: " + ROBOT_HELP)
    add_number_list(parser, "--reference", metavar="Q1,...,QN",
                    help="start of the nominal solutions when TARGETS.csv has no joint columns "
                         "(in --angle-unit; mm for prismatic joints), e.g. the program's home pose")
    add_angle_unit(parser, "unit of the revolute joints of --reference")
    parser.add_argument("--keep-unreachable", action="store_true",
                        help="write unreachable targets with their flags instead of failing")
    add_output(parser)


def _fmt(value) -> str:
    return "" if not math.isfinite(value) else repr(float(value))


def _flags(result, k) -> list[str]:
    from kincal.arm.compensation import FLAGS

    return [name for name in FLAGS if getattr(result, name)[k]]


def write_outputs(folder: Path, result, targets, robot, inputs: dict) -> None:
    """Write compensated.csv, commands.txt, joints.txt and summary.json into ``folder``."""
    import numpy as np

    from kincal.io.json import dumps
    from kincal.model.orientation import matrix_to_rpy

    n = robot.n_joints
    unit = joint_unit_names(robot.joint_types)
    header = ["name", "x_mm", "y_mm", "z_mm"]
    if result.target_rotation is not None:
        header += ["rx_deg", "ry_deg", "rz_deg"]
    header += [f"q{i + 1}_nominal_{unit[i]}" for i in range(n)] + [f"q{i + 1}_{unit[i]}" for i in range(n)]
    header += ["x_cmd_mm", "y_cmd_mm", "z_cmd_mm", "rx_cmd_deg", "ry_cmd_deg", "rz_cmd_deg"]
    header += ["x_cmd_base_mm", "y_cmd_base_mm", "z_cmd_base_mm", "rx_cmd_base_deg", "ry_cmd_base_deg",
               "rz_cmd_base_deg"]
    header += ["correction_mm", "residual_mm", "rotation_residual_deg", "joint_change_deg_or_mm", "status", "flags"]
    q_nom = joints_in_degrees(result.q_nominal, robot.joint_types)
    q_cal = joints_in_degrees(result.q_calibrated, robot.joint_types)
    change = np.max(np.abs(q_cal - q_nom), axis=1)
    rows = []
    commands = ["# corrected targets for the nominal controller, robot base frame: name x y z [mm] rx ry rz [deg], "
                "R = Rz(rz) Ry(ry) Rx(rx); flagged targets are commented out"]
    joints = ["# calibrated joints per target: name q1 ... qN [deg, mm for prismatic joints]; "
              "flagged targets are commented out"]
    for k in range(result.n_targets):
        usable = bool(result.ok[k])
        world, base = result.corrected_world[k], result.corrected_base[k]
        cmd_base = list(base[:3, 3]) + list(np.degrees(matrix_to_rpy(base)))
        cmd = list(world[:3, 3]) + list(np.degrees(matrix_to_rpy(world))) + cmd_base if usable else [np.nan] * 12
        row = [targets.names[k].replace(",", ";")] + [repr(float(v)) for v in result.target_position[k]]
        if result.target_rotation is not None:
            row += [repr(float(v)) for v in np.degrees(matrix_to_rpy(result.target_rotation[k]))]
        row += [repr(float(v)) for v in q_nom[k]] + [repr(float(v)) for v in q_cal[k]]
        row += [_fmt(v) for v in cmd]
        row += [_fmt(result.correction_mm[k]) if usable else "", repr(float(result.residual_mm[k])),
                repr(float(np.degrees(result.rotation_residual_rad[k]))), repr(float(change[k])),
                "ok" if usable else "flagged", ";".join(_flags(result, k))]
        rows.append(row)
        prefix = "" if usable else "# " + ";".join(_flags(result, k)) + ": "
        commands.append(prefix + targets.names[k] + " " + " ".join(f"{v:.6f}" for v in cmd_base))
        joints.append(prefix + targets.names[k] + " " + " ".join(f"{v:.6f}" for v in q_cal[k]))
    write_csv(folder / "compensated.csv", header, rows)
    (folder / "commands.txt").write_text("\n".join(commands) + "\n", encoding="utf-8")
    (folder / "joints.txt").write_text("\n".join(joints) + "\n", encoding="utf-8")
    summary = {"schema": "kincal-compensation/1", "inputs": inputs, **result.summary()}
    (folder / "summary.json").write_text(dumps(summary, indent=2) + "\n", encoding="utf-8")


def run(args) -> int:
    inputs = robot_inputs(args.calibrated, args.nominal) + [p for p in (args.targets,) if p.exists()]
    check_output(args, inputs=inputs)
    import numpy as np

    from kincal.arm.compensation import CompensationError, compensate
    from kincal.formats.robots import load_robot
    from kincal.formats.targets import read_targets

    calibrated = load_robot(args.calibrated)
    nominal = load_robot(args.nominal)
    targets = read_targets(args.targets, calibrated)
    reference = None if args.reference is None else joint_values(args.reference, nominal, args.angle_unit, "--reference")
    try:
        result = compensate(calibrated, nominal, targets.positions, target_rotation=targets.rotations,
                            q_nominal=targets.joints, reference=reference)
    except CompensationError as exc:
        raise InputError(f"{args.targets}: {exc}") from None
    bad = np.flatnonzero(~result.ok)
    if bad.size and not args.keep_unreachable:
        listed = [f"data row {k + 1} ({targets.names[k]}): {', '.join(_flags(result, k))}, residual "
                  f"{result.residual_mm[k]:.3g} mm" for k in bad[:10]]
        more = f"; ... {bad.size} targets in all" if bad.size > 10 else ""
        raise InputError(f"targets file {str(args.targets)!r}: {bad.size} of {len(targets)} targets cannot be "
                           f"compensated: " + "; ".join(listed) + more + " (use --keep-unreachable to write them flagged)")
    info = {"calibrated": str(args.calibrated), "nominal": str(args.nominal), "targets": str(args.targets),
            "reference_deg": None if reference is None else joints_in_degrees(reference, nominal.joint_types).tolist()}
    with output_folder(args, inputs=inputs) as tmp:
        write_outputs(tmp, result, targets, calibrated, info)
    s, ok = result.summary(), result.ok
    print(f"{int(ok.sum())} of {len(targets)} targets compensated: correction mean "
          f"{s['correction_mm']['mean']:.4f} mm, max {s['correction_mm']['max']:.4f} mm; "
          f"residual on the calibrated arm max {s['residual_mm']['max']:.2e} mm" if ok.any() else
          f"0 of {len(targets)} targets compensated")
    flagged = {k: v for k, v in s["flags"].items() if v}
    if flagged:
        print("flagged: " + ", ".join(f"{v} {k.replace('_', ' ')}" for k, v in flagged.items()))
    print(f"wrote {args.out}/ (compensated.csv, commands.txt, joints.txt, summary.json)")
    return 0
