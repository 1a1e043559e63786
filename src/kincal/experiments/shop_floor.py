"""Helpers of the book chapter "From calibration to the shop floor" (``notebooks/08_shop_floor``).

The chapter runs the real commands (:func:`run_command`, the same code as the ``kincal``
script; :func:`show_command` prints one with its output) on a simulated arm: plan →
measure (simulated here by :func:`measure_planned_campaign`) → calibrate → export →
compensate, then moves the simulated true arm to check what the commands promised
(:func:`compensation_check`, :func:`compensation_table`).
"""

from __future__ import annotations

import contextlib
import csv
import io
import shlex
from pathlib import Path

import numpy as np

from kincal.arm.compensation import solve_ik
from kincal.cli import main
from kincal.errors import MissingFileError, check_integer
from kincal.formats.dataset import read_joints, write_dataset
from kincal.model.dataset import Dataset
from kincal.formats.robots import load_robot
from kincal.io.csv import write_csv
from kincal.io.json import read_json
from kincal.model.kinematics import smr_positions
from kincal.model.orientation import rpy_to_matrix
from kincal.model.robot import Robot
from kincal.simulation.configurations import random_configurations
from kincal.simulation.noise import parse_noise
from kincal.simulation.truth import true_deviations
from kincal.units import DEG

#: Defaults of the notebook's parameters cell.
DEFAULTS = {"seed": 1, "robot": "rs10n", "n_poses": 30, "noise": "gaussian:0.01", "n_targets": 200}


def check_parameters(seed=DEFAULTS["seed"], robot=DEFAULTS["robot"], n_poses=DEFAULTS["n_poses"],
                     noise=DEFAULTS["noise"], n_targets=DEFAULTS["n_targets"]) -> dict:
    """Validate the chapter's parameters before it runs (a ValueError names the one at fault)."""
    check_integer("seed", seed, 0)
    try:
        arm = load_robot(robot)
    except ValueError as exc:
        raise ValueError(f"robot: {exc}") from None
    check_integer(f"n_poses (enough equations for {arm.name})", n_poses, 12, 500)
    check_integer("n_targets", n_targets, 1, 10_000)
    try:
        parse_noise(noise)
    except ValueError as exc:
        raise ValueError(f"noise: {exc}") from None
    return {"seed": seed, "robot": robot, "n_poses": n_poses, "noise": noise, "n_targets": n_targets}


def run_command(command: str) -> str:
    """Run one ``kincal …`` command line in this process and return what it printed (ValueError if
    not a kincal command, RuntimeError with its message if it exits non-zero)."""
    words = shlex.split(command)
    if not words or words[0] != "kincal":
        raise ValueError(f"not a kincal command: {command!r}")
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(words[1:])
    if code != 0:
        raise RuntimeError(f"{command!r} exited with code {code}: {err.getvalue().strip()}")
    return out.getvalue()


def show_command(command: str) -> None:
    """Run ``command`` (:func:`run_command`), then print it as at a prompt (``$ kincal …``) with its output."""
    print("$ " + command + "\n" + run_command(command))


def simulated_true_arm(robot, rng: np.random.Generator) -> Robot:
    """The arm as built, for the chapter: realistic DH deviations, an SMR nest 1 mm off,
    seen from a tracker 3 m away and turned 25° (base frame = tracker_T_base)."""
    robot = load_robot(robot)
    base = np.eye(4)
    base[:3, :3] = rpy_to_matrix([0.01, -0.02, 25.0 * DEG])
    base[:3, 3] = [-2800.0, -1200.0, 300.0]
    arm = robot.with_deviations(true_deviations(robot, "realistic", rng), name=robot.name)
    return arm.replace(base=base, smr=robot.smr + rng.normal(scale=1.0, size=3))


def measure_planned_campaign(true_arm: Robot, plan_dir, out_dir, *, noise: str, rng: np.random.Generator,
                             nominal_name: str) -> dict:
    """What the tracker would measure (tracker frame: the true arm's base) at the planned and
    validation poses, written as datasets; returns the paths ``{"identification", "validation"}``."""
    noise_model = parse_noise(noise)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = {}
    for group, name in (("identification", "poses.csv"), ("validation", "validation_poses.csv")):
        joints = read_joints(Path(plan_dir) / name, true_arm)
        true_positions = smr_positions(true_arm, joints)
        measured = noise_model.sample(rng, true_positions, true_arm.base[:3, 3])
        data = Dataset(joints=joints, positions=measured, robot=nominal_name, true_positions=true_positions,
                       metadata={"kind": "simulated", "group": group, "noise": noise_model.describe(),
                                 "poses": str(Path(plan_dir) / name)}, joint_types=true_arm.joint_types)
        paths[group] = write_dataset(data, out / f"{group}.csv")
    return paths


