"""The real-arm chapter's computations (kincal.experiments.real_arm): the validator and the residual analysis."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from kincal.experiments import real_arm as ra
from kincal.model.dataset import Dataset
from kincal.model.kinematics import smr_positions
from kincal.formats.robots import load_robot


def test_validator_accepts_the_notebook_defaults_and_names_bad_parameters():
    params = ra.check_parameters()
    assert params["pose_counts"] == sorted(params["pose_counts"]) and "lm" in params["methods"]
    for bad, needle in [({"seed": -1}, "seed"), ({"repeats": 0}, "repeats"), ({"methods": ["lm", "lm"]}, "methods"),
                        ({"methods": ["ekf"]}, "'lm'"), ({"methods": ["lm", "magic"]}, "methods"),
                        ({"pose_counts": [5]}, "pose_counts"), ({"data_dir": "/nonexistent"}, "data_dir"),
                        ({"n_identification": 10}, "n_identification"), ({"knn_neighbours": 1.5}, "knn")]:
        with pytest.raises(ValueError, match=needle):
            ra.check_parameters(**bad)


def _fake_arm_and_poses(residual_fn, m=1500, seed=0):
    rng = np.random.default_rng(seed)
    robot = load_robot("ur10")
    q = rng.uniform(-np.pi, np.pi, (m, 6))
    temperature = np.linspace(21.0, 22.0, m) + rng.normal(0, 0.05, m)
    residual = residual_fn(q, temperature, rng)
    data = Dataset(joints=q, positions=smr_positions(robot, q) + residual, robot=robot.name,
                   position_std=np.full((m, 3), 0.01), temperature=temperature)
    return SimpleNamespace(calibrated=robot, start_robot=robot, full_pose=None), data


def test_residual_structure_finds_what_is_there_and_nothing_else():
    noise = lambda q, t, rng: rng.normal(0, 0.3, (len(q), 3))  # noqa: E731
    arm, data = _fake_arm_and_poses(noise)
    s = ra.residual_structure(arm, data)
    assert abs(s["joint_space"]) < 0.15 and abs(s["time_order"]) < 0.1 and abs(s["temperature"]) < 0.02
    assert s["noise_share"] == pytest.approx(0.01**2 / 0.3**2, rel=0.1)
    smooth = lambda q, t, rng: 0.5 * np.stack([np.sin(q[:, 1]), np.cos(q[:, 2]), np.sin(q[:, 1] + q[:, 2])], -1) \
        + rng.normal(0, 0.05, (len(q), 3))  # noqa: E731
    arm, data = _fake_arm_and_poses(smooth)
    assert ra.residual_structure(arm, data)["joint_space"] > 0.5
    thermal = lambda q, t, rng: np.outer(t - t.mean(), [1.0, -0.5, 0.2]) + rng.normal(0, 0.02, (len(q), 3))  # noqa: E731
    arm, data = _fake_arm_and_poses(thermal)
    s = ra.residual_structure(arm, data)
    assert s["temperature"] > 0.8 and s["time_order"] > 0.5  # temperature rises with time here
    assert s["lag1_autocorrelation"] > 0.5


def test_full_pose_numbers_reads_the_full_pose_record():
    full_pose = {"identifiable_only_with_orientations": ["theta6", "tool_rz"],
                 "variance_components": {"tau_position_mm": 0.03, "tau_orientation_deg": 0.01},
                 "median_point_std": {"position_mm": 0.02}}
    assert ra.full_pose_numbers(full_pose) == {"gained": "`theta6`, `tool_rz`", "tau_p": 0.03, "tau_o": 0.01,
                                               "median_sp": 0.02}
    full_pose["identifiable_only_with_orientations"] = []
    assert ra.full_pose_numbers(full_pose)["gained"] == "none"


def test_full_pose_rows_picks_the_two_lm_rows_in_order():
    def row(model, mean):
        return {"model": model, "validation mean [mm]": mean, "validation RMS [mm]": 2 * mean,
                "validation max [mm]": 3 * mean, "orientation mean [deg]": 0.1, "orientation RMS [deg]": 0.2,
                "identification RMS [mm]": 9.0, "time [s]": 1.0}
    rows = [row("lse", 1.0), row("lm, full pose", 0.4), row("lm", 0.5)]
    out = ra.full_pose_rows(rows)
    assert [r["model"] for r in out] == ["lm", "lm, full pose"]
    assert all(tuple(r) == ra.FULL_POSE_COLUMNS for r in out) and out[1]["validation max [mm]"] == pytest.approx(1.2)
    with pytest.raises(KeyError, match="'lm, full pose'"):
        ra.full_pose_rows(rows[2:])


def test_compliance_numbers_and_table():
    compliance = {"rigid_mean": 0.5, "rigid_rms": 0.6, "compliant_mean": 0.3, "compliant_rms": 0.35,
                  "rigid_orient": 0.02, "compliant_orient": 0.015, "k": {"q2": 1e-3, "q3": 2e-4},
                  "k_std": {"q2": 1e-4, "q3": 1e-4}, "z_scores": {"q2": 10.0, "q3": 2.0},
                  "max_deflection_deg": {"q2": 0.05, "q3": 0.01}}
    assert ra.compliance_numbers(compliance) == {"rigid_mean": 0.5, "compliant_mean": 0.3, "rigid_orient": 0.02,
                                                 "compliant_orient": 0.015, "k2": 1e-3, "k2_z": 10.0, "k3_z": 2.0,
                                                 "deflection2": 0.05}
    table = ra.compliance_table(compliance)
    assert table == {"rigid": {"validation mean [mm]": 0.5, "validation RMS [mm]": 0.6, "orientation mean [deg]": 0.02},
                     "with compliance": {"validation mean [mm]": 0.3, "validation RMS [mm]": 0.35,
                                         "orientation mean [deg]": 0.015}}
