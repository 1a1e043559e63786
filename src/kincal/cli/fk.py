"""``kincal fk``: forward kinematics of one configuration."""

from __future__ import annotations

import argparse
import sys

import numpy as np

from kincal.cli import CommandError


def add_parser(subparsers) -> None:
    parser = subparsers.add_parser(
        "fk",
        help="print the base-to-flange transform and the SMR position of one configuration",
        description="Forward kinematics (I.5) of one joint configuration: prints the 4x4 "
        "transform from the robot base to the flange and the SMR position, in mm. "
        "If the robot has a base frame other than the identity, the world (tracker) "
        "frame values are printed too. A robot file with a gravity compliance ([compliance]) is "
        "evaluated at the joints it reaches (commanded + deflection).",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    parser.add_argument("robot", metavar="ROBOT", help="built-in robot name (e.g. rs10n) or robot file (TOML)")
    parser.add_argument(
        "--joints", required=True, metavar="Q1,...,QN",
        help="comma-separated joint values: rad (or deg with --degrees) for revolute, mm for prismatic joints",
    )
    parser.add_argument("--degrees", action="store_true", help="revolute joint values are in degrees")
    parser.add_argument("--precision", type=_precision, default=6, help="decimals printed (0 to 17)")
    parser.set_defaults(func=run)


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def _precision(text: str) -> int:
    """``--precision``: an integer of decimals from 0 to 17."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be an integer from 0 to 17, got {text!r}") from None
    if not 0 <= value <= 17:
        raise argparse.ArgumentTypeError(f"must be an integer from 0 to 17, got {value}")
    return value


def parse_joints(text: str, robot, degrees: bool) -> np.ndarray:
    """Parse ``"q1,...,qn"`` into joint values (n,) in rad/mm, with clear errors."""
    parts = [p.strip() for p in text.replace(";", ",").split(",")]
    if parts and not parts[-1] and len(parts) == robot.n_joints + 1:
        parts = parts[:-1]  # one trailing comma
    empty = [k + 1 for k, p in enumerate(parts) if not p]
    if empty:
        raise CommandError(f"--joints: value {empty[0]} of {text!r} is empty (give every joint a number)")
    try:
        values = np.array([float(p) for p in parts])
    except ValueError:
        bad = next(p for p in parts if not _is_number(p))
        raise CommandError(f"--joints must be comma-separated numbers, got {bad!r} in {text!r}") from None
    if values.size != robot.n_joints:
        raise CommandError(
            f"--joints has {values.size} values but robot {robot.name!r} has {robot.n_joints} joints"
        )
    if not np.all(np.isfinite(values)):
        raise CommandError(f"--joints has a non-finite value: {text!r}")
    if degrees:
        revolute = np.array([t == "R" for t in robot.joint_types])
        values = np.where(revolute, np.deg2rad(values), values)
    return values


def run(args) -> int:
    from kincal.compliance import actual_joints
    from kincal.kinematics import forward_kinematics
    from kincal.robot import RobotError, load_robot

    try:
        robot = load_robot(args.robot)
    except RobotError as exc:
        raise CommandError(str(exc)) from None
    q = parse_joints(args.joints, robot, args.degrees)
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
