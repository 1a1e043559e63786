"""``kincal simulate``: write a simulated laser-tracker campaign to a folder."""

from __future__ import annotations

import json

from kincal.cli.arguments import (EXIT_FAILURE, CommandError, add_angle_unit, add_command, add_number_list, add_output,
                                  add_robot, add_seed, check_output, integer, noise_spec, output_folder, robot_inputs)
from kincal.errors import InputError

CAMPAIGN_SCHEMA = "kincal-campaign/1"

#: Most configurations one ``kincal simulate`` writes (identification + validation).
MAX_CONFIGURATIONS = 100_000  # measured: 10^5 in 59 s and 151 MB max RSS (2-core machine)

_NOISE_HELP = """\
noise SPEC (lengths in mm):
  gaussian:SIGMA          Gaussian, per-axis std SIGMA (the memoir: gaussian:0.01, R = 1e-4 I3)
  gaussian:SX,SY,SZ       Gaussian with a std per axis
  student-t:SCALE:NU      Student-t per axis; SCALE is the scale parameter, not the std
                          (std = SCALE*sqrt(NU/(NU-2)) for NU > 2, infinite otherwise)
  outliers:SIGMA:F:SOUT   Gaussian SIGMA; a fraction F of the measurements are outliers
                          with Gaussian std SOUT instead
  laplace:SIGMA           Laplace per axis with std SIGMA (scale SIGMA/sqrt(2))
  tracker:A:B[:mpe|sigma] distance-dependent tracker accuracy U = A + B*d, d the tracker-SMR
                          distance in m (B in mm/m, e.g. tracker:0.015:0.006 = 15 um + 6 um/m);
                          'mpe' (default): U is a maximum permissible error, sigma = U/2 per axis;
                          'sigma': sigma = U per axis

coverage (workspace region of the SMR, scaled on the robot's reach R):
  large   the memoir's "large configuration" (Figure 20): 0.30-0.95 R from the base axis,
          -0.25..0.75 R in height, within 60 deg of the tracker's azimuth
  small   the "small configuration" (Figure 19): 0.45-0.65 R out, 0..0.25 R up, within 12 deg
  full    no restriction

output: DIR/identification.csv, DIR/validation.csv (columns q1_deg..qN_deg, x_mm, y_mm, z_mm,
x_true_mm, y_true_mm, z_true_mm), their sidecars *.meta.json, and DIR/campaign.json (truth and
settings).

limits: at most MAX_CONFIGURATIONS configurations in all (--n-identification + --n-validation),
so that memory and time stay bounded.

example:
  kincal simulate rs10n --truth memoir --n-identification 100 --n-validation 100 \\
      --noise gaussian:0.01 --seed 20240601 --out runs/rs10n-memoir
"""


def add_parser(subparsers) -> None:
    parser = add_command(
        subparsers, "simulate", run, help="simulate a laser-tracker campaign: identification and validation CSVs plus truth",
        description="Simulate the memoir's laser-tracker campaign (III.3): random joint configurations within the "
        "joint limits, free of collisions (floor, self, keep-out zone around the base, tracker beam) and with the "
        "SMR facing the tracker; a true arm (nominal plus true deviations); the tracker's noisy measurements of the "
        "SMR.", epilog=_NOISE_HELP.replace("MAX_CONFIGURATIONS", f"{MAX_CONFIGURATIONS:,}"))
    add_robot(parser)
    parser.add_argument("--truth", choices=("memoir", "realistic", "none"), default="memoir",
                        help="true deviations: the memoir's Table 3 EKF+PF column, seeded random "
                        "manufacturing-size deviations, or none (default: memoir)")
    parser.add_argument("--n-identification", type=integer(1), default=100, metavar="N",
                        help="identification configurations, at least 1 (default: 100)")
    parser.add_argument("--n-validation", type=integer(0), default=100, metavar="M",
                        help="validation configurations (default: 100)")
    parser.add_argument("--noise", type=noise_spec, default="gaussian:0.01", metavar="SPEC",
                        help="measurement noise model, see below (default: gaussian:0.01)")
    parser.add_argument("--coverage", choices=("small", "large", "full"), default="large",
                        help="workspace region of the SMR (default: large)")
    add_number_list(parser, "--tracker", n=3, metavar="X,Y,Z", default=None,
                    help="tracker position in the world frame, mm (default: 2 reaches in front of the base)")
    add_seed(parser, "seed of the configurations, truth and noise")
    add_angle_unit(parser, "unit of the joint columns written (rad round-trips bit-exactly)")
    add_output(parser)


def run(args) -> int:
    inputs = robot_inputs(args.robot)
    check_output(args, inputs=inputs)
    from kincal.formats.dataset import write_dataset
    from kincal.formats.robots import load_robot
    from kincal.simulation import simulate_campaign
    from kincal.simulation.configurations import ConfigurationError

    robot = load_robot(args.robot)
    noise = args.noise
    if args.n_identification + args.n_validation > MAX_CONFIGURATIONS:
        raise InputError(f"--n-identification + --n-validation = {args.n_identification + args.n_validation:,} "
                         f"configurations is above the limit of {MAX_CONFIGURATIONS:,}; simulate several "
                         "campaigns with different --seed instead")
    try:
        identification, validation = simulate_campaign(
            robot, truth=args.truth, n_identification=args.n_identification, n_validation=args.n_validation,
            noise=noise, coverage=args.coverage, tracker_position=args.tracker, rng=args.seed)
    except ConfigurationError as exc:
        raise CommandError(str(exc), EXIT_FAILURE) from None
    settings = {"command": "kincal simulate", "robot": args.robot, "truth": args.truth,
                "n_identification": args.n_identification, "n_validation": args.n_validation, "noise": noise.spec,
                "coverage": args.coverage, "tracker": args.tracker, "seed": args.seed, "angle_unit": args.angle_unit}
    campaign = {"schema": CAMPAIGN_SCHEMA, "robot": identification.robot,
                "files": {"identification": "identification.csv", "validation": "validation.csv"},
                "settings": settings, "truth": identification.truth,
                "metadata": {k: v for k, v in identification.metadata.items() if k != "group"}}
    with output_folder(args, inputs=inputs) as tmp:
        write_dataset(identification, tmp / "identification.csv", angle_unit=args.angle_unit)
        write_dataset(validation, tmp / "validation.csv", angle_unit=args.angle_unit)
        (tmp / "campaign.json").write_text(json.dumps(campaign, indent=2) + "\n", encoding="utf-8")
    print(f"wrote {args.out}: {len(identification)} identification + {len(validation)} validation "
          f"configurations, truth {args.truth}, noise {noise.spec}, seed {args.seed}")
    return 0
