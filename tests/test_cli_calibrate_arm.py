"""``kincal calibrate`` on your own arm: tracker frame, tool offset, output folder safety, bad files."""

import csv
import hashlib
import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from kincal.cli import main
from kincal.formats.dataset import read_dataset, sidecar_path, write_dataset
from kincal.io.output import MARKER, write_marker
from kincal.model.kinematics import smr_positions
from kincal.model.orientation import rpy_to_matrix
from kincal.formats.robots import load_robot
from kincal.formats.robot_file import read_robot_file, write_robot_file
from kincal.simulation import simulate_campaign

SRC = Path(__file__).resolve().parents[1] / "src"
EXAMPLES = Path(__file__).resolve().parents[1] / "data" / "examples"


def _true_base():
    T = np.eye(4)
    T[:3, :3] = rpy_to_matrix(np.radians([3.0, -2.0, 120.0]))
    T[:3, 3] = [2500.0, 300.0, -200.0]
    return T


@pytest.fixture(scope="module")
def campaign(tmp_path_factory):
    """An RS10N robot file (nominal) and a tracker-frame campaign of the true arm."""
    folder = tmp_path_factory.mktemp("inputs")
    nominal = load_robot("rs10n")
    true_arm = nominal.replace(base=_true_base(), smr=nominal.smr + np.array([2.0, -3.0, 1.5]))
    ident, valid = simulate_campaign(true_arm, truth="realistic", n_identification=40, n_validation=30,
                                     tracker_position=[0.0, 0.0, 0.0], rng=2024)
    write_robot_file(nominal, folder / "rs10n.toml")
    write_dataset(ident, folder / "identification.csv")
    write_dataset(valid, folder / "validation.csv")
    return folder


def _hashes(folder):
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(Path(folder).iterdir()) if p.is_file()}


def _args(campaign, out, *extra):
    return ["calibrate", str(campaign / "rs10n.toml"), str(campaign / "identification.csv"),
            "--validate", str(campaign / "validation.csv"), "--out", str(out), *extra]


def _leftovers(parent):
    return sorted(p.name for p in Path(parent).iterdir() if p.name.startswith("."))


def test_end_to_end_writes_a_reusable_result(campaign, tmp_path, capsys):
    before = _hashes(campaign)
    out = tmp_path / "cal"
    assert main(_args(campaign, out, "--identify", "base,tool,dh")) == 0
    captured = capsys.readouterr()
    stages = [line.split("] ", 1)[1].split(":")[0] for line in captured.err.splitlines() if "] " in line]
    assert stages[:2] == ["reading", "registration"] and "identification" in stages and "writing" in stages
    assert "validation RMS" in captured.out and "fixed or merged" in captured.out
    assert sorted(p.relative_to(out).as_posix() for p in out.rglob("*") if p.is_file()) == [".kincal-output.json",
        "deviations.csv", "figures/delta_e.png", "figures/parameters.png", "report.md", "result.json", "robot.toml"]
    assert _hashes(campaign) == before  # inputs are only read
    result = json.loads((out / "result.json").read_text())
    assert result["groups"] == ["dh", "smr", "base"]
    fixed = {f["name"]: f for f in result["selection"]["fixed"]}
    assert set(fixed) == {"alpha0", "a0", "d1", "theta1", "d3", "d6", "theta6"}
    assert fixed["theta1"]["combination"] == "theta1 - base_rz" and fixed["theta1"]["partners"] == ["base_rz"]
    val = result["position_errors_mm"]["validation"]
    floor = result["noise_floor"]
    assert val["registered"]["measured"]["rms"] > 0.5
    assert val["calibrated"]["measured"]["rms"] < 1.5 * floor["rms_vs_measured_mm"]
    # deviations.csv: every parameter, identified ones with a std
    rows = {r["name"]: r for r in csv.DictReader((out / "deviations.csv").open())}
    assert len(rows) == 33 and rows["theta1"]["status"] == "merged" and rows["theta1"]["merged_into"] == "base_rz"
    assert float(rows["smr_x"]["std"]) > 0 and rows["smr_x"]["status"] == "identified"
    assert float(rows["smr_x"]["estimate"]) == pytest.approx(2.0, abs=0.5)  # 2 mm off, plus merged theta6 effect
    # the report names the merges and the before/after statistics
    report = (out / "report.md").read_text()
    for text in ("## Position errors (III.24)", "theta1 - base_rz", "d6 - smr_z", "tracker_T_base",
                 "figures/delta_e.png", "noise floor"):
        assert text in report
    # the calibrated robot file reproduces the reported validation errors by itself
    robot = read_robot_file(out / "robot.toml")
    valid = read_dataset(campaign / "validation.csv", robot)
    rms = np.sqrt(np.mean(np.sum((smr_positions(robot, valid.joints) - valid.positions) ** 2, axis=1)))
    assert rms == pytest.approx(val["calibrated"]["measured"]["rms"], rel=1e-6)
    assert np.linalg.norm(robot.base[:3, 3] - _true_base()[:3, 3]) < 5.0
    # ... is usable as ROBOT by kincal fk ...
    assert main(["fk", str(out / "robot.toml"), "--joints", "0,0.1,0.2,0,0.3,0", "--angle-unit", "rad"]) == 0
    assert "world" in capsys.readouterr().out.lower()
    # ... and by a second calibration, which starts at the noise floor and stays there
    again = tmp_path / "again"
    first_output = {name: hashlib.sha256((out / name).read_bytes()).hexdigest() for name in ("robot.toml", "result.json")}
    assert main(["calibrate", str(out / "robot.toml"), str(campaign / "identification.csv"), "--validate",
                 str(campaign / "validation.csv"), "--out", str(again), "--no-figures", "-q"]) == 0
    second = json.loads((again / "result.json").read_text())
    assert second["position_errors_mm"]["validation"]["registered"]["measured"]["rms"] < 1.5 * floor["rms_vs_measured_mm"]
    assert second["position_errors_mm"]["validation"]["calibrated"]["measured"]["rms"] == pytest.approx(
        val["calibrated"]["measured"]["rms"], rel=0.05)
    assert capsys.readouterr().err == ""
    # the second run only read the first one's robot file
    assert first_output == {name: hashlib.sha256((out / name).read_bytes()).hexdigest()
                            for name in ("robot.toml", "result.json")}


