"""The shop-floor chapter's helpers and notebook metadata."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from kincal.experiments import shop_floor as sf

ROOT = Path(__file__).resolve().parents[1]


def test_notebook_declares_the_validator():
    nb = json.loads((ROOT / "notebooks/08_shop_floor.ipynb").read_text())
    assert nb["metadata"]["kincal"] == {"validator": "kincal.experiments.shop_floor:check_parameters"}


@pytest.mark.parametrize("name, value, match", [
    ("seed", -1, "seed"), ("robot", "nosuch", "robot"), ("n_poses", 5, "n_poses"),
    ("noise", "gauss:1", "noise"), ("n_targets", 0, "n_targets"),
])
def test_validator_names_the_parameter(name, value, match):
    with pytest.raises(ValueError, match=match):
        sf.check_parameters(**{name: value})
    assert sf.check_parameters() == sf.DEFAULTS


def test_run_command_reports_failures(tmp_path):
    with pytest.raises(RuntimeError, match="exited with code 2"):
        sf.run_command(f"kincal export nosuch --out {tmp_path / 'x.urdf'}")
    with pytest.raises(ValueError, match="not a kincal command"):
        sf.run_command("ls")


def test_the_chapter_chain(tmp_path, monkeypatch):
    """plan -> measure -> calibrate -> compensate, small: the true arm lands within twice the floor."""
    monkeypatch.chdir(tmp_path)
    rng = np.random.default_rng(3)
    sf.run_command("kincal plan rs10n --n 25 --candidates 500 --n-validation 40 --seed 3 --out plan")
    true_arm = sf.simulated_true_arm("rs10n", rng)
    files = sf.measure_planned_campaign(true_arm, "plan", "measured", noise="gaussian:0.01", rng=rng,
                                        nominal_name="Kawasaki RS10N")
    sf.run_command(f"kincal calibrate rs10n {files['identification']} --validate {files['validation']} "
                   "--out calibrated --no-figures -q")
    sf.write_targets("rs10n", "calibrated/robot.toml", "targets.csv", n=50, rng=rng)
    sf.run_command("kincal compensate calibrated/robot.toml targets.csv --nominal rs10n --out comp --keep-unreachable")
    check = sf.compensation_check(true_arm, "rs10n", "calibrated/robot.toml", "comp")
    floor = json.loads(Path("calibrated/result.json").read_text())["noise_floor"]["rms_vs_truth_mm"]
    assert check["n"] >= 45
    assert check["rms_before_mm"] > 1.0 and check["rms_after_mm"] < 2 * floor
    table = sf.compensation_table(check, "calibrated/result.json")
    assert table["RMS [mm]"]["calibration noise floor (vs truth)"] == floor
    assert table["max [mm]"]["with compensation"] == check["max_after_mm"]
    rms = sf.predicted_and_realised("plan/plan.json", "calibrated/result.json")
    assert all(np.isfinite(v) and v > 0 for v in rms.values()), rms
    assert rms["realised, vs measured positions"] < rms["nominal arm in the registered frame, vs measured"]


def test_show_command_prints_the_command_then_its_output(monkeypatch, capsys):
    monkeypatch.setattr(sf, "run_command", lambda command: f"ran {command}\n")
    sf.show_command("kincal plan rs10n --n 12")
    assert capsys.readouterr().out == "$ kincal plan rs10n --n 12\nran kincal plan rs10n --n 12\n\n"


def test_show_command_raises_what_run_command_raises(tmp_path, capsys):
    with pytest.raises(RuntimeError, match="exited with code 2"):
        sf.show_command(f"kincal export nosuch --out {tmp_path / 'x.urdf'}")
    assert capsys.readouterr().out == ""  # nothing printed for a failed command


def _write_outputs(tmp_path):
    plan = {"predicted_validation_error_mm": {"rms_vs_truth_mm": 0.011, "rms_vs_measured_mm": 0.019}}
    stats = lambda rms: {"rms": rms, "max": 3 * rms}  # noqa: E731
    result = {"position_errors_mm": {"validation": {
        "calibrated": {"truth": stats(0.012), "measured": stats(0.02)}, "registered": {"measured": stats(1.5)}}},
        "noise_floor": {"rms_vs_truth_mm": 0.01}}
    (tmp_path / "plan.json").write_text(json.dumps(plan))
    (tmp_path / "result.json").write_text(json.dumps(result))
    return tmp_path / "plan.json", tmp_path / "result.json"


def test_predicted_and_realised_reads_both_files(tmp_path):
    plan, result = _write_outputs(tmp_path)
    assert sf.predicted_and_realised(plan, result) == {
        "predicted by kincal plan (vs truth)": 0.011,
        "realised, vs true positions (simulation only)": 0.012,
        "predicted by kincal plan (vs measured)": 0.019,
        "realised, vs measured positions": 0.02,
        "nominal arm in the registered frame, vs measured": 1.5,
    }
    with pytest.raises(FileNotFoundError, match="nosuch.json.*kincal plan"):
        sf.predicted_and_realised(tmp_path / "nosuch.json", result)


def test_compensation_table_puts_the_floor_beside_the_errors(tmp_path):
    _, result = _write_outputs(tmp_path)
    check = {"rms_before_mm": 2.0, "max_before_mm": 4.0, "rms_after_mm": 0.02, "max_after_mm": 0.05}
    assert sf.compensation_table(check, result) == {
        "RMS [mm]": {"without compensation": 2.0, "with compensation": 0.02, "calibration noise floor (vs truth)": 0.01},
        "max [mm]": {"without compensation": 4.0, "with compensation": 0.05, "calibration noise floor (vs truth)": None},
    }
    with pytest.raises(FileNotFoundError, match="kincal calibrate"):
        sf.compensation_table(check, tmp_path / "nosuch.json")
