"""``kincal fk``: forward kinematics of one configuration."""

from __future__ import annotations

import argparse
import sys

import numpy as np

from kincal.cli.arguments import (EXIT_FAILURE, EXIT_OK, EXIT_USAGE, add_angle_unit, add_number_list, add_robot,
                                  exit_codes_help, integer)
from kincal.errors import InputError


def add_parser(subparsers) -> None:
    parser = subparsers.add_parser(
        "fk",
        help="print the base-to-flange transform and the SMR position of one configuration",
        description="Forward kinematics (I.5) of one joint configuration: prints the 4x4 "
        "transform from the robot base to the flange and the SMR position, in mm. "
        "If the robot has a base frame other than the identity, the world (tracker) "
        "frame values are printed too. A robot file with a gravity compliance ([compliance]) is "
        "evaluated at the joints it reaches (commanded + deflection).",
        epilog="example:\n  kincal fk rs10n --joints -20,-50,10,0,30,0\n\n"
        + exit_codes_help(EXIT_OK, EXIT_USAGE, EXIT_FAILURE),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    add_robot(parser)
    add_number_list(parser, "--joints", required=True, metavar="Q1,...,QN",
                    help="comma-separated joint values, in --angle-unit for revolute joints and mm for "
                    "prismatic ones (a leading minus sign is fine)")
    add_angle_unit(parser, "unit of the revolute joint values")
    parser.add_argument("--precision", type=integer(0, 17), default=6, help="decimals printed, 0 to 17 (default 6)")
    parser.set_defaults(func=run)


def joint_values(values, robot, angle_unit: str) -> np.ndarray:
    """``--joints`` values (n,) in rad/mm, checked against the robot's joint count."""
    from kincal.units import joint_factors

    values = np.asarray(values, dtype=float)
    if values.size != robot.n_joints:
        raise InputError(f"--joints has {values.size} values but robot {robot.name!r} has {robot.n_joints} joints")
    return values * joint_factors(robot.joint_types, angle_unit, "mm")


def run(args) -> int:
    from kincal.compliance import actual_joints
    from kincal.kinematics import forward_kinematics
    from kincal.robot import load_robot

    robot = load_robot(args.robot)
    q = joint_values(args.joints, robot, args.angle_unit)
    if not robot.within_limits(q[None, :])[0]:
        low, high = robot.joint_limits[:, 0], robot.joint_limits[:, 1]
        outside = [k + 1 for k in np.flatnonzero((q < low) | (q > high))]
        print(f"kincal fk: warning: joint(s) {', '.join(map(str, outside))} outside the limits of robot "
              f"{robot.name!r}", file=sys.stderr)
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
