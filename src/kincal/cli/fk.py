"""``kincal fk``: forward kinematics of one configuration, or of every row of a joints file."""

from __future__ import annotations

import argparse
import csv
import os
import re
import sys

import numpy as np

from kincal.cli import EXIT_FAILURE, CommandError


def add_parser(subparsers) -> None:
    parser = subparsers.add_parser(
        "fk",
        help="print the base-to-flange transform and the SMR position of one configuration",
        description="Forward kinematics (I.5) of one joint configuration: prints the 4x4 "
        "transform from the robot base to the flange and the SMR position, in mm. "
        "If the robot has a base frame other than the identity, the world (tracker) "
        "frame values are printed too. A robot file with a gravity compliance ([compliance]) is "
        "evaluated at the joints it reaches (commanded + deflection). With --joints-file FILE.csv "
        "(joint columns q1_deg…qN_deg or q1_rad…, _mm/_m for prismatic joints, as in a measurement file; "
        "other columns are ignored) it writes one CSV row x_mm,y_mm,z_mm per configuration: the SMR "
        "position in the world (tracker) frame, to stdout or to --out FILE.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    parser.add_argument("robot", metavar="ROBOT", help="built-in robot name (e.g. rs10n) or robot file (TOML)")
    which = parser.add_mutually_exclusive_group(required=True)
    which.add_argument(
        "--joints", metavar="Q1,...,QN",
        help="comma-separated joint values: rad (or deg with --degrees) for revolute, mm for prismatic joints",
    )
    which.add_argument("--joints-file", metavar="FILE.csv",
                       help="many configurations: a CSV with columns q1_deg…qN_deg or q1_rad… (see above)")
    parser.add_argument("--out", metavar="FILE", help="with --joints-file: write the positions CSV there, not stdout")
    parser.add_argument("--force", action="store_true", help="with --out: replace an existing file")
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
    if args.joints_file is not None:
        return run_joints_file(args, robot)
    if args.out is not None:
        raise CommandError("--out needs --joints-file (one configuration is printed)")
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


_JOINT_COLUMN = re.compile(r"^q(\d+)_([a-z]+)$")


def read_joints_file(path, robot) -> np.ndarray:
    """The joint columns of a CSV, shape (M, n) [rad for revolute, mm for prismatic joints].

    Columns ``q1_<unit>`` … ``qN_<unit>`` as in a measurement file (:mod:`kincal.dataset`): one angle
    unit (deg or rad) for the revolute joints, mm or m for the prismatic ones; other columns are
    ignored, so a measurement file is a joints file too.

    Raises
    ------
    CommandError
        Naming the file, and the data row (file line = row + 1) and column at fault.
    """
    from kincal.units import ANGLE_TO_RAD, LENGTH_TO_MM

    where = f"joints file {str(path)!r}"
    try:
        with open(path, newline="", encoding="utf-8") as handle:
            rows = [r for r in csv.reader(handle) if any(cell.strip() for cell in r)]
    except OSError as exc:
        raise CommandError(f"cannot read {where}: {exc.strerror}") from None
    except UnicodeDecodeError:
        raise CommandError(f"{where} is not a UTF-8 text file") from None
    if len(rows) < 2:
        raise CommandError(f"{where} has no configurations (expected a header q1_deg,...,q{robot.n_joints}_deg "
                           "and one row per configuration)")
    header = [h.strip() for h in rows[0]]
    columns = {}
    for k, name in enumerate(header):
        m = _JOINT_COLUMN.match(name)
        if m:
            if int(m.group(1)) in columns:
                raise CommandError(f"{where}: joint {m.group(1)} appears twice (column {k + 1}, {name!r})")
            columns[int(m.group(1))] = (k, m.group(2))
    expected = list(range(1, robot.n_joints + 1))
    if sorted(columns) != expected:
        missing = [f"q{j}" for j in expected if j not in columns]
        extra = [f"q{j}" for j in sorted(columns) if j not in expected]
        raise CommandError(f"{where}: robot {robot.name!r} has {robot.n_joints} joints; "
                           + (f"missing column(s) {', '.join(missing)}" if missing else
                              f"extra column(s) {', '.join(extra)}") + " (q1_deg… or q1_rad…)")
    scale = np.empty(robot.n_joints)
    angle_units = set()
    for j, kind in zip(expected, robot.joint_types):
        k, unit = columns[j]
        table = ANGLE_TO_RAD if kind == "R" else LENGTH_TO_MM
        if unit not in table:
            raise CommandError(f"{where}: column {header[k]!r}: joint {j} is {'revolute' if kind == 'R' else 'prismatic'}, "
                               f"its unit must be one of {', '.join(table)}")
        angle_units |= {unit} if kind == "R" else set()
        scale[j - 1] = table[unit]
    if len(angle_units) > 1:
        raise CommandError(f"{where}: mixed angle units ({', '.join(sorted(angle_units))}); use one for every joint")
    q = np.empty((len(rows) - 1, robot.n_joints))
    for r, row in enumerate(rows[1:], start=1):
        for j in expected:
            k = columns[j][0]
            cell = row[k].strip() if k < len(row) else ""
            try:
                q[r - 1, j - 1] = float(cell)
            except ValueError:
                q[r - 1, j - 1] = np.nan
            if not np.isfinite(q[r - 1, j - 1]):
                raise CommandError(f"{where}: data row {r} (file line {r + 1}), column {header[k]!r}: "
                                   f"{cell!r} is not a finite number")
    return q * scale


def run_joints_file(args, robot) -> int:
    """``--joints-file``: the SMR position of every configuration, as CSV ``x_mm,y_mm,z_mm`` (world frame)."""
    from kincal.cli._output import check_output_file
    from kincal.compliance import actual_joints
    from kincal.kinematics import smr_positions

    if args.degrees:
        raise CommandError("--degrees applies to --joints; a joints file names its unit in each column (q1_deg…)")
    out = None if args.out is None else check_output_file(args.out, force=args.force, inputs=[args.joints_file])
    q = read_joints_file(args.joints_file, robot)
    outside = ~robot.within_limits(q)
    if outside.any():
        rows = np.flatnonzero(outside) + 1
        print(f"kincal fk: warning: {rows.size} configuration(s) outside the limits of robot {robot.name!r} "
              f"(data row(s) {', '.join(map(str, rows[:10]))}{' …' if rows.size > 10 else ''})", file=sys.stderr)
    positions = smr_positions(robot, actual_joints(robot, q))  # world frame; the robot file's compliance, if any
    text = "x_mm,y_mm,z_mm\n" + "".join(",".join(f"{v:.{args.precision}f}" for v in p) + "\n" for p in positions)
    if out is None:
        sys.stdout.write(text)
        return 0
    temporary = out.with_name(f".{out.name}.partial.{os.getpid()}")
    try:  # complete or untouched: written beside OUT, then renamed
        temporary.write_text(text, encoding="utf-8")
        os.replace(temporary, out)
    except OSError as exc:
        temporary.unlink(missing_ok=True)
        raise CommandError(f"cannot write {out}: {exc}", EXIT_FAILURE) from None
    print(f"wrote {out}: {len(positions)} SMR positions of robot {robot.name!r} (world frame, mm)", file=sys.stderr)
    return 0