def test_standard_dh_example_files(tmp_path, capsys):
    """The shipped example: UR5 robot file and campaign in data/examples, through the command line."""
    out = tmp_path / "ur5"
    before = _hashes(EXAMPLES / "ur5-tracker")
    assert main(["calibrate", str(EXAMPLES / "ur5.toml"), str(EXAMPLES / "ur5-tracker" / "identification.csv"),
                 "--validate", str(EXAMPLES / "ur5-tracker" / "validation.csv"), "--identify", "base,tool,dh",
                 "--out", str(out), "--no-figures", "-q"]) == 0
    assert _hashes(EXAMPLES / "ur5-tracker") == before
    result = json.loads((out / "result.json").read_text())
    val = result["position_errors_mm"]["validation"]
    assert val["calibrated"]["truth"]["rms"] < 1.5 * result["noise_floor"]["rms_vs_truth_mm"]
    truth = read_robot_file(EXAMPLES / "ur5-true-arm.toml")
    calibrated = read_robot_file(out / "robot.toml")
    assert np.linalg.norm(calibrated.base[:3, 3] - truth.base[:3, 3]) < 5.0
    # written as calibrated: modified DH with Hayati at the parallel joints, and the report says so
    assert (calibrated.convention, calibrated.hayati) == ("modified", (3, 4))
    assert result["description"]["hayati_joints"] == [3, 4] and result["description"]["given_convention"] == "standard"
    assert "described in modified DH with Hayati at joints 3, 4" in (out / "report.md").read_text()


def test_help_is_complete():
    done = subprocess.run([sys.executable, "-m", "kincal", "calibrate", "--help"], capture_output=True, text=True,
                          env={**os.environ, "PYTHONPATH": str(SRC)}, timeout=60)
    assert done.returncode == 0
    text = done.stdout
    flat = " ".join(text.split())
    for option in ("--method", "--validate", "--identify", "--mask", "--no-select", "--no-register", "--option",
                   "--seed", "--out", "--force", "--no-figures"):
        assert option in text
    for item in ("exit codes:", "0    success", "1    a computation failed", "2    bad input", "3    calibrate --strict",
                 "130  interrupted", "143  terminated",
                 "robot.toml", "deviations.csv", "result.json", "report.md"):
        assert item in text
    assert "tool (= smr)" in flat
    from kincal.formats.robots import builtin_robot_names

    robots = flat.split("ROBOT built-in robot name")[1].split("robot file")[0]
    for name in builtin_robot_names():  # every built-in robot and every group is listed
        assert name in robots, name
    groups = flat.split("--identify GROUPS parameter groups")[1][:200]
    for group in ("base", "tool", "dh", "compliance"):
        assert group in groups, group
    for code in ("frame-mismatch", "validation-error"):
        assert code in flat


