"""The shop-floor chapter's helpers and notebook metadata."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from kincal import shop_floor as sf

ROOT = Path(__file__).resolve().parents[1]


def test_notebook_declares_the_validator():
    nb = json.loads((ROOT / "notebooks/08_shop_floor.ipynb").read_text())
    assert nb["metadata"]["kincal"] == {"validator": "kincal.shop_floor:check_parameters"}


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
