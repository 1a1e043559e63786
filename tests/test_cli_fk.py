"""``kincal fk`` and the command-line plumbing."""

import json
from pathlib import Path

import numpy as np
import pytest

from kincal.cli import main

REFERENCE = json.loads((Path(__file__).parent / "data" / "rs10n_fk_roboticstoolbox.json").read_text())


def test_fk_prints_transform_and_smr(capsys):
    case = REFERENCE["cases"][1]
    joints = ",".join(repr(v) for v in case["q_rad"])
    assert main(["fk", "rs10n", "--joints", joints, "--angle-unit", "rad", "--precision", "9"]) == 0
    out = capsys.readouterr().out
    printed = [float(v) for v in out.split("SMR position in base frame [mm]:")[1].strip(" []\n").split()]
    np.testing.assert_allclose(printed, case["p_smr_for_tool_30_20_50_mm"], atol=1e-8)
    assert f"{case['T_base_flange'][2][3]:.9f}" in out


def test_fk_degrees_by_default(capsys):
    from kincal import forward_kinematics, rs10n

    assert main(["fk", "rs10n", "--joints", "10,-90,30,0,45,0", "--precision", "9"]) == 0
    out = capsys.readouterr().out
    T = forward_kinematics(rs10n(), np.deg2rad([10, -90, 30, 0, 45, 0]))[0]
    for value in T[:3, 3]:
        assert f"{value:.9f}" in out


@pytest.mark.parametrize(
    "argv, message",
    [
        (["fk", "rs10n", "--joints", "0,0,0"], "has 3 values but robot"),
        (["fk", "rs10n", "--joints", "0,0,x,0,0,0"], "--joints: value 3 of '0,0,x,0,0,0' must be a number"),
        (["fk", "rs10n", "--joints", "0,0,nan,0,0,0"], "--joints: value 3 of '0,0,nan,0,0,0' must be a finite number"),
        (["fk", "nosuchrobot", "--joints", "0"], "unknown robot 'nosuchrobot'"),
    ],
)
def test_fk_bad_input_exit_2_with_message(capsys, argv, message):
    assert main(argv) == 2
    assert message in capsys.readouterr().err


def test_fk_with_robot_file_and_base(tmp_path, capsys):
    from kincal import rs10n, write_robot_file

    base = np.eye(4)
    base[:3, 3] = [1000.0, 0.0, 0.0]
    path = write_robot_file(rs10n().replace(base=base), tmp_path / "arm.toml")
    assert main(["fk", str(path), "--joints", "0,0,0,0,0,0"]) == 0
    out = capsys.readouterr().out
    assert "SMR position in world frame [mm]: [ 1780.200000" in out


def test_no_command_prints_help(capsys):
    assert main([]) == 2
    assert "COMMAND" in capsys.readouterr().out
