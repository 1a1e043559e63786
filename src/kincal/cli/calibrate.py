"""``kincal calibrate``: identify a robot's deviations from a measurement file."""

from __future__ import annotations

import argparse
import csv
import io
import json
import os
import shutil
import tempfile
import textwrap
from pathlib import Path

import numpy as np

from kincal.cli import CommandError

_EPILOG = """\
methods:
  lse         linear least squares on the stacked Jacobian at nominal (III.7), minimum norm
  lm          Levenberg-Marquardt nonlinear least squares (robust loss: -o loss=soft_l1 -o f_scale=3)
  ekf-memoir  the memoir's EKF exactly: P0 = Q = 1e-4 I, R = 1e-4 I3, Jacobian at nominal
  ekf         EKF relinearised at the current estimate, per-parameter prior scales, Q = 0
  iekf        iterated EKF (Gauss-Newton per update, then relinearised passes)
  ukf         unscented KF (II.24)-(II.38)
  (and any other registered method, e.g. the particle filters)

method options: -o KEY=VALUE, repeated; VALUE is read as JSON when it parses (numbers, true,
lists, {"d2": 0.5}), else as a string, e.g. -o measurement_std=0.02 -o kappa=memoir.

output: DIR/result.json (deviations by name with std, position errors (III.24) mean/RMS/max in
mm before and after calibration on the identification and validation sets, method, options,
diagnostics) and DIR/deviations.csv. DIR is built in a temporary folder and renamed into
place; an existing DIR is refused unless --force.

example:
  kincal calibrate rs10n data/campaigns/rs10n-memoir/identification.csv --method ekf \\
      --validate data/campaigns/rs10n-memoir/validation.csv --out runs/ekf
"""


