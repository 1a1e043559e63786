"""The fitted model is the written model: ``validate`` of a run's robot file equals the run's own
validation; the frame check (frame-mismatch) and the validation-error alarm."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest

from kincal.arm.workflow import calibrate_arm, validate_arm
from kincal.cli import main
from kincal.model.compliance import actual_joints
from kincal.formats.dataset import write_dataset
from kincal.formats.robots import load_robot
from kincal.formats.robot_file import read_robot_file, robot_to_toml

sys.path.insert(0, str(Path(__file__).parent))
from test_workflow import tracker_campaign

#: A compliant truth for the simulated campaigns [rad/m] (deflections of a few hundredths of a degree).
TRUE_COMPLIANCE = {2: 4e-4, 3: 2e-4}


@pytest.fixture(scope="module")
def campaign():
    nominal, _, ident, valid = tracker_campaign("ur5", seed=7, n_identification=60, n_validation=40)
    return nominal, ident, valid


def _afresh(robot, tmp_path, name):
    path = tmp_path / f"{name}.toml"
    path.write_text(robot_to_toml(robot), encoding="utf-8")  # exactly what calibrate writes as robot.toml
    return read_robot_file(path)


@pytest.mark.parametrize("groups", ["base", "base,tool", "base,dh", "base,tool,dh", "tool,dh", "dh",
                                    "base,tool,dh,compliance", "dh,compliance"])
def test_validation_of_the_written_robot_equals_the_runs_own(campaign, tmp_path, groups):
    nominal, ident, valid = campaign
    if "base" not in groups:  # without base the robot file's base frame is trusted: give it the true one
        nominal = nominal.replace(base=tracker_campaign("ur5", seed=7)[1].base)
    arm = calibrate_arm(nominal, ident, validation=valid, identify=groups)
    saved = _afresh(arm.calibrated, tmp_path, groups.replace(",", "-"))
    assert saved.compliance.keys() == ({2, 3} if "compliance" in groups else set())
    check = validate_arm(saved, valid)
    own, fresh = arm.errors["validation"]["calibrated"], check.errors["validation"]["calibrated"]
    for reference in ("measured", "truth"):
        for stat in ("mean", "rms", "max"):
            assert fresh[reference][stat] == pytest.approx(own[reference][stat], rel=1e-10, abs=1e-12), (reference, stat)
    np.testing.assert_allclose(check.delta_e["validation"]["calibrated"], arm.delta_e["validation"]["calibrated"],
                               rtol=1e-10, atol=1e-12)


def test_a_compliant_truth_is_identified_written_and_simulated_back(tmp_path):
    nominal, true_arm, _, _ = tracker_campaign("ur5", seed=3)
    truth = true_arm.replace(compliance=TRUE_COMPLIANCE)
    from kincal.simulation import simulate_campaign

    ident, valid = simulate_campaign(truth, truth="realistic", n_identification=80, n_validation=40,
                                     tracker_position=[0.0, 0.0, 0.0], rng=3)
    # the simulation applied the compliance: its true positions are those of the deflected joints
    rigid = simulate_campaign(truth.replace(compliance={}), truth="realistic", n_identification=80, n_validation=40,
                              tracker_position=[0.0, 0.0, 0.0], rng=3)[0]
    assert np.abs(ident.true_positions - rigid.true_positions).max() > 0.05
    arm = calibrate_arm(nominal, ident, validation=valid, identify="base,tool,dh,compliance")
    k = arm.calibrated.compliance
    for j, value in TRUE_COMPLIANCE.items():
        assert k[j] == pytest.approx(value, rel=0.2)
    saved = _afresh(arm.calibrated, tmp_path, "compliant")
    assert validate_arm(saved, valid).errors["validation"]["calibrated"]["truth"]["rms"] < 0.05
    # the same file, read without its compliance, predicts worse: the compliance is what was fitted
    rigid_saved = saved.replace(compliance={})
    assert validate_arm(rigid_saved, valid).errors["validation"]["calibrated"]["truth"]["rms"] > \
        2 * validate_arm(saved, valid).errors["validation"]["calibrated"]["truth"]["rms"]


def test_actual_joints_moves_only_the_compliant_joints():
    robot = load_robot("ur10").replace(compliance={2: 1e-3})
    q = np.random.default_rng(0).uniform(-2, 2, size=(20, 6))
    reached = actual_joints(robot, q)
    np.testing.assert_array_equal(np.delete(reached, 1, axis=1), np.delete(q, 1, axis=1))
    assert np.abs(reached[:, 1] - q[:, 1]).max() > 1e-4
    np.testing.assert_array_equal(actual_joints(robot, q[0]), reached[0])  # a single pose is a batch of one
    np.testing.assert_array_equal(actual_joints(load_robot("ur10"), q), q)
    # re-fitting the base frame changes no lever: the deflection is the arm's own
    moved = robot.replace(base=tracker_campaign("ur5", seed=1)[1].base)
    np.testing.assert_allclose(actual_joints(moved, q), reached, rtol=0, atol=1e-12)


def test_base_refit_recovers_another_placement(campaign):
    nominal, ident, valid = campaign
    arm = calibrate_arm(nominal, ident, validation=valid)
    moved = np.eye(4)
    moved[:3, :3] = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    moved[:3, 3] = [100.0, -2000.0, 50.0]
    elsewhere = valid.replace(positions=valid.positions @ moved[:3, :3].T + moved[:3, 3])
    check = validate_arm(arm.calibrated, elsewhere)
    assert [a.code for a in check.alarms] == ["frame-mismatch"]
    assert "--identify base" in check.alarms[0].message
    refit = validate_arm(arm.calibrated, elsewhere, identify="base")
    assert refit.alarms == []
    assert refit.errors["validation"]["base_refitted"]["measured"]["rms"] <= \
        1.001 * arm.errors["validation"]["calibrated"]["measured"]["rms"]
    with pytest.raises(ValueError, match="base frame only"):
        validate_arm(arm.calibrated, valid, identify="dh")


def _cli(tmp_path, args):
    return main([str(a) for a in args])


def test_cli_validate_writes_the_calibrate_block_and_alarms_under_strict(campaign, tmp_path, capsys):
    _, ident, valid = campaign
    for data, name in ((ident, "ident"), (valid, "valid")):
        write_dataset(data, tmp_path / f"{name}.csv")
    assert _cli(tmp_path, ["calibrate", "ur5", tmp_path / "ident.csv", "--validate", tmp_path / "valid.csv",
                           "--out", tmp_path / "run", "--no-figures", "-q"]) == 0
    run = json.loads((tmp_path / "run" / "result.json").read_text())
    assert _cli(tmp_path, ["validate", tmp_path / "run" / "robot.toml", tmp_path / "valid.csv", "--strict",
                           "--out", tmp_path / "check"]) == 0
    document = json.loads((tmp_path / "check" / "result.json").read_text())
    for stat in ("mean", "rms", "max"):
        assert document["position_errors_mm"]["validation"]["calibrated"]["measured"][stat] == pytest.approx(
            run["position_errors_mm"]["validation"]["calibrated"]["measured"][stat], rel=1e-10)
    assert "Frame check" in (tmp_path / "check" / "report.md").read_text()
    # data from another placement: the alarm, exit 3 under --strict; --identify base answers it
    moved = valid.replace(positions=valid.positions + np.array([500.0, 0.0, 0.0]))
    write_dataset(moved, tmp_path / "moved.csv")
    assert _cli(tmp_path, ["validate", tmp_path / "run" / "robot.toml", tmp_path / "moved.csv", "--strict",
                           "--out", tmp_path / "moved-check"]) == 3
    assert "frame-mismatch" in capsys.readouterr().out
    assert _cli(tmp_path, ["validate", tmp_path / "run" / "robot.toml", tmp_path / "moved.csv", "--strict",
                           "--identify", "base", "--out", tmp_path / "moved-refit"]) == 0
    assert _cli(tmp_path, ["validate", tmp_path / "run" / "robot.toml", tmp_path / "moved.csv",
                           "--identify", "dh", "--out", tmp_path / "bad"]) == 2
    assert _cli(tmp_path, ["validate", "rs10n", tmp_path / "valid.csv", "--out", tmp_path / "other-arm"]) == 2
    assert "was measured on" in capsys.readouterr().err
    assert not (tmp_path / "other-arm").exists()


@pytest.mark.parametrize("corruption", ["shuffled", "scaled"])
def test_a_corrupted_validation_set_raises_validation_error_and_exits_3(campaign, tmp_path, corruption, capsys):
    _, ident, valid = campaign
    positions = valid.positions.copy()
    if corruption == "shuffled":
        positions = positions[np.random.default_rng(0).permutation(len(positions))]
    else:
        positions = positions * 1.01
    write_dataset(ident, tmp_path / "ident.csv")
    write_dataset(valid.replace(positions=positions, true_positions=None), tmp_path / "valid.csv")
    code = _cli(tmp_path, ["calibrate", "ur5", tmp_path / "ident.csv", "--validate", tmp_path / "valid.csv",
                           "--out", tmp_path / "run", "--no-figures", "-q", "--strict"])
    out = capsys.readouterr().out
    assert code == 3 and "validation-error" in out, out


def test_identification_in_another_frame_than_the_trusted_base_raises_frame_mismatch(campaign):
    nominal, ident, _ = campaign
    true_base = tracker_campaign("ur5", seed=7)[1].base
    right = calibrate_arm(nominal.replace(base=true_base), ident, identify="tool,dh")
    assert "frame-mismatch" not in [a.code for a in right.alarms]
    assert right.frames["identification"]["ratio"] > 0.5  # the nominal's own DH errors: a rigid fit removes some
    shifted = true_base.copy()
    shifted[:3, 3] += [20.0, -10.0, 5.0]  # the robot file's base 23 mm off
    wrong = calibrate_arm(nominal.replace(base=shifted), ident, identify="tool,dh")
    alarm = next(a for a in wrong.alarms if a.code == "frame-mismatch")
    assert "--identify base,dh,tool" in alarm.message


@pytest.mark.parametrize("groups", ["base,tool,dh,compliance", "base,tool,dh"])
def test_run_time_is_measured_on_every_path(campaign, groups):
    _, ident, valid = campaign
    arm = calibrate_arm("ur5", ident, validation=valid, identify=groups)
    assert np.isfinite(arm.result.run_time_s) and arm.result.run_time_s > 0  # the full-pose path printed nan


def test_base_refit_by_calibrate_equals_validate_for_a_compliant_robot(tmp_path):
    """A compliant robot file re-used as ROBOT with --identify base keeps its compliance, and calibrate's base
    re-fit (lm) lands where validate's closed form does."""
    nominal, true_arm, _, _ = tracker_campaign("ur5", seed=4)
    from kincal.simulation import simulate_campaign

    truth = true_arm.replace(compliance=TRUE_COMPLIANCE)
    ident, valid = simulate_campaign(truth, truth="realistic", n_identification=80, n_validation=40,
                                     tracker_position=[0.0, 0.0, 0.0], rng=4)
    arm = calibrate_arm(nominal, ident, validation=valid, identify="base,tool,dh,compliance")
    saved = _afresh(arm.calibrated, tmp_path, "c")
    again = calibrate_arm(saved, valid, identify="base")
    assert again.calibrated.compliance == saved.compliance
    closed = validate_arm(saved, valid, identify="base")
    assert again.errors["identification"]["calibrated"]["measured"]["rms"] == pytest.approx(
        closed.errors["validation"]["base_refitted"]["measured"]["rms"], rel=1e-6)
    np.testing.assert_allclose(again.calibrated.base, closed.evaluated.base, atol=1e-6)
