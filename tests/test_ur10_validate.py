"""The real UR10 (data/real/ur10-landgraf2021): the written robot of a compliance run evaluated by
``validate`` equals the run's own validation; the frame alarm fires on series D validated with an arm
calibrated on series C (another tracker set-up), and not on a series validated against itself."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from kincal.arm.workflow import calibrate_arm, validate_arm
from kincal.formats.robot_file import read_robot_file, robot_to_toml

sys.path.insert(0, str(Path(__file__).parent))
from test_ur10 import series


@pytest.fixture(scope="module")
def c_compliant():
    data = series("C")
    order = np.random.default_rng(0).permutation(data.n_poses)
    ident, valid = data.subset(np.sort(order[:200])), data.subset(np.sort(order[200:]))
    arm = calibrate_arm("ur10", ident, validation=valid, identify="base,tool,dh,compliance", orientation="off")
    return arm, valid


def test_compliance_run_written_robot_validates_as_the_run(c_compliant, tmp_path):
    arm, valid = c_compliant
    path = tmp_path / "robot.toml"
    path.write_text(robot_to_toml(arm.calibrated), encoding="utf-8")
    saved = read_robot_file(path)
    assert set(saved.compliance) == {2, 3}
    own = arm.errors["validation"]["calibrated"]["measured"]
    fresh = validate_arm(saved, valid).errors["validation"]["calibrated"]["measured"]
    for stat in ("mean", "rms", "max"):
        assert fresh[stat] == pytest.approx(own[stat], rel=1e-10)
    # without the compliance the same geometry predicts worse: the file holds what was fitted
    rigid = validate_arm(saved.replace(compliance={}), valid).errors["validation"]["calibrated"]["measured"]
    assert rigid["mean"] > own["mean"] * 1.05


def test_frame_alarm_on_series_d_not_on_series_c_against_itself(c_compliant):
    arm, valid = c_compliant
    itself = validate_arm(arm.calibrated, valid)
    assert itself.alarms == [] and itself.frame["ratio"] > 0.95
    assert "frame-mismatch" not in [a.code for a in arm.alarms]
    other = validate_arm(arm.calibrated, series("D"), robot_label="runs/c/robot.toml")
    codes = [a.code for a in other.alarms]
    assert "frame-mismatch" in codes
    message = next(a.message for a in other.alarms if a.code == "frame-mismatch")
    assert "kincal validate runs/c/robot.toml" in message and "--identify base" in message
    refit = validate_arm(arm.calibrated, series("D"), identify="base")
    assert refit.alarms == []
    assert refit.errors["validation"]["base_refitted"]["measured"]["rms"] < 1.5  # mm, from metres



def test_readme_ur10_example_passes_strict_and_names_the_files_sigma(tmp_path, capsys):
    """The README's UR10 example (the imported series C, with the tracker's σ columns) under --strict: the
    residual is far above the tracker's σ, but lm scales its covariance, so that is reported, not an alarm."""
    from kincal.cli import main

    data = Path(__file__).resolve().parents[1] / "data/real/ur10-landgraf2021/converted/measurements_random_poses.csv"
    code = main(["calibrate", "ur10", str(data), "--identify", "base,tool,dh", "--out", str(tmp_path / "cal"),
                 "--strict", "-q", "--no-figures"])
    out = capsys.readouterr().out
    assert code == 0, out
    assert "the file's per-point σ" in out and "measurement_covariance" not in out
    assert "the covariance is scaled to the estimate" in out


def test_positions_only_lm_with_the_files_sigma_is_no_worse_than_without():
    """σ_point ⊕ τ (τ the model error estimated from the residuals): the tracker's per-point σ can only help.
    The tracker's σ alone (given as -o measurement_std) weighs the poses by a noise 14x below the model's
    error and validates worse: what the file's σ did before."""
    data = series("C")
    order = np.random.default_rng(0).permutation(data.n_poses)
    ident, valid = data.subset(np.sort(order[:200])), data.subset(np.sort(order[200:]))

    def mean(d, **options):
        arm = calibrate_arm("ur10", d, validation=valid, identify="base,tool,dh", orientation="off", **options)
        return arm, arm.errors["validation"]["calibrated"]["measured"]["mean"]

    arm, with_sigma = mean(ident)
    _, without = mean(ident.replace(position_std=None, orientation_std=None))
    _, sigma_alone = mean(ident, measurement_std=ident.position_std)
    assert with_sigma <= without * (1 + 1e-3)
    assert sigma_alone > without * 1.01  # the test can fail: weighting by the tracker's σ alone loses
    assert arm.noise["model_error_std_mm"] > 10 * np.median(ident.position_std)
