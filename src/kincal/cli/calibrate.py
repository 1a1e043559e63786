"""``kincal calibrate``: calibrate an arm (:func:`kincal.arm.workflow.calibrate_arm`) from tracker measurements."""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path

from kincal.cli.arguments import (ALARM_CODES, EXIT_FAILURE, CommandError, add_command, add_identify, add_number_list,
                                  add_output, add_robot, add_seed, check_output, check_same_robot, logger, output_folder,
                                  parse_options, robot_inputs, strict_exit, warnings_logged)
from kincal.errors import InputError

_EPILOG = """\
what it does:
  1. registration (with base in --identify): the closed-form rigid fit of the nominal SMR
     positions onto the measured ones gives the start of the base frame (tracker -> base);
  2. selection: QR with column pivoting of the column-scaled identification Jacobian picks a
     set of identifiable parameters, base frame first, then SMR offset, then DH; the others
     are fixed at nominal and the report names the combination each one is merged into
     (e.g. theta1 - base_rz: a theta1 deviation is absorbed by the base frame);
  3. identification with --method; 4. errors before/after, noise (assumed and estimated from the
     residuals), noise floor at the estimated level; 5. self-checks (alarms); 6. the output folder.

methods:
  lm          Levenberg-Marquardt nonlinear least squares (default; robust loss: -o loss=soft_l1)
  lse         linear least squares on the stacked Jacobian at the start (III.7)
  ekf         EKF relinearised at the current estimate, per-parameter prior scales
  iekf        iterated EKF (Gauss-Newton per update, then relinearised passes)
  ukf         unscented KF (II.24)-(II.38)
  ekf-memoir  the memoir's EKF exactly (P0 = Q = 1e-4 I, R = 1e-4 I3, Jacobian at the start)
  pf-memoir   the memoir's particle filter (collapses on a static vector: flagged)
  smc         tempered SMC sampler of the posterior
  ekf+pf      the memoir's pipeline (ekf-memoir, then pf-memoir)

method options: -o KEY=VALUE, repeated; VALUE is read as JSON when it parses (numbers, true,
lists, {"d2": 0.5}), else as a string. One vocabulary for every method (kincal.calibration.spec):
  measurement_std=S         tracker noise sigma [mm]: one value, [SX,SY,SZ] per tracker axis;
                            default: the file's per-point uncertainties if it has them, else 0.01
                            (the memoir's R = 1e-4 I3)
  measurement_covariance=C  full 3x3 R [mm^2] instead
  prior_std=S               prior sigma per parameter [mm or rad]: one value, {"mm": 2, "rad": 0.05},
                            {"d2": 0.5} (others default) or a list; default 2 mm / 0.05 rad
                            (ekf-memoir: 0.01, the memoir's P0 = 1e-4 I); SMR and base translations
                            10 mm
  prior_covariance=C        the prior covariance instead (a variance, variances or a matrix)
  prior_mean=X              centre of the prior (smc; the filters centre theirs at start)
  process_std=S             random-walk sigma per step, same forms (default 0: static; ekf-memoir
                            and pf-memoir 0.01, the memoir's Q = 1e-4 I)
  process_covariance=C      the random-walk covariance instead
  start=X                   initial guess (list or {"d2": 0.1}) for ekf, iekf, ukf, lm, pf-memoir, smc
and each method's own options (an unknown KEY is refused with the list and a suggestion). A field
the method does not use (a prior for lm, a process noise for smc) is not an error: a note line
says so and result.json records it (options.not_used).

alarms (every run checks its own result; printed in the summary, report.md and result.json):
  worse-than-start, particle-collapse, not-converged, ill-conditioned, absurd-uncertainty,
  absurd-geometry, noise-mismatch, degenerate-measurements, unidentified-direction,
  frame-mismatch (the validation set is in another frame: kincal validate ... --identify base),
  validation-error (validation RMS far above the identification RMS and the noise floor).
  Where the least-squares covariance is scaled by the residual variance (lm, lse, full pose), a
  residual above the assumed sigma is reported with the estimated sigma, not an alarm.
  Thresholds: kincal.calibration.alarms (book chapter "Calibrate your own arm", "Alarms").

files:
  *.csv             kincal-dataset/1: one row per pose, unit-named columns q1_deg..qN_deg
                    (or _rad), x_mm, y_mm, z_mm (or _m), measured in the tracker frame;
                    optional sidecar NAME.meta.json
output folder DIR:
  robot.toml        the calibrated robot, same schema, the compliance included: use it again as
                    ROBOT, or check it on new measurements with kincal validate
  deviations.csv    name, unit, status (identified/merged/fixed), estimate, std [mm, rad]
  result.json       everything, machine-readable (kincal-calibration/2)
  report.md         before/after error statistics, base frame, SMR offset, parameters,
                    fixed/merged parameters and why; figures/delta_e.png, figures/parameters.png

examples:
  kincal calibrate data/examples/ur5.toml data/examples/ur5-tracker/identification.csv \\
      --validate data/examples/ur5-tracker/validation.csv --identify base,tool,dh --out runs/ur5
  kincal calibrate runs/ur5/robot.toml new-campaign.csv --method iekf --out runs/ur5-again
"""


