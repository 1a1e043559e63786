"""The real-arm chapter: a UR10 measured by a laser tracker (Landgraf et al., 2021).

What ``notebooks/07_ur10_real_arm.ipynb`` computes, as short functions on the shipped data
(``data/real/ur10-landgraf2021/converted``, see its ``PROVENANCE.md``), every calibration through
the own-arm workflow (:func:`kincal.arm.workflow.calibrate_arm`).  Units: mm, rad (deg in
tables where said).  Every function takes the seed it uses.
"""

from __future__ import annotations

import math
import time
import warnings
from pathlib import Path

import numpy as np

from kincal.analysis.metrics import delta_e, error_statistics
from kincal.arm.workflow import calibrate_arm
from kincal.errors import check_integer
from kincal.formats.dataset import DatasetWarning, read_dataset
from kincal.model.dataset import Dataset
from kincal.io.output import repository_root
from kincal.model.compliance import actual_joints
from kincal.model.kinematics import smr_positions
from kincal.model.orientation import angle_between
from kincal.model.transforms import invert_transform
from kincal.particles import ParticleCollapseWarning
from kincal.units import DEG

__all__ = ["FULL_POSE_COLUMNS", "SERIES_FILES", "check_parameters", "compliance_numbers", "compliance_table",
           "error_vs_poses", "full_pose_numbers", "full_pose_rows", "load_series", "method_table",
           "residual_structure", "split", "transfer_table"]

#: Converted file of each series.
SERIES_FILES = {"A": "measurements_grid.csv", "C": "measurements_random_poses.csv", "D": "measurements_iso_cubes.csv"}

#: The dataset README's plain geometric figure on series C (200 random poses): mean/RMS/max [mm].
README_FIGURE_MM = {"mean": 0.45, "rms": 0.50, "max": 1.7}

_METHODS = ("lse", "lm", "ekf", "iekf", "ukf", "ekf-memoir", "pf-memoir", "ekf+pf", "smc")
MEMOIR_METHODS = ("ekf-memoir", "pf-memoir", "ekf+pf")


def check_parameters(seed=0, n_identification=200, data_dir="../data/real/ur10-landgraf2021/converted",
                     methods=("lse", "lm", "ekf", "ukf", "ekf-memoir", "pf-memoir", "ekf+pf"),
                     pose_counts=(30, 50, 100, 200, 400, 800), repeats=3, transfer_poses=30,
                     knn_neighbours=10) -> dict:
    """Validate the parameters of ``notebooks/07_ur10_real_arm`` (a ValueError names the one at fault)."""
    out = {"seed": check_integer("seed", seed, 0)}
    out["n_identification"] = check_integer("n_identification", n_identification, 20, 2000)
    # Relative to where the notebook runs (notebooks/) or to the current folder.
    checkout = repository_root()
    folders = [] if not isinstance(data_dir, str) else [Path(data_dir)] + (
        [checkout / "notebooks" / data_dir] if checkout else [])
    if not any(all((folder / f).exists() for f in SERIES_FILES.values()) for folder in folders):
        raise ValueError(f"data_dir {data_dir!r} must hold the converted UR10 series "
                         f"({', '.join(SERIES_FILES.values())}); run the command of PROVENANCE.md")
    out["data_dir"] = data_dir
    methods = list(methods)
    unknown = [m for m in methods if m not in _METHODS]
    if unknown or not methods or len(set(methods)) != len(methods):
        raise ValueError(f"methods must be distinct names from {', '.join(_METHODS)}, got {methods!r}")
    if "lm" not in methods:
        raise ValueError("methods must include 'lm' (the reference of every other table)")
    out["methods"] = methods
    counts = list(pose_counts)
    if not counts or any(isinstance(c, bool) or not isinstance(c, int) or not 20 <= c <= 2000 for c in counts):
        raise ValueError(f"pose_counts must be integers in [20, 2000], got {pose_counts!r}")
    out["pose_counts"] = sorted(set(counts))
    out["repeats"] = check_integer("repeats", repeats, 1, 50)
    out["transfer_poses"] = check_integer("transfer_poses", transfer_poses, 10, 500)
    out["knn_neighbours"] = check_integer("knn_neighbours", knn_neighbours, 1, 200)
    return out