def _corrupt(path, old, new):
    text = path.read_text()
    assert old in text
    path.write_text(text.replace(old, new, 1))


def _copy_inputs(campaign, folder):
    folder.mkdir()
    for p in campaign.iterdir():
        (folder / p.name).write_bytes(p.read_bytes())
    return folder


def _third_row_cell(path, column):
    lines = path.read_text().splitlines()
    header = lines[0].split(",")
    return lines[3].split(",")[header.index(column)]


@pytest.mark.parametrize("case", ["not_a_number", "missing_column", "bad_unit", "short_row", "sidecar_json",
                                  "robot_toml_syntax", "robot_key", "robot_missing"])
def test_bad_files_name_file_row_and_column(campaign, tmp_path, capsys, case):
    inputs = _copy_inputs(campaign, tmp_path / "inputs")
    ident = inputs / "identification.csv"
    robot = inputs / "rs10n.toml"
    expected = []
    if case == "not_a_number":
        cell = _third_row_cell(ident, "q2_deg")
        _corrupt(ident, "," + cell + ",", ",12.3.4,")
        expected = [str(ident), "data row 3", "q2_deg", "'12.3.4' is not a number"]
    elif case == "missing_column":
        lines = ident.read_text().splitlines()
        ident.write_text("\n".join(",".join(line.split(",")[:6] + line.split(",")[7:]) for line in lines) + "\n")
        expected = [str(ident), "missing position column", "x_<unit>"]
    elif case == "bad_unit":
        _corrupt(ident, "q5_deg", "q5_grad")
        expected = [str(ident), "q5_grad", "unknown unit 'grad'"]
    elif case == "short_row":
        lines = ident.read_text().splitlines()
        lines[5] = ",".join(lines[5].split(",")[:-2])
        ident.write_text("\n".join(lines) + "\n")
        expected = [str(ident), "data row 5"]
    elif case == "sidecar_json":
        sidecar_path(ident).write_text("{not json")
        expected = [str(sidecar_path(ident)), "not valid JSON"]
    elif case == "robot_toml_syntax":
        _corrupt(robot, 'convention = "modified"', 'convention = "modified')
        expected = [str(robot), "not valid TOML", "line", "column"]
    elif case == "robot_key":
        _corrupt(robot, "[[joints]]\ntype", "[[joints]]\ncolour = 1\ntype")
        expected = [str(robot), "joint 1", "unknown key(s) ['colour']"]
    elif case == "robot_missing":
        _corrupt(robot, "alpha = 90.0\n", "")
        expected = [str(robot), "joint 4", "missing required key 'alpha'"]
    before = _hashes(inputs)
    out = tmp_path / "out"
    code = main(["calibrate", str(robot), str(ident), "--validate", str(inputs / "validation.csv"),
                 "--out", str(out), "-q"])
    err = capsys.readouterr().err
    assert code == 2, err
    assert err.startswith("kincal calibrate: error: ") and len(err.strip().splitlines()) == 1
    for text in expected:
        assert text in err, err
    assert not out.exists() and _leftovers(tmp_path) == []
    assert _hashes(inputs) == before


def test_bad_arguments_exit_2_before_computing(campaign, tmp_path, capsys):
    out = tmp_path / "out"
    assert main(_args(campaign, out, "--identify", "base,flange")) == 2
    assert "--identify" in capsys.readouterr().err
    assert main(_args(campaign, out, "--method", "nope")) == 2
    assert main(_args(campaign, out, "--mask", "d9")) == 2
    assert "no parameter 'd9'" in capsys.readouterr().err
    # an output folder holding an input would be replaced with it: refused
    assert main(["calibrate", "rs10n", str(campaign / "identification.csv"), "--out", str(campaign), "--force"]) == 2
    assert "contains the input" in capsys.readouterr().err
    assert not out.exists()


