"""``kincal plan`` as a user runs it: another folder, relative paths, wrong inputs."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest

from kincal.cli import main
from kincal.formats.robots import load_robot
from kincal.simulation.configurations import check_configurations, default_workcell

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture
def workdir(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    return tmp_path


def test_plan_writes_the_folder(workdir, capsys):
    Path("cell.toml").write_text("tracker_position_mm = [3000.0, 400.0, 0.0]\nfloor_z_mm = -500.0\n")
    args = ["plan", "rs10n", "--n", "20", "--workcell", "cell.toml", "--candidates", "600", "--n-validation", "40",
            "--seed", "3", "--out", "plan"]
    assert main(args) == 0
    out = capsys.readouterr().out
    assert "20 poses planned" in out and "predicted validation error" in out
    rows = list(csv.DictReader(open("plan/poses.csv")))
    assert len(rows) == 20 and list(rows[0]) == ["pose"] + [f"q{i}_deg" for i in range(1, 7)]
    q = np.radians([[float(r[f"q{i}_deg"]) for i in range(1, 7)] for r in rows])
    robot = load_robot("rs10n")
    workcell = default_workcell(robot, tracker_position=[3000.0, 400.0, 0.0], floor_z=-500.0)
    assert check_configurations(robot, q, workcell, coverage="large")["valid"].all()
    text = [line for line in Path("plan/poses.txt").read_text().splitlines() if not line.startswith("#")]
    assert len(text) == 20 and text[0].split()[0] == "P001" and len(text[0].split()) == 7
    np.testing.assert_allclose(np.radians([[float(v) for v in line.split()[1:]] for line in text]), q, atol=1e-7)
    plan = json.loads(Path("plan/plan.json").read_text())
    assert plan["predicted_validation_error_mm"]["rms_vs_truth_mm"] < plan["random_poses_same_count_mm"]["median_mm"]
    assert plan["workcell"]["tracker_position_mm"] == [3000.0, 400.0, 0.0]
    assert any(c["n_poses"] == 20 for c in plan["curve"])
    assert Path("plan/curve.csv").read_text().startswith("n_poses,planned_mm")
    assert "Predicted validation error" in Path("plan/report.md").read_text()
    # Same seed, same plan; existing folder refused.
    assert main(args) == 2
    assert main(args[:-1] + ["plan2"]) == 0
    assert Path("plan/poses.csv").read_text() == Path("plan2/poses.csv").read_text()


@pytest.mark.parametrize("extra, match", [
    (["--tracker", "1,2"], "--tracker: must be 3 comma-separated numbers"),
    (["--noise", "gauss:1"], "--noise"),
    (["--identify", "dh,elbow"], "--identify"),
    (["--workcell", "missing.toml"], "cannot read workcell file"),
])
def test_bad_inputs(workdir, capsys, extra, match):
    assert main(["plan", "rs10n", "--n", "20", "--out", "plan"] + extra) == 2
    assert match in capsys.readouterr().err
    assert not Path("plan").exists()


def test_too_few_poses(workdir, capsys):
    assert main(["plan", "rs10n", "--n", "4", "--candidates", "200", "--n-validation", "20", "--out", "plan"]) == 2
    assert "plan at least" in capsys.readouterr().err


def test_bad_workcell_key(workdir, capsys):
    Path("cell.toml").write_text("tracker = [1, 2, 3]\n")
    assert main(["plan", "rs10n", "--n", "20", "--workcell", "cell.toml", "--out", "plan"]) == 2
    err = capsys.readouterr().err
    assert "cell.toml" in err and "unknown key" in err


def test_plan_from_a_urdf(workdir, capsys):
    assert main(["export", "ur5", "--out", "ur5.urdf"]) == 0
    assert main(["plan", "ur5.urdf", "--n", "15", "--candidates", "400", "--n-validation", "30", "--out", "plan"]) == 0
