"""Truth presets and simulate_campaign (kincal.simulation.truth, .campaign)."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest

from kincal.model.kinematics import smr_positions
from kincal.formats.robots import rs10n
from kincal.simulation import simulate_campaign, true_deviations
from kincal.simulation.configurations import check_configurations, default_workcell
from kincal.simulation.truth import REALISTIC_SIGMA, memoir_deviations

DATA = Path(__file__).resolve().parents[1] / "src" / "kincal" / "data" / "memoir"


def test_memoir_truth_is_table3_ekf_pf_column():
    robot = rs10n()
    with open(DATA / "table3.csv", newline="") as handle:
        rows = list(csv.DictReader(handle))
    truth = memoir_deviations(robot)
    for row in rows:
        i = int(row["joint"])
        assert truth[f"alpha{i - 1}"] == float(row["ekf_pf_dalpha_rad"])
        assert truth[f"a{i - 1}"] == float(row["ekf_pf_da_mm"])
        assert truth[f"d{i}"] == float(row["ekf_pf_dd_mm"])
        assert truth[f"theta{i}"] == float(row["ekf_pf_dtheta_rad"])
    x = true_deviations(robot, "memoir")
    assert robot.deviations_to_dict(x) == truth


def test_table2_matches_the_built_in_rs10n():
    robot = rs10n()
    with open(DATA / "table2.csv", newline="", encoding="utf-8") as handle:
        rows = list(csv.DictReader(handle))
    table = np.array([[float(r["alpha_i-1_deg"]), float(r["a_i-1_mm"]), float(r["d_i_mm"])] for r in rows])
    assert np.allclose(np.radians(table[:, 0]), robot.dh[:, 0], atol=1e-15)
    assert np.array_equal(table[:, 1:], robot.dh[:, 1:3])


def test_memoir_truth_needs_a_six_joint_modified_arm():
    robot = rs10n()
    three = robot.replace(dh=robot.dh[:3], joint_types="RRR", joint_limits=robot.joint_limits[:3])
    with pytest.raises(ValueError, match="6 joints, modified DH"):
        true_deviations(three, "memoir")


def test_realistic_truth_has_the_stated_sizes():
    robot = rs10n()
    draws = np.stack([true_deviations(robot, "realistic", np.random.default_rng(s)) for s in range(400)])
    n = robot.n_joints
    for k, key in enumerate(("alpha", "a", "d", "theta")):
        block = draws[:, k * n : (k + 1) * n].reshape(-1)
        sigma = REALISTIC_SIGMA[key]
        tol = 5 * sigma * np.sqrt(2 / block.size)  # sd of the sample std ~ sigma / sqrt(2 N)
        assert abs(block.std() - sigma) <= tol
        assert abs(block.mean()) <= 5 * sigma / np.sqrt(block.size)


def test_realistic_truth_needs_rng():
    with pytest.raises(ValueError, match="pass rng"):
        true_deviations(rs10n(), "realistic")


def test_none_truth_and_unknown_preset():
    assert not true_deviations(rs10n(), "none").any()
    with pytest.raises(ValueError, match="unknown truth preset 'true'"):
        true_deviations(rs10n(), "true")


def test_campaign_contents():
    robot = rs10n()
    ident, valid = simulate_campaign(robot, n_identification=30, n_validation=20, rng=3)
    assert (ident.n_poses, valid.n_poses) == (30, 20)
    x = true_deviations(robot, "memoir")
    for data, group in ((ident, "identification"), (valid, "validation")):
        assert np.array_equal(data.true_positions, smr_positions(robot, data.joints, x))
        assert check_configurations(robot, data.joints, default_workcell(robot), "large")["valid"].all()
        assert data.metadata["group"] == group and data.metadata["seed"] == 3
        assert data.truth["deviations"] == memoir_deviations(robot)
        assert data.metadata["noise"]["spec"] == "gaussian:0.01"
    # Measured minus true is the noise: about 0.01 mm, nowhere near the mm-size model error.
    noise = np.concatenate([ident.positions - ident.true_positions, valid.positions - valid.true_positions])
    assert 0.005 < noise.std() < 0.02


def test_campaign_is_reproducible_and_streams_are_independent():
    robot = rs10n()
    a_id, a_val = simulate_campaign(robot, n_identification=15, n_validation=10, rng=4)
    b_id, b_val = simulate_campaign(robot, n_identification=15, n_validation=10, rng=4)
    assert np.array_equal(a_id.positions, b_id.positions) and np.array_equal(a_val.joints, b_val.joints)
    # Another noise model: same configurations and truth, new measurements.
    c_id, _ = simulate_campaign(robot, n_identification=15, n_validation=10, noise="laplace:0.01", rng=4)
    assert np.array_equal(c_id.joints, a_id.joints) and np.array_equal(c_id.true_positions, a_id.true_positions)
    assert not np.array_equal(c_id.positions, a_id.positions)
    # More validation poses: the identification group is unchanged.
    d_id, d_val = simulate_campaign(robot, n_identification=15, n_validation=25, rng=4)
    assert np.array_equal(d_id.positions, a_id.positions)
    assert np.array_equal(d_val.joints[:10], a_val.joints)


def test_campaign_accepts_a_generator_and_custom_tracker():
    ident, _ = simulate_campaign("rs10n", truth="none", n_identification=10, n_validation=8,
                                 tracker_position=[2500.0, 800.0, 300.0], rng=np.random.default_rng(5))
    assert ident.metadata["seed"] is None
    assert ident.metadata["tracker_position_mm"] == [2500.0, 800.0, 300.0]
    assert not any(ident.truth["deviations"].values())


def test_campaign_rejects_bad_counts():
    with pytest.raises(ValueError, match="n_identification must be a non-negative integer"):
        simulate_campaign("rs10n", n_identification=-1, rng=0)