def write_targets(nominal, calibrated, path, *, n: int, rng: np.random.Generator) -> Path:
    """A targets file: ``n`` tool-point positions a nominal program reaches (tracker frame), with
    the program's joints ``q1_deg…``."""
    nominal = load_robot(nominal)
    calibrated = load_robot(calibrated)
    q = random_configurations(nominal, n, rng)
    points = smr_positions(nominal.replace(base=calibrated.base), q)
    header = ["name", "x_mm", "y_mm", "z_mm"] + [f"q{i + 1}_deg" for i in range(nominal.n_joints)]
    write_csv(path, header, ([f"T{k + 1:03d}"] + [float(v) for v in (*points[k], *(q[k] / DEG))]
                             for k in range(n)))
    return Path(path)


def compensation_check(true_arm: Robot, nominal, calibrated, compensated_dir) -> dict:
    """Move the simulated true arm as a nominal controller would (user frame: the calibrated base):
    without compensation at the program's joints, with it at the IK of ``compensated.csv``.
    Returns ``before_mm``, ``after_mm`` (per target) and their RMS and max [mm]."""
    nominal = load_robot(nominal)
    with open(Path(compensated_dir) / "compensated.csv", newline="", encoding="utf-8") as handle:
        rows = [r for r in csv.DictReader(handle) if r["status"] == "ok"]
    n = nominal.n_joints
    targets = np.array([[float(r[a]) for a in ("x_mm", "y_mm", "z_mm")] for r in rows])
    q_program = np.asarray([[float(r[f"q{i + 1}_nominal_deg"]) for i in range(n)] for r in rows]) * DEG
    command = np.array([[float(r[k]) for k in ("x_cmd_mm", "y_cmd_mm", "z_cmd_mm")] for r in rows])
    angles = np.asarray([[float(r[k]) for k in ("rx_cmd_deg", "ry_cmd_deg", "rz_cmd_deg")] for r in rows]) * DEG
    rotation = rpy_to_matrix(angles)
    controller = nominal.replace(base=load_robot(calibrated).base)  # the controller's user frame
    q_sent = solve_ik(controller, command, q_program, target_rotation=rotation).q
    before = np.linalg.norm(smr_positions(true_arm, q_program) - targets, axis=1)
    after = np.linalg.norm(smr_positions(true_arm, q_sent) - targets, axis=1)
    return {"before_mm": before, "after_mm": after, "n": len(rows),
            "rms_before_mm": float(np.sqrt(np.mean(before**2))), "max_before_mm": float(before.max()),
            "rms_after_mm": float(np.sqrt(np.mean(after**2))), "max_after_mm": float(after.max())}


def _read_json(path, what: str) -> dict:
    try:
        return read_json(path, what)
    except FileNotFoundError:
        raise MissingFileError(f"{path}: no such file (the {what} writes it)") from None


def predicted_and_realised(plan_file, result_file) -> dict:
    """Validation RMS [mm] that ``kincal plan`` predicted (``plan.json``) against what ``kincal
    calibrate --validate`` realised (``result.json``), against truth and measurements, labelled
    for the chapter's table."""
    plan = _read_json(plan_file, "kincal plan command")["predicted_validation_error_mm"]
    validation = _read_json(result_file, "kincal calibrate command")["position_errors_mm"]["validation"]
    return {
        "predicted by kincal plan (vs truth)": plan["rms_vs_truth_mm"],
        "realised, vs true positions (simulation only)": validation["calibrated"]["truth"]["rms"],
        "predicted by kincal plan (vs measured)": plan["rms_vs_measured_mm"],
        "realised, vs measured positions": validation["calibrated"]["measured"]["rms"],
        "nominal arm in the registered frame, vs measured": validation["registered"]["measured"]["rms"],
    }


def compensation_table(check: dict, result_file) -> dict:
    """``{"RMS [mm]": {...}, "max [mm]": {...}}`` without and with compensation (:func:`compensation_check`)
    and the noise floor of ``result.json`` (an RMS: no max), the columns of a table."""
    floor = _read_json(result_file, "kincal calibrate command")["noise_floor"]["rms_vs_truth_mm"]
    return {
        "RMS [mm]": {"without compensation": check["rms_before_mm"], "with compensation": check["rms_after_mm"],
                     "calibration noise floor (vs truth)": floor},
        "max [mm]": {"without compensation": check["max_before_mm"], "with compensation": check["max_after_mm"],
                     "calibration noise floor (vs truth)": None},
    }