def add_parser(subparsers) -> None:
    parser = subparsers.add_parser(
        "calibrate",
        help="identify the parameter deviations from an identification CSV (EKF, UKF, LM, ...)",
        description=textwrap.fill(
            "Identify the geometric deviations of ROBOT from laser-tracker measurements "
            "(IDENTIFICATION.csv, kincal-dataset/1 format), optionally check them on a validation "
            "set, and write the result folder.", width=92),
        epilog=_EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("robot", metavar="ROBOT", help="built-in robot name (e.g. rs10n) or robot file (TOML)")
    parser.add_argument("identification", metavar="IDENTIFICATION.csv", type=Path, help="identification measurements")
    parser.add_argument("--method", required=True, help="identification method (see below)")
    parser.add_argument("--validate", metavar="VALIDATION.csv", type=Path, help="validation measurements")
    parser.add_argument("--mask", metavar="NAMES", help="comma-separated parameters to identify (default: all)")
    parser.add_argument("--identify", default="dh", metavar="GROUPS",
                        help="parameter groups, comma-separated from dh, smr, base (default: dh)")
    parser.add_argument("-o", "--option", action="append", default=[], metavar="KEY=VALUE",
                        help="method option (repeatable)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the method's random generator")
    parser.add_argument("--out", required=True, type=Path, metavar="DIR", help="output folder")
    parser.add_argument("--force", action="store_true", help="replace DIR if it exists")
    parser.set_defaults(func=run)


def parse_options(items) -> dict:
    """``["k=v", ...]`` → dict, values parsed as JSON when possible."""
    options = {}
    for item in items:
        key, sep, value = item.partition("=")
        key = key.strip().replace("-", "_")
        if not sep or not key.isidentifier():
            raise CommandError(f"--option must be KEY=VALUE, got {item!r}")
        try:
            options[key] = json.loads(value)
        except json.JSONDecodeError:
            options[key] = value
    return options


def _write_outputs(out: Path, files: dict[str, str], force: bool) -> None:
    """Write ``{name: text}`` into ``out`` atomically (temp folder, then rename)."""
    out = out.resolve()
    parent = out.parent
    parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(dir=parent, prefix=f".{out.name}.partial."))
    try:
        for name, text in files.items():
            (tmp / name).write_text(text, encoding="utf-8")
        if out.exists():
            if not force:
                raise CommandError(f"output folder {out} already exists (use --force to replace it)")
            old = Path(tempfile.mkdtemp(dir=parent, prefix=f".{out.name}.old."))
            os.replace(out, old / out.name)
            os.replace(tmp, out)
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.replace(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def deviations_csv(result) -> str:
    """``name,unit,estimate,std,identified`` rows, mm and rad."""
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(["name", "unit", "estimate", "std", "identified"])
    std = result.std
    for i, (name, unit, value) in enumerate(zip(result.names, result.units, result.estimate)):
        writer.writerow([name, unit, repr(float(value)), "" if std is None else repr(float(std[i])),
                         int(bool(result.mask[i]))])
    return buffer.getvalue()


def _error_block(evaluation) -> dict:
    out = {}
    for reference in ("measured", "truth"):
        if reference in evaluation:
            block = evaluation[reference]
            out[f"vs_{reference}"] = {
                "before": {k: block["before"][k] for k in ("mean", "rms", "max", "std", "n")},
                "after": {k: block["after"][k] for k in ("mean", "rms", "max", "std", "n")},
            }
    return out


def run(args) -> int:
    from kincal.calibration import available_methods, calibrate
    from kincal.calibration.base import _jsonable
    from kincal.dataset import read_dataset
    from kincal.metrics import evaluate, noise_floor
    from kincal.model import CalibrationModel
    from kincal.robot import RobotError, load_robot

    # Everything that can be checked is checked before any computation.
    if args.out.exists() and not args.force:
        raise CommandError(f"output folder {args.out} already exists (use --force to replace it)")
    if args.method not in available_methods():
        raise CommandError(f"unknown method {args.method!r}; available: {', '.join(available_methods())}")
    try:
        robot = load_robot(args.robot)
    except RobotError as exc:
        raise CommandError(str(exc)) from None
    options = parse_options(args.option)
    identify = tuple(g.strip() for g in args.identify.split(",") if g.strip())
    identification = read_dataset(args.identification, robot)
    validation = read_dataset(args.validate, robot, n_parameters=0) if args.validate else None
    for data in (identification, validation):
        if data is not None and data.robot and data.robot != robot.name:
            raise CommandError(f"dataset {data.source} was measured on {data.robot!r}, not on {robot.name!r}")

    result = calibrate(robot, identification, args.method, identify=identify, mask=args.mask,
                       rng=np.random.default_rng(args.seed), **options)

    errors = {"identification": _error_block(evaluate(robot, identification, result.estimate, identify=identify))}
    floor = None
    if validation is not None:
        errors["validation"] = _error_block(evaluate(robot, validation, result.estimate, identify=identify))
        sigma = float(result.options.get("measurement_std") or 0.01)
        mask = result.mask
        J = CalibrationModel(robot, identification.joints, identify=identify).jacobian(result.estimate)[..., mask]
        Jv = CalibrationModel(robot, validation.joints, identify=identify).jacobian(result.estimate)[..., mask]
        f = noise_floor(J, Jv, sigma**2 * np.eye(3))
        floor = {"measurement_std_mm": sigma, "rms_vs_truth_mm": f["rms_vs_truth"],
                 "rms_vs_measured_mm": f["rms_vs_measured"],
                 "note": "validation RMS of an efficient estimator, from the Fisher information at the estimate"}
    summary = result.summary()
    document = {
        "schema": "kincal-calibration/1",
        "robot": robot.name,
        "identification": str(args.identification),
        "validation": None if validation is None else str(args.validate),
        "method": result.method,
        "options": summary["options"],
        "groups": list(result.groups),
        "mask": [n for n, m in zip(result.names, result.mask) if m],
        "deviations": {p["name"]: {"estimate": p["estimate"], "std": p["std"], "unit": p["unit"],
                                   "identified": p["identified"]} for p in summary["parameters"]},
        "position_errors_mm": errors,
        "noise_floor": floor,
        "diagnostics": summary["diagnostics"],
        "run_time_s": result.run_time_s,
        "seed": args.seed,
    }
    text = json.dumps(_jsonable(document), indent=2, allow_nan=False) + "\n"
    _write_outputs(args.out, {"result.json": text, "deviations.csv": deviations_csv(result)}, args.force)
    ident = errors["identification"]["vs_measured"]
    print(f"{result.method}: identification RMS {ident['before']['rms']:.4f} -> {ident['after']['rms']:.4f} mm")
    if validation is not None:
        val = errors["validation"]["vs_measured"]
        print(f"{result.method}: validation RMS {val['before']['rms']:.4f} -> {val['after']['rms']:.4f} mm "
              f"(noise floor {floor['rms_vs_measured_mm']:.4f} mm)")
    print(f"wrote {args.out}/result.json and deviations.csv")
    return 0