def load_series(data_dir) -> dict[str, Dataset]:
    """The three converted series ``{"A", "C", "D"}`` (joint-limit warnings silenced: none apply)."""
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=r".*joint values outside the limits", category=DatasetWarning)
        return {name: read_dataset(Path(data_dir) / file, "ur10") for name, file in SERIES_FILES.items()}


def split(data: Dataset, n_identification: int, seed: int) -> tuple[Dataset, Dataset]:
    """A seeded random split: ``n_identification`` poses, and all the others (both in measurement order)."""
    if not 0 < n_identification < data.n_poses:
        raise ValueError(f"n_identification must be between 1 and {data.n_poses - 1}, got {n_identification}")
    order = np.random.default_rng(seed).permutation(data.n_poses)
    return data.subset(np.sort(order[:n_identification])), data.subset(np.sort(order[n_identification:]))


def _validation(arm) -> dict:
    """Δe statistics [mm] of the calibrated arm on its validation set."""
    return arm.errors["validation"]["calibrated"]["measured"]


def _mm(stats) -> dict:
    return {"mean_mm": stats["mean"], "rms_mm": stats["rms"], "max_mm": stats["max"]}


def _row(label, arm, elapsed, **extra) -> dict:
    val = _validation(arm)
    ident = arm.errors["identification"]["calibrated"]["measured"]
    row = {"model": label, "validation mean [mm]": val["mean"], "validation RMS [mm]": val["rms"],
           "validation max [mm]": val["max"], "identification RMS [mm]": ident["rms"]}
    if arm.orientation_errors and "validation" in arm.orientation_errors:
        o = arm.orientation_errors["validation"]["calibrated"]
        row.update({"orientation mean [deg]": o["mean"], "orientation RMS [deg]": o["rms"]})
    row.update(extra)
    row["time [s]"] = elapsed
    return row


def _run(robot, ident, valid, **kwargs):
    start = time.perf_counter()
    with warnings.catch_warnings():
        # the memoir's PF warns that its cloud collapses; the table shows it
        warnings.filterwarnings("ignore", message="particle cloud collapsed", category=ParticleCollapseWarning)
        arm = calibrate_arm(robot, ident, validation=valid, **kwargs)
    return arm, time.perf_counter() - start


def method_table(ident: Dataset, valid: Dataset, methods, *, seed: int = 0) -> list[dict]:
    """Every method on one split, positions only, groups base, tool and DH (the memoir's methods as published).

    Also two references: the nominal arm with only the base frame and probe fitted (``lm``), and
    ``lm`` on positions and orientations.  Rows: :func:`_row` fields plus ``memoir`` (bool).
    """
    rows = []
    arm, elapsed = _run("ur10", ident, valid, method="lm", identify="base,tool", orientation="off")
    rows.append(_row("nominal DH, base + probe fitted (lm)", arm, elapsed, memoir=False))
    for method in methods:
        arm, elapsed = _run("ur10", ident, valid, method=method, identify="base,tool,dh", orientation="off",
                            rng=np.random.default_rng(seed))
        rows.append(_row(method, arm, elapsed, memoir=method in MEMOIR_METHODS))
    arm, elapsed = _run("ur10", ident, valid, method="lm", identify="base,tool,dh", orientation="on")
    rows.append(_row("lm, full pose", arm, elapsed, memoir=False))
    return rows


def error_vs_poses(data: Dataset, pose_counts, repeats: int, seed: int) -> list[dict]:
    """Validation error against the number of identification poses, positions only and full pose.

    For each count and repeat ``r`` the split is :func:`split` with seed ``seed + r``; the
    validation set is every other pose of the series.
    """
    rows = []
    for n in pose_counts:
        for r in range(repeats):
            ident, valid = split(data, n, seed + r)
            for mode in ("off", "on"):
                arm, _ = _run("ur10", ident, valid, method="lm", identify="base,tool,dh", orientation=mode)
                rows.append({"poses": n, "repeat": r, "data": "positions only" if mode == "off" else "full pose",
                             "mean_mm": _validation(arm)["mean"], "rms_mm": _validation(arm)["rms"],
                             "orientation_mean_deg": arm.orientation_errors["validation"]["calibrated"]["mean"]})
    return rows