def test_force_replaces_only_a_complete_result(campaign, tmp_path, capsys, monkeypatch):
    out = tmp_path / "cal"
    out.mkdir()
    (out / "previous.txt").write_text("an earlier result")
    write_marker(out)  # of kincal's: --force replaces only kincal's own folders
    assert main(_args(campaign, out, "--no-figures", "-q")) == 2
    assert "already exists" in capsys.readouterr().err
    assert sorted(p.name for p in out.iterdir()) == [MARKER, "previous.txt"]
    # --force, but the run is interrupted while writing: the earlier result survives intact
    import kincal.arm.report as report

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(report, "markdown_report", interrupted)
    assert main(_args(campaign, out, "--force", "--no-figures", "-q")) == 130
    assert sorted(p.name for p in out.iterdir()) == [MARKER, "previous.txt"]
    assert _leftovers(tmp_path) == []
    monkeypatch.undo()
    # --force and a complete run: replaced
    assert main(_args(campaign, out, "--force", "--no-figures", "-q")) == 0
    assert sorted(p.name for p in out.iterdir()) == [".kincal-output.json", "deviations.csv", "report.md",
                                                     "result.json", "robot.toml"]
    assert _leftovers(tmp_path) == []


@pytest.mark.parametrize("where", ["kincal.arm.stages.calibrate", "kincal.arm.report.write_figures"])
def test_interrupted_run_leaves_no_output(campaign, tmp_path, capsys, monkeypatch, where):
    module, name = where.rsplit(".", 1)

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(sys.modules[module] if module in sys.modules else __import__(module, fromlist=[name]),
                        name, interrupted)
    out = tmp_path / "cal"
    assert main(_args(campaign, out, "-q")) == 130
    assert "interrupted" in capsys.readouterr().err
    assert not out.exists() and _leftovers(tmp_path) == []


def test_computation_failure_exits_1(campaign, tmp_path, capsys, monkeypatch):
    from kincal.calibration import base

    def broken(problem, measurement_std=0.01):
        raise np.linalg.LinAlgError("singular matrix")

    monkeypatch.setitem(base._METHODS, "lm", broken)
    out = tmp_path / "cal"
    assert main(_args(campaign, out, "-q")) == 1
    assert "calibration failed: singular matrix" in capsys.readouterr().err
    assert not out.exists() and _leftovers(tmp_path) == []


_SLOW_RUN = """
import sys, time
import kincal.arm.report as report
def slow(*args, **kwargs):
    print("SLOW STAGE", file=sys.stderr, flush=True)
    time.sleep(60)
report.write_figures = slow
from kincal.cli import main
sys.exit(main(sys.argv[1:]))
"""


@pytest.mark.parametrize("how", [signal.SIGTERM, signal.SIGINT, signal.SIGKILL])
def test_killed_process_leaves_no_output(campaign, tmp_path, how):
    out = tmp_path / "cal"
    process = subprocess.Popen([sys.executable, "-c", _SLOW_RUN, *_args(campaign, out)], stderr=subprocess.PIPE,
                               stdout=subprocess.DEVNULL, text=True, env={**os.environ, "PYTHONPATH": str(SRC)})
    try:
        for line in process.stderr:  # wait until the run is inside the staged folder
            if "SLOW STAGE" in line:
                break
        partial = [p for p in tmp_path.iterdir() if p.name.startswith(".cal.partial.")]
        assert len(partial) == 1 and (partial[0] / "result.json").exists()
        process.send_signal(how)
        code = process.wait(timeout=30)
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()
    assert not out.exists()
    if how == signal.SIGKILL:
        assert code == -signal.SIGKILL
        assert len(_leftovers(tmp_path)) == 1  # a kill -9 cannot clean up; the next run does
        assert main(_args(campaign, out, "--no-figures", "-q")) == 0
        assert _leftovers(tmp_path) == [] and (out / "robot.toml").exists()
    else:  # SIGTERM is 143 in every command (issue 23), Ctrl-C 130
        assert code == (143 if how == signal.SIGTERM else 130)
        assert _leftovers(tmp_path) == []