def add_parser(subparsers) -> None:
    parser = add_command(
        subparsers, "calibrate", run, help="calibrate an arm (base frame, SMR offset, DH deviations) from tracker measurements",
        description="Identify the base frame (tracker to robot base), the SMR/tool offset and the DH deviations of "
        "ROBOT from laser-tracker measurements (IDENTIFICATION.csv), check them on a validation set, and write the "
        "calibrated robot file, the deviations with their uncertainties, result.json and a report into DIR.",
        epilog=_EPILOG, codes=ALARM_CODES)
    add_robot(parser)
    parser.add_argument("identification", metavar="IDENTIFICATION.csv", type=Path,
                        help="identification measurements (kincal-dataset/1 CSV)")
    parser.add_argument("--method", default="lm", help="identification method (default lm; see below)")
    parser.add_argument("--validate", metavar="VALIDATION.csv", type=Path,
                        help="validation measurements, not used for identification (recommended)")
    add_identify(parser, "parameter groups, comma-separated from base, tool (= smr), dh, compliance (gravity "
                 "deflection of joints 2 and 3, lm only, with dh); without base the robot file's base frame is trusted")
    parser.add_argument("--mask", metavar="NAMES",
                        help="comma-separated candidate parameters (default: every parameter of the groups)")
    parser.add_argument("--no-select", dest="select", action="store_false",
                        help="identify every candidate, without the automatic identifiable-set selection")
    parser.add_argument("--no-register", dest="register", action="store_false",
                        help="start the base frame from the robot file instead of the closed-form registration")
    parser.add_argument("-o", "--option", action="append", default=[], metavar="KEY=VALUE",
                        help="method option or spec field (repeatable), e.g. -o measurement_std=0.05, "
                             "-o prior_std=1.0")
    add_number_list(parser, "--smr", n=3, metavar="X,Y,Z",
                    help="SMR (tool) offset in the flange frame [mm], replacing the robot file's")
    parser.add_argument("--strict", action="store_true",
                        help="exit with code 3 when the result raises any alarm (the output is still written)")
    add_seed(parser, "seed of the method's random generator")
    add_output(parser)
    parser.add_argument("--no-figures", dest="figures", action="store_false", help="do not draw the PNG figures")


def _input_files(args) -> list[Path]:
    from kincal.formats.dataset import sidecar_path

    files = robot_inputs(args.robot)
    for path in (args.identification, args.validate):
        if path is not None:
            files += [path, sidecar_path(path)]
    return files


def _check_input_path(path: Path) -> None:
    """A named error for an input path that cannot be resolved (symlink loop, permission on a folder)."""
    try:
        os.stat(path)
    except FileNotFoundError:
        return  # reported by the reader, which says which file is missing
    except OSError as exc:
        raise InputError(f"cannot read {path}: {exc.strerror or exc}") from None


