"""``kincal export`` and ``kincal compensate`` as a user runs them: other folder, relative paths, bad inputs."""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from kincal.cli import main
from kincal.model.kinematics import smr_positions
from kincal.formats.robots import load_robot
from kincal.simulation.configurations import random_configurations

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture
def workdir(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    return tmp_path


@pytest.fixture(scope="module")
def calibrated(tmp_path_factory):
    """A calibrated UR5 robot file from the shipped tracker campaign."""
    folder = tmp_path_factory.mktemp("cal")
    examples = ROOT / "data/examples"
    code = main(["calibrate", str(examples / "ur5.toml"), str(examples / "ur5-tracker/identification.csv"),
                 "--validate", str(examples / "ur5-tracker/validation.csv"), "--out", str(folder / "cal"),
                 "--no-figures", "-q"])
    assert code == 0
    return folder / "cal" / "robot.toml"


def _write_targets(path, calibrated_robot, n=30, extra_rows=()):
    robot = load_robot(calibrated_robot)
    q = random_configurations(load_robot(ROOT / "data/examples/ur5.toml"), n, np.random.default_rng(1))
    points = smr_positions(robot, q)
    with open(path, "w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(["name", "x_mm", "y_mm", "z_mm"])
        for k, p in enumerate(points):
            writer.writerow([f"P{k + 1}"] + [repr(float(v)) for v in p])
        for row in extra_rows:
            writer.writerow(row)
    return path


def test_export_urdf_from_another_folder(workdir, calibrated, capsys):
    os.symlink(calibrated, workdir / "robot.toml")
    assert main(["export", "robot.toml", "--format", "urdf", "--out", "arm.urdf"]) == 0
    assert "wrote arm.urdf" in capsys.readouterr().out
    back = load_robot("arm.urdf")
    q = np.random.default_rng(0).uniform(-3, 3, size=(100, 6))
    assert np.abs(smr_positions(back, q) - smr_positions(load_robot(calibrated), q)).max() < 1e-9
    # Existing output without --force; the input itself; back to a robot file.
    assert main(["export", "robot.toml", "--out", "arm.urdf"]) == 2
    assert "already exists" in capsys.readouterr().err
    assert main(["export", "robot.toml", "--out", "robot.toml", "--force"]) == 2
    assert "is the input" in capsys.readouterr().err
    assert main(["export", "arm.urdf", "--format", "toml", "--out", "arm.toml"]) == 0
    assert np.abs(smr_positions(load_robot("arm.toml"), q) - smr_positions(back, q)).max() < 1e-9


def test_export_takes_the_format_from_the_suffix_and_refuses_a_contradiction(workdir, capsys):
    assert main(["export", "ur5", "--out", "ur5.toml"]) == 0  # no --format: a robot file, as the name says
    assert "as toml" in capsys.readouterr().out
    assert main(["export", "ur5.toml", "--out", "ur5.urdf"]) == 0
    q = np.random.default_rng(3).uniform(-3, 3, size=(50, 6))
    for name in ("ur5.toml", "ur5.urdf"):  # both read back as the built-in arm
        assert np.abs(smr_positions(load_robot(name), q) - smr_positions(load_robot("ur5"), q)).max() < 1e-9
    for args, words in ((["--format", "urdf", "--out", "arm.toml"], "ends in .toml"),
                        (["--format", "toml", "--out", "arm.urdf"], "ends in .urdf"),
                        (["--out", "arm.xml"], "cannot tell the format")):
        assert main(["export", "ur5", *args]) == 2
        assert words in capsys.readouterr().err
        assert not Path(args[-1]).exists()
    assert main(["export", "ur5", "--format", "urdf", "--out", "arm.xml"]) == 0  # an explicit format, another suffix
    assert Path("arm.xml").read_text().lstrip().startswith("<?xml")


def test_export_bad_robot(workdir, capsys):
    Path("broken.urdf").write_text("<robot name='x'><link name='a'/>")
    assert main(["export", "broken.urdf", "--out", "x.urdf"]) == 2
    assert "broken.urdf" in capsys.readouterr().err
    assert not Path("x.urdf").exists()


def test_compensate_writes_the_folder(workdir, calibrated, capsys):
    _write_targets(workdir / "targets.csv", calibrated)
    code = main(["compensate", str(calibrated), "targets.csv", "--nominal", str(ROOT / "data/examples/ur5.toml"),
                 "--out", "comp"])
    out = capsys.readouterr().out
    assert code == 0, out
    assert "30 of 30 targets compensated" in out
    summary = json.loads(Path("comp/summary.json").read_text())
    assert summary["n_compensated"] == 30 and summary["residual_mm"]["max"] < 1e-6
    rows = list(csv.DictReader(open("comp/compensated.csv")))
    assert len(rows) == 30 and rows[0]["status"] == "ok"
    assert 1.0 < summary["correction_mm"]["mean"] < 20.0  # the UR5 example is off by millimetres
    commands = [line for line in Path("comp/commands.txt").read_text().splitlines() if not line.startswith("#")]
    assert len(commands) == 30 and commands[0].split()[0] == "P1" and len(commands[0].split()) == 7
    joints = [line for line in Path("comp/joints.txt").read_text().splitlines() if not line.startswith("#")]
    assert len(joints) == 30
    # Same command again: the folder exists.
    assert main(["compensate", str(calibrated), "targets.csv", "--nominal", "ur5", "--out", "comp"]) == 2


def test_unreachable_targets_named_and_optional(workdir, calibrated, capsys):
    _write_targets(workdir / "targets.csv", calibrated, n=5, extra_rows=[["far", "9000", "0", "0"]])
    nominal = str(ROOT / "data/examples/ur5.toml")
    assert main(["compensate", str(calibrated), "targets.csv", "--nominal", nominal, "--out", "comp"]) == 2
    err = capsys.readouterr().err
    assert "targets.csv" in err and "data row 6 (far)" in err and "out_of_reach" in err
    assert not Path("comp").exists()
    assert main(["compensate", str(calibrated), "targets.csv", "--nominal", nominal, "--out", "comp",
                 "--keep-unreachable"]) == 0
    rows = list(csv.DictReader(open("comp/compensated.csv")))
    assert rows[-1]["status"] == "flagged" and "out_of_reach" in rows[-1]["flags"] and rows[-1]["x_cmd_mm"] == ""
    assert Path("comp/commands.txt").read_text().splitlines()[-1].startswith("# out_of_reach")


@pytest.mark.parametrize("content, match", [
    ("x_mm,y_mm\n1,2\n", "missing position column"),
    ("x_mm,y_mm,z_mm,w_mm\n1,2,3,4\n", "unknown column 'w_mm'"),
    ("x_mm,y_mm,z_mm\n1,2,3\n4,nan,6\n", "data row 2 (file line 3), column 'y_mm'"),
    ("x_mm,y_mm,z_mm\n1,2,3\n4,,6\n", "data row 2 (file line 3), column 'y_mm': '<empty>'"),
    ("x_mm,y_mm,z_mm\n1,2,abc\n", "column 'z_mm': 'abc' is not a number"),
    ("x_mm,y_mm,z_mm,rx_deg,ry_deg\n1,2,3,0,0\n", "orientation needs rx, ry and rz"),
    ("x_mm,y_mm,z_mm,q1_deg,q2_deg\n1,2,3,0,0\n", "2 joint columns but robot"),
    ("x_mm,y_m,z_mm\n1,2,3\n", "mixed length units"),
    ("", "is empty"),
])
def test_bad_targets_files(workdir, calibrated, capsys, content, match):
    Path("targets.csv").write_text(content)
    assert main(["compensate", str(calibrated), "targets.csv", "--nominal", "ur5", "--out", "comp"]) == 2
    err = capsys.readouterr().err
    assert match in err and "targets.csv" in err
    assert not Path("comp").exists()


def test_pose_targets_and_given_joints(workdir, calibrated, capsys):
    nominal = load_robot(ROOT / "data/examples/ur5.toml")
    cal = load_robot(calibrated)
    from kincal.arm.compensation import tool_frames
    from kincal.model.orientation import matrix_to_rpy

    q = random_configurations(nominal, 10, np.random.default_rng(2))
    tool, _ = tool_frames(nominal.replace(base=cal.base), q)
    with open("poses.csv", "w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(["x_mm", "y_mm", "z_mm", "rx_deg", "ry_deg", "rz_deg"] + [f"q{i}_deg" for i in range(1, 7)])
        for k in range(10):
            rpy = np.degrees(matrix_to_rpy(tool[k]))
            writer.writerow([repr(float(v)) for v in [*tool[k, :3, 3], *rpy, *np.degrees(q[k])]])
    assert main(["compensate", str(calibrated), "poses.csv", "--nominal", str(ROOT / "data/examples/ur5.toml"),
                 "--out", "comp", "--keep-unreachable"]) == 0
    rows = list(csv.DictReader(open("comp/compensated.csv")))
    ok = [r for r in rows if r["status"] == "ok"]
    assert len(ok) >= 9 and all(float(r["rotation_residual_deg"]) < 1e-6 for r in ok)
    flagged = [r for r in rows if r["status"] != "ok"]
    assert all(r["flags"] for r in flagged)  # e.g. configuration_change near a wrist singularity


def test_reference_option_is_checked(workdir, calibrated, capsys):
    _write_targets(workdir / "targets.csv", calibrated, n=3)
    assert main(["compensate", str(calibrated), "targets.csv", "--nominal", "ur5", "--reference", "0,1,2",
                 "--out", "comp"]) == 2
    assert "--reference has 3 values" in capsys.readouterr().err


def test_console_script_help():
    result = subprocess.run([sys.executable, "-m", "kincal", "compensate", "--help"], capture_output=True, text=True)
    assert result.returncode == 0 and "corrected target" in result.stdout
