"""``kincal export``: write a (calibrated) robot as URDF, or any robot as a kincal robot file."""

from __future__ import annotations

from kincal.cli.arguments import EXIT_FAILURE, CommandError, add_command, add_output, add_robot, logger, robot_inputs
from kincal.io.output import check_output_file

_EPILOG = """\
formats:
  urdf   world --base_joint--> base_link --joint1..N--> link1..N --flange_joint--> flange
         --smr_joint--> smr. Every movable joint turns about its own z axis; its origin is
         the constant part of the DH link (modified, standard or Hayati), so the URDF has
         exactly the geometry of ROBOT: lengths in metres, angles in radians, full double
         precision. Joint limits are the robot file's; effort and velocity are written as 0
         (kincal does not know them).
  toml   a kincal robot file (schema kincal-robot/2), e.g. from a URDF: ROBOT may be a .urdf,
         whose joint axes are re-described in modified DH (same positions for every joint
         value; checked when reading).

URDF holds rigid links only: a robot with a gravity compliance (robot file [compliance], from
calibrate --identify ...,compliance) is exported with a warning on stderr, and the complete
model is written beside the URDF as FILE.kincal.toml (a kincal robot file: use it as ROBOT).

Without --format, OUT's suffix says the format (.urdf or .toml). kincal reads a robot as URDF
from a .urdf file and as a robot file from any other, so --format urdf with OUT ending in .toml,
or toml with OUT ending in .urdf, is refused: the file could not be read back.

examples:
  kincal export runs/my-ur5/robot.toml --out ur5-calibrated.urdf
  kincal export runs/my-ur5/robot.toml --format urdf --out ur5-calibrated.urdf
  kincal export vendor_arm.urdf --format toml --out vendor_arm.toml
"""


def add_parser(subparsers) -> None:
    parser = add_command(subparsers, "export", run, help="write a (calibrated) robot as URDF, or a URDF as a kincal robot file",
                         description="Export ROBOT (a built-in name, a robot file or a URDF) to another format: URDF "
                         "for robot programming and simulation tools, or a kincal robot file.", epilog=_EPILOG)
    add_robot(parser)
    parser.add_argument("--format", choices=FORMATS, help="output format (default: from OUT's suffix, .urdf or .toml)")
    add_output(parser, "FILE", "output file")


#: Output formats and the suffix that makes a file of each (``load_robot`` reads ``.urdf`` as URDF).
FORMATS = ("urdf", "toml")


def output_format(out, requested: str | None) -> str:
    """The format to write OUT in: ``requested``, or the one its suffix names; CommandError (exit 2) when
    there is none, or when ``requested`` contradicts the suffix (kincal could not read the file back)."""
    suffix = out.suffix.lower().lstrip(".")
    if requested is None:
        if suffix not in FORMATS:
            raise CommandError(f"cannot tell the format of {out} from its suffix: name it *.urdf or *.toml, "
                               "or pass --format urdf|toml")
        return suffix
    if suffix in FORMATS and suffix != requested:
        raise CommandError(f"--format {requested} but {out} ends in .{suffix}: kincal would read it back as "
                           f"{'URDF' if suffix == 'urdf' else 'a robot file'}; name it *.{requested}")
    return requested


def run(args) -> int:
    inputs = robot_inputs(args.robot)
    check_output_file(args.out, force=args.force, inputs=inputs)
    fmt = output_format(args.out, args.format)
    from kincal.formats.robot_file import write_robot_file
    from kincal.formats.robots import load_robot
    from kincal.formats.urdf import urdf_omissions, write_urdf

    robot = load_robot(args.robot)
    out = args.out
    omissions = urdf_omissions(robot) if fmt == "urdf" else []
    sidecar = out.with_name(out.name + ".kincal.toml")
    if omissions:
        check_output_file(sidecar, force=args.force, inputs=inputs)
    try:  # both writers write a temporary file beside OUT and rename it: OUT is complete or untouched
        if fmt == "urdf":
            write_urdf(robot, out)
            if omissions:
                write_robot_file(robot, sidecar, angle_unit="rad", length_unit="mm")
        else:
            write_robot_file(robot, out, angle_unit="rad", length_unit="mm")
    except OSError as exc:
        raise CommandError(f"cannot write {out}: {exc}", EXIT_FAILURE) from None
    for omission in omissions:
        logger.warning("%s does not hold %s; the complete model is in %s", out, omission, sidecar)
    extra = f", Hayati joints {list(robot.hayati)}" if robot.hayati else ""
    print(f"wrote {out}: {robot.name}, {robot.n_joints} joints ({robot.convention} DH{extra}) as {fmt}")
    return 0
