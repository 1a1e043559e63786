"""``kincal fk``: forward kinematics of one configuration, or of every row of a joints file."""

from __future__ import annotations

import sys
from typing import TYPE_CHECKING

from kincal.cli.arguments import (EXIT_FAILURE, EXIT_OK, EXIT_USAGE, add_angle_unit, add_command, add_number_list,
                                  add_robot, integer, logger)
from kincal.errors import InputError
from kincal.io.csv import format_csv
from kincal.io.files import atomic_write
from kincal.io.output import check_output_file

if TYPE_CHECKING:
    import numpy as np


def add_parser(subparsers) -> None:
    parser = add_command(
        subparsers, "fk", run, help="print the base-to-flange transform and the SMR position of one configuration",
        description="Forward kinematics (I.5) of one joint configuration: prints the 4x4 transform from the robot "
        "base to the flange and the SMR position, in mm. If the robot has a base frame other than the identity, the "
        "world (tracker) frame values are printed too. A robot file with a gravity compliance ([compliance]) is "
        "evaluated at the joints it reaches (commanded + deflection). With --joints-file FILE.csv (joint columns "
        "q1_deg…qN_deg or q1_rad…, _mm/_m for prismatic joints, as in a measurement file; other columns are ignored) "
        "it writes one CSV row x_mm,y_mm,z_mm per configuration: the SMR position in the world (tracker) frame, to "
        "stdout or to --out FILE.",
        epilog="examples:\n  kincal fk rs10n --joints -20,-50,10,0,30,0\n"
        "  kincal fk rs10n --joints-file campaign/identification.csv --out positions.csv\n",
        codes=(EXIT_OK, EXIT_USAGE, EXIT_FAILURE))
    add_robot(parser)
    which = parser.add_mutually_exclusive_group(required=True)
    add_number_list(which, "--joints", metavar="Q1,...,QN",
                    help="comma-separated joint values, in --angle-unit for revolute joints and mm for "
                    "prismatic ones (a leading minus sign is fine)")
    which.add_argument("--joints-file", metavar="FILE.csv",
                       help="many configurations: a CSV with columns q1_deg…qN_deg or q1_rad… (see above)")
    add_angle_unit(parser, "unit of the revolute --joints values (a joints file names its unit per column)")
    parser.add_argument("--out", metavar="FILE", help="with --joints-file: write the positions CSV there, not stdout")
    parser.add_argument("--force", action="store_true", help="with --out: replace an existing file")
    parser.add_argument("--precision", type=integer(0, 17), default=6, help="decimals printed, 0 to 17 (default 6)")


def joint_values(values, robot, angle_unit: str, option: str = "--joints") -> np.ndarray:
    """The values (n,) of a joints option in rad/mm, checked against the robot's joint count."""
    import numpy as np

    from kincal.units import joint_factors

    values = np.asarray(values, dtype=float)
    if values.size != robot.n_joints:
        raise InputError(f"{option} has {values.size} values but robot {robot.name!r} has {robot.n_joints} joints")
    return values * joint_factors(robot.joint_types, angle_unit, "mm")


def run(args) -> int:
    import numpy as np

    from kincal.formats.robots import load_robot
    from kincal.model.compliance import actual_joints
    from kincal.model.kinematics import forward_kinematics

    robot = load_robot(args.robot)
    if args.joints_file is not None:
        return run_joints_file(args, robot)
    if args.out is not None:
        raise InputError("--out needs --joints-file (one configuration is printed)")
    q = joint_values(args.joints, robot, args.angle_unit)
    if not robot.within_limits(q[None, :])[0]:
        low, high = robot.joint_limits[:, 0], robot.joint_limits[:, 1]
        outside = [k + 1 for k in np.flatnonzero((q < low) | (q > high))]
        logger.warning("joint(s) %s outside the limits of robot %r", ", ".join(map(str, outside)), robot.name)
    nominal_base = robot.replace(base=np.eye(4))
    reached = actual_joints(robot, q)  # the gravity compliance of the robot file, if any
    base_T_flange = forward_kinematics(nominal_base, reached)[0]
    p_smr = base_T_flange[:3, :3] @ robot.smr + base_T_flange[:3, 3]
    fmt = {"float_kind": lambda v: f"{v: .{args.precision}f}"}
    print(f"robot: {robot.name} ({robot.convention} DH, {robot.n_joints} joints)")
    if robot.compliance:
        shown = np.degrees(reached - q)
        print("gravity compliance: joints reached = commanded + deflection [deg]: "
              + ", ".join(f"q{j} {shown[j - 1]:+.{args.precision}f}" for j in robot.compliance))
    print("base_T_flange [mm]:")
    print(np.array2string(base_T_flange, formatter=fmt))
    print(f"SMR offset in flange frame [mm]: {np.array2string(robot.smr, formatter=fmt)}")
    print(f"SMR position in base frame [mm]: {np.array2string(p_smr, formatter=fmt)}")
    if not np.array_equal(robot.base, np.eye(4)):
        world = robot.base @ base_T_flange
        print("world_T_flange [mm]:")
        print(np.array2string(world, formatter=fmt))
        print(f"SMR position in world frame [mm]: {np.array2string(world[:3, :3] @ robot.smr + world[:3, 3], formatter=fmt)}")
    return 0


def run_joints_file(args, robot) -> int:
    """``--joints-file``: the SMR position of every configuration, as CSV ``x_mm,y_mm,z_mm`` (world frame)."""
    import numpy as np

    from kincal.formats.dataset import read_joints
    from kincal.model.compliance import actual_joints
    from kincal.model.kinematics import smr_positions

    out = None if args.out is None else check_output_file(args.out, force=args.force, inputs=[args.joints_file])
    q = read_joints(args.joints_file, robot)
    outside = ~robot.within_limits(q)
    if outside.any():
        rows = np.flatnonzero(outside) + 1
        logger.warning("%d configuration(s) outside the limits of robot %r (data row(s) %s%s)", rows.size, robot.name,
                       ", ".join(map(str, rows[:10])), " …" if rows.size > 10 else "")
    positions = smr_positions(robot, actual_joints(robot, q))  # world frame; the robot file's compliance, if any
    text = format_csv(["x_mm", "y_mm", "z_mm"], ([f"{v:.{args.precision}f}" for v in p] for p in positions))
    if out is None:
        sys.stdout.write(text)
        return 0
    atomic_write(out, text)
    print(f"wrote {out}: {len(positions)} SMR positions of robot {robot.name!r} (world frame, mm)", file=sys.stderr)
    return 0
