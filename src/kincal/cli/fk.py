"""``kincal fk``: forward kinematics of one configuration, or of every row of a joints file."""

from __future__ import annotations

import re
import sys
from typing import TYPE_CHECKING

from kincal.cli.arguments import (EXIT_FAILURE, EXIT_OK, EXIT_USAGE, add_angle_unit, add_command, add_number_list,
                                  add_robot, integer, logger)
from kincal.errors import InputError
from kincal.io.csv import format_csv
from kincal.io.csv import rows as csv_rows
from kincal.io.files import atomic_write, read_input
from kincal.io.numbers import is_number_text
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


_JOINT_COLUMN = re.compile(r"^q(\d+)_([a-z]+)$")


def read_joints_file(path, robot) -> np.ndarray:
    """The joint columns of a CSV, shape (M, n) [rad for revolute, mm for prismatic joints].

    Columns ``q1_<unit>`` … ``qN_<unit>`` as in a measurement file (:mod:`kincal.formats.dataset`): one angle
    unit (deg or rad) for the revolute joints, mm or m for the prismatic ones; other columns are
    ignored, so a measurement file is a joints file too.  Read once through :mod:`kincal.io`
    (a regular file, size-limited; numbers in the strict syntax of :mod:`kincal.io.numbers`).

    Raises
    ------
    InputError
        Naming the file, and the data row (file line = row + 1) and column at fault.
    """
    import numpy as np

    from kincal.formats.dataset import MAX_FILE_BYTES
    from kincal.units import ANGLE_TO_RAD, LENGTH_TO_MM

    where = f"joints file {str(path)!r}"
    raw = read_input(path, "joints file", limit=MAX_FILE_BYTES, limit_name="kincal.formats.dataset.MAX_FILE_BYTES")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError:
        raise InputError(f"{where} is not a UTF-8 text file") from None
    rows = [r for r in csv_rows(text, where) if any(cell.strip() for cell in r)]
    if len(rows) < 2:
        raise InputError(f"{where} has no configurations (expected a header q1_deg,...,q{robot.n_joints}_deg "
                         "and one row per configuration)")
    header = [h.strip() for h in rows[0]]
    columns = {}
    for k, name in enumerate(header):
        m = _JOINT_COLUMN.match(name)
        if m:
            if int(m.group(1)) in columns:
                raise InputError(f"{where}: joint {m.group(1)} appears twice (column {k + 1}, {name!r})")
            columns[int(m.group(1))] = (k, m.group(2))
    expected = list(range(1, robot.n_joints + 1))
    if sorted(columns) != expected:
        missing = [f"q{j}" for j in expected if j not in columns]
        extra = [f"q{j}" for j in sorted(columns) if j not in expected]
        raise InputError(f"{where}: robot {robot.name!r} has {robot.n_joints} joints; "
                         + (f"missing column(s) {', '.join(missing)}" if missing else
                            f"extra column(s) {', '.join(extra)}") + " (q1_deg… or q1_rad…)")
    scale = np.empty(robot.n_joints)
    angle_units = set()
    for j, kind in zip(expected, robot.joint_types):
        k, unit = columns[j]
        table = ANGLE_TO_RAD if kind == "R" else LENGTH_TO_MM
        if unit not in table:
            raise InputError(f"{where}: column {header[k]!r}: joint {j} is {'revolute' if kind == 'R' else 'prismatic'}, "
                             f"its unit must be one of {', '.join(table)}")
        angle_units |= {unit} if kind == "R" else set()
        scale[j - 1] = table[unit]
    if len(angle_units) > 1:
        raise InputError(f"{where}: mixed angle units ({', '.join(sorted(angle_units))}); use one for every joint")
    q = np.empty((len(rows) - 1, robot.n_joints))
    for r, row in enumerate(rows[1:], start=1):
        for j in expected:
            k = columns[j][0]
            cell = row[k].strip() if k < len(row) else ""
            value = float(cell) if is_number_text(cell) else np.nan
            if not np.isfinite(value):
                raise InputError(f"{where}: data row {r} (file line {r + 1}), column {header[k]!r}: "
                                 f"{cell!r} is not a finite number")
            q[r - 1, j - 1] = value
    return q * scale


def run_joints_file(args, robot) -> int:
    """``--joints-file``: the SMR position of every configuration, as CSV ``x_mm,y_mm,z_mm`` (world frame)."""
    import numpy as np

    from kincal.model.compliance import actual_joints
    from kincal.model.kinematics import smr_positions

    out = None if args.out is None else check_output_file(args.out, force=args.force, inputs=[args.joints_file])
    q = read_joints_file(args.joints_file, robot)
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
