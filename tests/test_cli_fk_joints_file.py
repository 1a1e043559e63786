"""``kincal fk --joints-file``: the SMR positions of many configurations as CSV (issue 26)."""

from pathlib import Path

import numpy as np
import pytest

from kincal.cli import main
from kincal.formats.dataset import read_dataset, read_joints
from kincal.model.dataset import DatasetError
from kincal.model.kinematics import smr_positions
from kincal.formats.robots import load_robot
from kincal.formats.robot_file import read_robot_file, write_robot_file

EXAMPLES = Path(__file__).resolve().parents[1] / "data" / "examples"


def _positions(text: str) -> np.ndarray:
    lines = text.strip().splitlines()
    assert lines[0] == "x_mm,y_mm,z_mm"
    return np.array([[float(v) for v in line.split(",")] for line in lines[1:]])


def test_a_measurement_file_gives_the_true_arms_noise_free_positions(tmp_path, capsys):
    """The shipped UR5 campaign: the true arm's FK of every row equals the file's x_true columns."""
    data = EXAMPLES / "ur5-tracker" / "identification.csv"
    dataset = read_dataset(data, "ur5")
    arm = read_robot_file(EXAMPLES / "ur5-true-arm.toml")  # the simulation's deviations came on top of it
    true_arm = write_robot_file(arm.with_deviations(arm.deviations_from_dict(dataset.truth["deviations"])),
                                tmp_path / "truth.toml", angle_unit="rad")
    assert main(["fk", str(true_arm), "--joints-file", str(data), "--precision", "9"]) == 0
    printed = _positions(capsys.readouterr().out)
    truth = dataset.true_positions
    assert printed.shape == truth.shape
    np.testing.assert_allclose(printed, truth, atol=1e-6)  # mm (the file's deg -> rad costs ~1e-13)


def test_radians_file_to_out_equals_the_library_and_out_is_never_half_written(tmp_path, capsys):
    rng = np.random.default_rng(8)
    q = rng.uniform(-3, 3, size=(25, 6))
    joints = tmp_path / "joints.csv"
    joints.write_text("name,q1_rad,q2_rad,q3_rad,q4_rad,q5_rad,q6_rad\n"
                      + "".join(f"p{k}," + ",".join(repr(float(v)) for v in row) + "\n" for k, row in enumerate(q)))
    out = tmp_path / "positions.csv"
    assert main(["fk", "rs10n", "--joints-file", str(joints), "--out", str(out), "--precision", "12"]) == 0
    np.testing.assert_allclose(_positions(out.read_text()), smr_positions(load_robot("rs10n"), q), atol=1e-9)
    assert capsys.readouterr().out == ""
    before = out.read_bytes()
    assert main(["fk", "rs10n", "--joints-file", str(joints), "--out", str(out)]) == 2  # exists: --force
    assert "already exists" in capsys.readouterr().err and out.read_bytes() == before
    assert main(["fk", "rs10n", "--joints-file", str(joints), "--out", str(out), "--force", "--precision", "3"]) == 0
    assert out.read_bytes() != before and not list(tmp_path.glob(".*partial*"))


@pytest.mark.parametrize("header, row, message", [
    ("q1_deg,q2_deg,q3_deg,q4_deg,q5_deg", "0,0,0,0,0", "has 5 joint columns (q1..q5) but robot 'Kawasaki RS10N' has 6"),
    ("q1_deg,q2_deg,q4_deg,q5_deg,q6_deg", "0,0,0,0,0", "missing joint column(s) q3"),
    ("x_mm,y_mm,z_mm", "0,0,0", "no joint columns"),
    ("q1_deg,q2_deg,q3_deg,q4_deg,q5_deg,q6_deg", "", "no data rows"),
    ("q1_deg,q2_deg,q3_deg,q4_deg,q5_deg,q6_deg", "0,0,0,0,0,9000", "column 'q6_deg': 9000 is impossible"),
    ("q1_deg,q2_deg,q3_deg,q4_deg,q5_deg,q6_deg", "0,0,x,0,0,0", "data row 1 (file line 2), column 'q3_deg'"),
    ("q1_deg,q2_deg,q3_deg,q4_deg,q5_deg,q6_deg", "0,0,nan,0,0,0", "is not a finite number"),
    ("q1_deg,q2_rad,q3_deg,q4_deg,q5_deg,q6_deg", "0,0,0,0,0,0", "mixed angle units"),
    ("q1_mm,q2_deg,q3_deg,q4_deg,q5_deg,q6_deg", "0,0,0,0,0,0", "joint 1 of robot 'Kawasaki RS10N' is revolute"),
])
def test_bad_joints_files_exit_2_naming_the_fault(tmp_path, capsys, header, row, message):
    path = tmp_path / "bad.csv"
    path.write_text(f"{header}\n{row}\n")
    assert main(["fk", "rs10n", "--joints-file", str(path)]) == 2
    err = capsys.readouterr().err
    assert message in err and "bad.csv" in err


def test_the_joints_reader_is_the_datasets_and_ignores_other_columns(tmp_path):
    """read_joints reads the joint columns of a measurement file exactly as read_dataset does."""
    data = EXAMPLES / "ur5-tracker" / "identification.csv"
    np.testing.assert_array_equal(read_joints(data, "ur5"), read_dataset(data, "ur5").joints)
    path = tmp_path / "named.csv"
    path.write_text("name,q2_rad,q1_rad,comment\nA,0.5,0.25,first\n")
    ur5 = load_robot("ur5")
    with pytest.raises(DatasetError, match=r"file has 2 joint columns \(q1..q2\) but robot 'Universal Robots UR5' has 6"):
        read_joints(path, ur5)
    path.write_text("name,q2_rad,q1_rad,q3_rad,q4_rad,q5_rad,q6_rad,comment\nA,2,1,3,4,5,6,first\nB,-1,-2,0,0,0,0,\n")
    np.testing.assert_array_equal(read_joints(path, ur5), [[1, 2, 3, 4, 5, 6], [-2, -1, 0, 0, 0, 0]])


def test_a_missing_joints_file_is_named_as_one(tmp_path, capsys):
    assert main(["fk", "rs10n", "--joints-file", str(tmp_path / "nope.csv")]) == 2
    assert "joints file" in capsys.readouterr().err


def test_out_needs_a_joints_file_and_one_configuration_source_only(tmp_path, capsys):
    assert main(["fk", "rs10n", "--joints", "0,0,0,0,0,0", "--out", str(tmp_path / "x.csv")]) == 2
    assert "--out needs --joints-file" in capsys.readouterr().err
    assert main(["fk", "rs10n", "--joints", "0,0,0,0,0,0", "--joints-file", "j.csv"]) == 2
    assert "not allowed with argument --joints" in capsys.readouterr().err