def run(args) -> int:
    start = time.perf_counter()

    def progress(message: str) -> None:
        logger.info("[%6.2f s] %s", time.perf_counter() - start, message)

    # Everything that can be checked is checked before any computation.
    for path in _input_files(args):
        _check_input_path(path)
    check_output(args, inputs=_input_files(args))
    import numpy as np

    from kincal.arm.report import write_calibration_folder
    from kincal.arm.workflow import CalibrationFailure, calibrate_arm
    from kincal.calibration import available_methods
    from kincal.calibration.base import check_options, not_used_note
    from kincal.calibration.full_pose import FULL_POSE_OPTIONS
    from kincal.formats.dataset import DatasetWarning, read_dataset
    from kincal.formats.robots import load_robot
    from kincal.model.error_model import BASE_NAMES, SMR_NAMES

    if args.method not in available_methods():
        raise InputError(f"--method: unknown method {args.method!r}; available: {', '.join(available_methods())}")
    groups = args.identify
    robot = load_robot(args.robot)
    options = parse_options(args.option)
    # options of the workflow itself (full pose, compliance) rather than of the method
    workflow_only = {"orientation", "compliance_joints", *FULL_POSE_OPTIONS} - {"measurement_std"}
    check_options(args.method, {k: v for k, v in options.items() if k not in workflow_only})
    if args.smr is not None:
        robot = robot.replace(smr=np.array(args.smr))
    n_parameters = (robot.n_parameters if "dh" in groups else 0) + len(SMR_NAMES) * ("smr" in groups) \
        + len(BASE_NAMES) * ("base" in groups)
    progress(f"reading: {args.identification}" + (f" and {args.validate}" if args.validate else ""))
    with warnings_logged(DatasetWarning):
        identification = read_dataset(args.identification, robot, n_parameters=n_parameters)
        validation = read_dataset(args.validate, robot, n_parameters=0) if args.validate else None
    check_same_robot(robot, identification, validation)
    try:
        with warnings_logged():  # one line each, no source line
            arm = calibrate_arm(robot, identification, method=args.method, validation=validation, identify=groups,
                                mask=args.mask, select=args.select, register=args.register,
                                rng=np.random.default_rng(args.seed), progress=progress, **options)
    except (CalibrationFailure, np.linalg.LinAlgError, ArithmeticError) as exc:
        raise CommandError(f"calibration failed: {exc}", EXIT_FAILURE) from None
    except (ValueError, KeyError) as exc:  # kincal.calibration rejects bad options, masks and data so: bad input
        raise InputError(exc.args[0] if isinstance(exc, KeyError) and exc.args else str(exc)) from None
    note = not_used_note(args.method, arm.result.options.get("not_used", {}))
    if note:
        print(f"kincal calibrate: note: {note}", file=sys.stderr)
    inputs = {"robot": str(args.robot), "identification": str(args.identification),
              "validation": None if args.validate is None else str(args.validate),
              "smr": None if args.smr is None else robot.smr.tolist()}
    with output_folder(args, inputs=_input_files(args)) as tmp:
        write_calibration_folder(arm, tmp, inputs=inputs, seed=args.seed, figures=args.figures, progress=progress)
    print_summary(arm, args.out, figures=args.figures)
    return strict_exit(args, arm.alarms)


def print_summary(arm, out, *, figures: bool = True) -> None:
    """The console summary: errors before (as given and registered) and after, noise, alarms."""
    from kincal.calibration.alarms import verdict
    from kincal.arm.workflow import noise_source_label

    errors = arm.errors
    for label in ("identification", "validation"):
        if label not in errors:
            continue
        registered = "registered" in errors[label]
        before = errors[label]["registered" if registered else "nominal"]["measured"]["rms"]
        after = errors[label]["calibrated"]["measured"]["rms"]
        given = (f" (before: {errors[label]['nominal']['measured']['rms']:.4f} mm as given, {before:.4f} mm after "
                 "registration)") if registered else " (before: as given)"
        floor = ""
        if label == "validation" and arm.noise_floor:
            floor = f"; noise floor {arm.noise_floor['rms_vs_measured_mm']:.4g} mm"
        print(f"{arm.result.method}: {label} RMS {before:.4f} -> {after:.4f} mm{given}{floor}")
    if arm.noise:
        print(f"noise: assumed sigma {arm.noise['assumed_std_mm']:.4g} mm ({noise_source_label(arm.noise['source'])}), "
              f"estimated from the residuals {arm.noise['estimated_std_mm']:.4g} mm"
              + ("; the covariance is scaled to the estimate" if arm.noise.get("consequence") else ""))
    fixed = arm.selection.fixed_names
    print(f"{int(arm.selection.selected.sum())} parameters identified, {len(fixed)} fixed or merged"
          + (f" ({', '.join(fixed)})" if fixed else ""))
    if arm.alarms:
        for alarm in arm.alarms:
            print(f"ALARM {alarm}")
        print(f"{verdict(arm.alarms)} (see report.md)")
    else:
        print("checks: no alarm")
    print(f"wrote {out}/ (robot.toml, deviations.csv, result.json, report.md"
          + (", figures/)" if figures else ")"))
