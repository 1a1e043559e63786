"""``kincal import``: convert instrument/controller measurement files to kincal datasets."""

from __future__ import annotations

import warnings
from pathlib import Path

from kincal.cli.arguments import (ROBOT_HELP, add_command, add_output, add_robot, check_output, output_folder,
                                  robot_inputs)
from kincal.errors import InputError

_EPILOG = """\
A mapping file (TOML, schema kincal-import/1; see kincal.formats.importing) says how to read the
files; options given on the command line override its entries. Without --mapping, at least
--joints, --joint-unit and --position are needed.

output: DIR/STEM.csv and DIR/STEM.meta.json for every FILE (STEM its file name without the
extension), in the kincal dataset format: q1_rad..qn_rad, x_mm, y_mm, z_mm, and when mapped
sx_mm.. (position std), rx_rad.. (orientation, roll/pitch/yaw R = Rz Ry Rx), srx_rad..,
temperature_degc. Joints in rad and lengths in mm round-trip bit-exactly.

ROBOT wins over the mapping file's robot key (a different one is refused).

example (the UR10 data shipped with kincal):
  kincal import ur10 data/real/ur10-landgraf2021/source/Series_*/measurements_*.csv \\
      --mapping data/real/ur10-landgraf2021/mapping.toml --out runs/ur10-converted
  (data/real/ur10-landgraf2021/PROVENANCE.md: the shipped converted/ is a copy of that folder)
"""


def add_parser(subparsers) -> None:
    parser = add_command(
        subparsers, "import", run, help="convert measurement files as instruments export them (delimiter, decimal comma, "
        "column names, units) into kincal datasets",
        description="Read measurement files exported by a laser tracker or a robot controller (any delimiter, "
        "decimal comma, own column names, rad/deg, m/mm, optional per-point standard deviations and orientations) "
        "and write them as kincal datasets.", epilog=_EPILOG)
    add_robot(parser, help=ROBOT_HELP + "; the joints are checked against it")
    parser.add_argument("files", nargs="+", type=Path, metavar="FILE", help="measurement file(s) to convert")
    parser.add_argument("--mapping", type=Path, metavar="MAP.toml", help="mapping file (kincal-import/1)")
    parser.add_argument("--delimiter", metavar="C", help="field delimiter, one character ('\\t' for tab)")
    parser.add_argument("--decimal", choices=(".", ","), help="decimal separator")
    parser.add_argument("--joints", metavar="C1,...,Cn", help="joint columns, q1 to qn")
    parser.add_argument("--joint-unit", choices=("rad", "deg", "mm", "m"), help="unit of the joint columns")
    parser.add_argument("--position", metavar="CX,CY,CZ", help="measured position columns")
    parser.add_argument("--position-unit", choices=("mm", "m"), help="unit of the position (and std) columns")
    parser.add_argument("--position-std", metavar="CX,CY,CZ", help="per-point position std columns")
    parser.add_argument("--orientation", metavar="CA,CB,CC", help="measured orientation columns (Euler angles)")
    parser.add_argument("--orientation-unit", choices=("deg", "rad"), help="unit of the orientation columns")
    parser.add_argument("--orientation-convention", metavar="SEQ",
                        help="Euler sequence: 'xyz' extrinsic = roll/pitch/yaw (default), 'XYZ' intrinsic, ...")
    parser.add_argument("--orientation-std", metavar="CA,CB,CC", help="per-point orientation std columns")
    parser.add_argument("--temperature", metavar="C", help="temperature column [degC]")
    add_output(parser)


def build_mapping(args):
    """The mapping of the command line: the mapping file (if any) with the options applied."""
    from kincal.formats.importing import ImportMapping, read_mapping

    overrides = dict(
        joint_columns=args.joints, joint_unit=args.joint_unit, position_columns=args.position,
        position_unit=args.position_unit, position_std_columns=args.position_std,
        orientation_columns=args.orientation, orientation_unit=args.orientation_unit,
        orientation_convention=args.orientation_convention, orientation_std_columns=args.orientation_std,
        temperature_column=args.temperature, decimal=args.decimal,
        delimiter="\t" if args.delimiter == "\\t" else args.delimiter,
    )
    if args.mapping is not None:
        return read_mapping(args.mapping).replace(**overrides)
    absent = [flag for flag, key in (("--joints", "joint_columns"), ("--joint-unit", "joint_unit"),
                                     ("--position", "position_columns")) if overrides[key] is None]
    if absent:
        raise InputError(f"without --mapping, give {', '.join(absent)}")
    return ImportMapping(**{k: v for k, v in overrides.items() if v is not None}, source="command line")


def run(args) -> int:
    from kincal.formats.dataset import read_dataset, write_dataset
    from kincal.formats.importing import import_measurements
    from kincal.formats.robots import load_robot
    from kincal.model.dataset import DatasetError

    mapping = build_mapping(args)
    robot = load_robot(args.robot)
    if mapping.robot and load_robot(mapping.robot).name != robot.name:
        raise InputError(f"ROBOT {args.robot!r} is {robot.name!r} but the mapping file {str(args.mapping)!r} is for "
                         f"{mapping.robot!r}; give the mapping's robot or another mapping")
    stems = [f.stem for f in args.files]
    repeated = sorted({s for s in stems if stems.count(s) > 1})
    if repeated:
        raise InputError(f"input files share the name(s) {', '.join(repeated)}; convert them into separate --out folders")
    inputs = list(args.files) + ([args.mapping] if args.mapping else []) + robot_inputs(args.robot)
    check_output(args, inputs=inputs)
    datasets = [import_measurements(path, mapping, robot=args.robot) for path in args.files]  # all read, then written
    with output_folder(args, inputs=inputs) as tmp:
        for path, dataset in zip(args.files, datasets):
            target = write_dataset(dataset, tmp / f"{path.stem}.csv", angle_unit="rad", length_unit="mm")
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # joint-limit warnings were the reader's business
                try:  # what was written reads back; a refusal names the input, not the hidden staging copy
                    read_dataset(target, n_parameters=0)
                except DatasetError as exc:
                    raise InputError(f"{path}: " + str(exc).replace(f"{target}: ", "").replace(str(target), str(path))
                                     ) from None
            extras = [k for k in ("position_std", "orientations", "orientation_std", "temperature")
                      if getattr(dataset, k) is not None]
            print(f"{path} -> {args.out / target.name}: {dataset.n_poses} rows, {dataset.n_joints} joints"
                  + (f", with {', '.join(extras)}" if extras else ""))
    return 0