def transfer_table(series: dict, n_identification: int, transfer_poses: int, seed: int) -> list[dict]:
    """Calibrations (``lm``, positions only) carried between series: own calibration, as calibrated
    (one tracker frame assumed), and with the base re-fitted on ``transfer_poses`` target poses;
    validation mean/RMS/max [mm]."""
    rows = []
    own = {}
    for name in ("A", "C", "D"):
        ident, valid = split(series[name], n_identification, seed)
        arm, _ = _run("ur10", ident, valid, method="lm", identify="base,tool,dh", orientation="off")
        own[name] = arm
        rows.append({"calibrated on": f"{name} ({n_identification} poses)", "evaluated on": f"{name} (other poses)",
                     "how": "own calibration", **_mm(_validation(arm)), "probe z [mm]": float(arm.smr["calibrated_mm"][2])})
    # A and D are said to share a tracker placement: try the calibrated arm as it is.
    for source, target in (("A", "D"), ("D", "A")):
        robot = own[source].calibrated
        stats = error_statistics(delta_e(smr_positions(robot, series[target].joints), series[target].positions))
        gap = invert_transform(own[source].calibrated.base) @ own[target].calibrated.base
        rows.append({"calibrated on": f"{source} ({n_identification} poses)", "evaluated on": f"{target} (all poses)",
                     "how": "as calibrated (one tracker frame assumed)", **_mm(stats),
                     "base gap [mm]": float(np.linalg.norm(gap[:3, 3])),
                     "base gap [deg]": float(angle_between(gap[:3, :3], np.eye(3)) / DEG)})
    # Another frame: only the base frame is re-fitted, on a few poses of the target series.
    for source, target in (("A", "D"), ("D", "A"), ("C", "A"), ("C", "D"), ("A", "C"), ("D", "C")):
        fit, rest = split(series[target], transfer_poses, seed)
        arm, _ = _run(own[source].calibrated.replace(base=np.eye(4)), fit, rest, method="lm", identify="base",
                      orientation="off")
        rows.append({"calibrated on": f"{source} ({n_identification} poses)", "evaluated on": f"{target} (other poses)",
                     "how": f"base re-fitted on {transfer_poses} poses", **_mm(_validation(arm))})
    return rows


def _explained(residual: np.ndarray, predicted: np.ndarray) -> float:
    """Fraction of the residual's variance (pooled over x, y, z) that ``predicted`` explains, 1 − SS_res/SS_tot."""
    centred = residual - residual.mean(axis=0)
    return float(1.0 - np.sum((residual - predicted) ** 2) / np.sum(centred**2))


