"""``kincal validate``: evaluate a saved (calibrated) robot on measurements (:func:`kincal.arm.workflow.validate_arm`)."""

from __future__ import annotations

from pathlib import Path

from kincal.cli.arguments import (ALARM_CODES, add_command, add_output, add_robot, check_output, check_same_robot,
                                  output_folder, robot_inputs, strict_exit, warnings_logged)
from kincal.errors import InputError

_EPILOG = """\
what it does:
  predicts every pose of DATA.csv with ROBOT exactly as saved (DH table, base frame, SMR
  offset, and the gravity compliance of a robot file written by calibrate --identify
  ...,compliance) and writes the same position_errors_mm block as calibrate (mean, RMS, max
  of |predicted - measured| per pose). With --identify base the base frame (tracker -> robot
  base) is re-fitted to DATA.csv first, by the closed-form rigid fit that is its least-squares
  value: the command for a new tracker placement. Orientation errors too when the data have
  orientations (the probe rotation fitted in closed form on these poses).

alarms:
  frame-mismatch   the best rigid fit of the predictions onto the data lowers their RMS
                   below 0.7 of the unfitted one: the data are in another frame than the
                   robot's base (the message names the shift, the rotation and the command
                   that re-fits the base)
  degenerate-measurements   the data do not move, or spread unlike the robot (units)

output folder DIR:
  result.json   kincal-validation/1: position_errors_mm, frame_check, base (re-fitted), alarms
  report.md     the same, for reading

examples:
  kincal validate runs/ur10-C/robot.toml data/real/ur10-landgraf2021/converted/measurements_iso_cubes.csv \\
      --identify base --out runs/ur10-C-on-D
"""


def add_parser(subparsers) -> None:
    parser = add_command(
        subparsers, "validate", run,
        help="evaluate a saved (calibrated) robot on measurements, optionally re-fitting its base frame",
        description="Evaluate ROBOT (a robot file written by kincal calibrate, or any robot) on the measurements "
        "DATA.csv without calibrating again; with --identify base, re-fit only the base frame (another tracker "
        "placement). Writes result.json and report.md into DIR.", epilog=_EPILOG,
        codes=ALARM_CODES)
    add_robot(parser)
    parser.add_argument("data", metavar="DATA.csv", type=Path, help="measurements (kincal-dataset/1 CSV)")
    parser.add_argument("--identify", default="", metavar="base",
                        help="re-fit the base frame to DATA.csv first (only 'base' is accepted)")
    parser.add_argument("--strict", action="store_true", help="exit with code 3 when an alarm fires (DIR is written)")
    add_output(parser)


def run(args) -> int:
    from kincal.arm.report import write_validation_folder
    from kincal.arm.workflow import validate_arm
    from kincal.formats.dataset import DatasetWarning, read_dataset, sidecar_path
    from kincal.formats.robots import load_robot

    inputs = [args.data, sidecar_path(args.data)] + robot_inputs(args.robot)
    check_output(args, inputs=inputs)
    robot = load_robot(args.robot)
    with warnings_logged(DatasetWarning):
        data = read_dataset(args.data, robot, n_parameters=0)
    check_same_robot(robot, data)
    try:
        check = validate_arm(robot, data, identify=args.identify, robot_label=str(args.robot))
    except ValueError as exc:  # kincal.arm.workflow refuses bad groups and data so: bad input
        raise InputError(str(exc)) from None
    with output_folder(args, inputs=inputs) as tmp:
        write_validation_folder(check, tmp, inputs={"robot": str(args.robot), "data": str(args.data),
                                                    "identify": args.identify or None})
    for key, stats in check.errors["validation"].items():
        m = stats["measured"]
        label = "as saved" if key == "calibrated" else "base re-fitted"
        print(f"{check.robot.name} on {check.source} ({label}): mean {m['mean']:.4f} mm, RMS {m['rms']:.4f} mm, "
              f"max {m['max']:.4f} mm")
    if check.base is not None:
        print(f"base frame re-fitted: {check.base['shift_at_centroid_mm']:.4g} mm, "
              f"{check.base['rotation_change_deg']:.4g} deg from the saved one")
    for alarm in check.alarms:
        print(f"ALARM {alarm}")
    print("checks: no alarm" if not check.alarms else f"{len(check.alarms)} alarm(s) (see report.md)")
    print(f"wrote {args.out}/ (result.json, report.md)")
    return strict_exit(args, check.alarms)