def residual_structure(arm, valid: Dataset, *, neighbours: int = 10, window: int = 25) -> dict:
    """What the calibrated arm's validation residual is made of.

    Parameters
    ----------
    arm : ArmCalibration
        With ``valid`` as its validation set.
    valid : Dataset
        The validation poses, in measurement order (row order is time order).
    neighbours, window : int
        k of the leave-one-out k-NN in joint space; width of the leave-one-out moving average.

    Returns
    -------
    dict
        ``residual_rms_mm``, ``noise_share`` (tracker variance over residual variance), the
        fraction of the residual variance explained out of sample by ``temperature`` (linear),
        ``time_order`` (moving average) and ``joint_space`` (k-NN on cos q, sin q);
        ``lag1_autocorrelation``, ``temperature_range_degC``.
    """
    joints = actual_joints(arm.calibrated, valid.joints)
    residual = valid.positions - smr_positions(arm.calibrated, joints)  # (M, 3) [mm]
    m = residual.shape[0]
    centred = residual - residual.mean(axis=0)
    out = {"n_poses": m, "residual_rms_mm": float(np.sqrt(np.mean(centred**2)))}
    if valid.position_std is not None:
        out["noise_share"] = float(np.mean(valid.position_std**2) / np.mean(centred**2))
        out["median_point_std_mm"] = float(np.median(valid.position_std))
    # Temperature: leave-one-out linear regression (closed form with the hat matrix).
    if valid.temperature is not None and np.ptp(valid.temperature) > 0:
        X = np.column_stack([np.ones(m), valid.temperature - valid.temperature.mean()])
        H = X @ np.linalg.solve(X.T @ X, X.T)
        fitted = H @ residual
        loo = residual - (residual - fitted) / (1.0 - np.diag(H))[:, None]
        out["temperature"] = _explained(residual, loo)
        out["temperature_range_degC"] = [float(valid.temperature.min()), float(valid.temperature.max())]
    # Time order: moving average of the neighbours in measurement order, the pose itself left out.
    kernel = np.ones(window)
    kernel[window // 2] = 0.0
    sums = np.stack([np.convolve(residual[:, k], kernel, mode="same") for k in range(3)], -1)
    counts = np.convolve(np.ones(m), kernel, mode="same")[:, None]
    out["time_order"] = _explained(residual, sums / counts)
    out["lag1_autocorrelation"] = float(np.sum(centred[1:] * centred[:-1]) / np.sum(centred**2))
    # Joint space: k nearest neighbours on (cos q, sin q), the pose itself left out.
    features = np.concatenate([np.cos(valid.joints), np.sin(valid.joints)], axis=1)
    sq = np.sum(features**2, axis=1)
    distances = sq[:, None] + sq[None, :] - 2.0 * features @ features.T
    np.fill_diagonal(distances, np.inf)
    nearest = np.argpartition(distances, neighbours, axis=1)[:, :neighbours]
    out["joint_space"] = _explained(residual, residual[nearest].mean(axis=1))
    out["neighbours"] = int(neighbours)
    out["window"] = int(window)
    return out


def summary_numbers(method_rows, pose_rows, transfer_rows, structure, compliance) -> dict:
    """Numbers for the chapter's prose (glued): the plain figure, full pose, structure, compliance."""
    by = {r["model"]: r for r in method_rows}
    lm, fp = by["lm"], by["lm, full pose"]
    out = {
        "lm_mean": lm["validation mean [mm]"], "lm_rms": lm["validation RMS [mm]"], "lm_max": lm["validation max [mm]"],
        "nominal_mean": by["nominal DH, base + probe fitted (lm)"]["validation mean [mm]"],
        "fp_mean": fp["validation mean [mm]"], "fp_rms": fp["validation RMS [mm]"],
        "lm_orient": lm["orientation mean [deg]"], "fp_orient": fp["orientation mean [deg]"],
        "readme_ratio": lm["validation mean [mm]"] / README_FIGURE_MM["mean"],
    }
    memoir = [r for r in method_rows if r.get("memoir")]
    out["memoir_worst"] = max(r["validation mean [mm]"] for r in memoir) if memoir else float("nan")
    out["struct_joint"] = structure["joint_space"]
    out["struct_time"] = structure["time_order"]
    out["struct_temp"] = structure.get("temperature", float("nan"))
    out["noise_share"] = structure.get("noise_share", float("nan"))
    out["compliance_gain_mm"] = compliance["rigid_mean"] - compliance["compliant_mean"]
    out["compliance_rel"] = out["compliance_gain_mm"] / compliance["rigid_mean"]
    ratios = ", ".join(f"`{r['model']}` {r['validation mean [mm]'] / lm['validation mean [mm]']:.3g}×" for r in memoir)
    out["memoir_verdict"] = (f"their validation mean errors are {ratios} that of `lm`" if memoir
                             else "(none requested)")
    out["residual_ratio"] = lm["identification RMS [mm]"] / math.sqrt(3) / 0.01
    own = {r["calibrated on"][0]: r for r in transfer_rows if r["how"] == "own calibration"}
    for name, row in own.items():
        out[f"probe_z_{name}"] = row["probe z [mm]"]
    as_is = [r for r in transfer_rows if r["how"].startswith("as calibrated")]
    out["asis_min_mean"] = min(r["mean_mm"] for r in as_is) if as_is else float("nan")
    out["asis_gap_mm"] = min(r["base gap [mm]"] for r in as_is) if as_is else float("nan")
    out["asis_gap_deg"] = min(r["base gap [deg]"] for r in as_is) if as_is else float("nan")
    out["structure_verdict"] = (
        "part of the residual is a smooth function of the configuration that the geometric model does not "
        "represent (joint-angle errors of the gearboxes and encoders, link and joint deflection), the rest "
        "behaves like noise" if structure["joint_space"] > 0.05 else
        "the residual shows no structure in joint space either: it behaves like noise")
    rel = out["compliance_rel"]
    out["compliance_verdict"] = (
        "it helps, but by less than 2 % of the error: gravity compliance of this simple form is not what the "
        "residual is made of" if 0 <= rel < 0.02 else
        ("it makes the validation error worse: the extra parameters fit noise" if rel < 0 else
         "it helps by more than 2 % of the error"))
    big = max(r["poses"] for r in pose_rows)
    out["largest_count"] = big
    out["largest_mean"] = float(np.mean([r["mean_mm"] for r in pose_rows
                                         if r["poses"] == big and r["data"] == "positions only"]))
    return {k: (float(v) if isinstance(v, (float, np.floating)) else v) for k, v in out.items()}


def compliance_comparison(ident: Dataset, valid: Dataset) -> dict:
    """``lm`` full pose with and without the compliance group (joints 2 and 3) on one split."""
    rigid, _ = _run("ur10", ident, valid, method="lm", identify="base,tool,dh", orientation="on")
    compliant, _ = _run("ur10", ident, valid, method="lm", identify="base,tool,dh,compliance", orientation="on")
    r, c = _validation(rigid), _validation(compliant)
    info = compliant.full_pose["compliance"]
    return {
        "rigid_mean": r["mean"], "rigid_rms": r["rms"], "compliant_mean": c["mean"], "compliant_rms": c["rms"],
        "rigid_orient": rigid.orientation_errors["validation"]["calibrated"]["mean"],
        "compliant_orient": compliant.orientation_errors["validation"]["calibrated"]["mean"],
        "k": info["k_rad_per_m"], "k_std": info["k_std_rad_per_m"], "max_deflection_deg": info["max_deflection_deg"],
        "z_scores": {j: info["k_rad_per_m"][j] / info["k_std_rad_per_m"][j] for j in info["k_rad_per_m"]},
        "arm": compliant,
    }


def full_pose_numbers(full_pose: dict) -> dict:
    """From ``arm.full_pose`` (``orientation="on"``): ``"gained"`` (Markdown list of the parameters
    identifiable only with orientations, or ``"none"``), the variance components ``"tau_p"`` [mm],
    ``"tau_o"`` [deg] and the median per-point position σ ``"median_sp"`` [mm]."""
    return {"gained": ", ".join(f"`{n}`" for n in full_pose["identifiable_only_with_orientations"]) or "none",
            "tau_p": full_pose["variance_components"]["tau_position_mm"],
            "tau_o": full_pose["variance_components"]["tau_orientation_deg"],
            "median_sp": full_pose["median_point_std"]["position_mm"]}


#: Columns of the chapter's positions-only versus full-pose table.
FULL_POSE_COLUMNS = ("model", "validation mean [mm]", "validation RMS [mm]", "validation max [mm]",
                     "orientation mean [deg]", "orientation RMS [deg]")


def full_pose_rows(method_rows) -> list[dict]:
    """The ``"lm"`` and ``"lm, full pose"`` rows of :func:`method_table` in ``FULL_POSE_COLUMNS``
    (mm, deg); KeyError if one is missing."""
    by = {r["model"]: r for r in method_rows}
    missing = [m for m in ("lm", "lm, full pose") if m not in by]
    if missing:
        raise KeyError(f"method_rows has no row {', '.join(map(repr, missing))} (models: {', '.join(by)})")
    return [{k: by[m][k] for k in FULL_POSE_COLUMNS} for m in ("lm", "lm, full pose")]


def compliance_numbers(compliance: dict) -> dict:
    """From :func:`compliance_comparison`: the mean errors [mm, deg], joint 2's ``"k2"`` [rad/m] and
    largest ``"deflection2"`` [deg], and the z-scores ``"k2_z"``, ``"k3_z"`` (k / σ_k)."""
    out = {k: compliance[k] for k in ("rigid_mean", "compliant_mean", "rigid_orient", "compliant_orient")}
    out.update({"k2": compliance["k"]["q2"], "k2_z": compliance["z_scores"]["q2"],
                "k3_z": compliance["z_scores"]["q3"], "deflection2": compliance["max_deflection_deg"]["q2"]})
    return out


def compliance_table(compliance: dict) -> dict:
    """``{"rigid": {...}, "with compliance": {...}}`` validation mean and RMS [mm] and orientation
    mean [deg] of :func:`compliance_comparison`: the columns of a table."""
    rows = ("validation mean [mm]", "validation RMS [mm]", "orientation mean [deg]")
    return {"rigid": dict(zip(rows, (compliance["rigid_mean"], compliance["rigid_rms"], compliance["rigid_orient"]))),
            "with compliance": dict(zip(rows, (compliance["compliant_mean"], compliance["compliant_rms"],
                                               compliance["compliant_orient"])))}
