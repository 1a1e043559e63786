"""Robot files always read back: any robot the reader accepts is written and read back equal."""

from __future__ import annotations

import re

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from kincal.model.robot import RobotError
from kincal.formats.robots import load_robot
from kincal.formats.robot_file import (
    read_robot_file,
    robot_from_dict,
    robot_to_toml,
    write_robot_file,
)

finite = st.floats(-1e6, 1e6, allow_nan=False, allow_infinity=False)
angle = st.floats(-7.0, 7.0, allow_nan=False, allow_infinity=False)
text = st.text(max_size=12)


@st.composite
def robot_tables(draw):
    """A robot-file table in rad/mm, with arbitrary strings (most with control characters are refused)."""
    n = draw(st.integers(1, 7))
    types = draw(st.lists(st.sampled_from("RP"), min_size=n, max_size=n))
    convention = draw(st.sampled_from(["modified", "standard"]))
    joints = []
    hayati_ok = convention == "modified"
    for i, kind in enumerate(types):
        lo = draw(finite)
        joint = {"type": kind, "alpha": draw(angle), "a": draw(finite), "d": draw(finite), "theta": draw(angle),
                 "limits": [lo, lo + abs(draw(finite))]}
        if hayati_ok and i >= 1 and kind == "R" and draw(st.booleans()):
            joint.update(hayati=True, beta=draw(angle))
        joints.append(joint)
    rotation = draw(st.lists(angle, min_size=3, max_size=3))
    data = {"name": draw(text), "convention": convention, "length_unit": "mm", "angle_unit": "rad",
            "source": draw(text), "joints": joints,
            "base": {"translation": [draw(finite) for _ in range(3)], "rpy": rotation},
            "smr": {"position": [draw(finite) for _ in range(3)]}}
    notes = draw(st.dictionaries(text, text, max_size=3))
    if notes:
        data["notes"] = notes
    revolute = [i + 1 for i, t in enumerate(types) if t == "R"]
    if revolute and draw(st.booleans()):
        chosen = draw(st.lists(st.sampled_from(revolute), min_size=1, unique=True))
        data["compliance"] = {"model": "gravity-lever", "joints": chosen,
                              "k_rad_per_m": [draw(st.floats(-1e-2, 1e-2)) for _ in chosen]}
    return data


def _same(a, b) -> None:
    assert (a.name, a.convention, a.joint_types, a.source, a.notes, a.hayati, a.compliance) == \
        (b.name, b.convention, b.joint_types, b.source, b.notes, b.hayati, b.compliance)
    for field in ("dh", "joint_limits", "base", "flange", "smr", "beta"):
        np.testing.assert_array_equal(getattr(a, field), getattr(b, field), err_msg=field)  # parsing, not arithmetic


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(robot_tables())
def test_any_accepted_robot_reads_back_equal(tmp_path_factory, table):
    try:
        robot = robot_from_dict(table)
    except RobotError:
        assume(False)
    path = tmp_path_factory.mktemp("rt") / "robot.toml"
    write_robot_file(robot, path, angle_unit="rad", length_unit="mm")
    _same(robot, read_robot_file(path))
    # in degrees (the default units) the angles come back to rounding
    again = robot_from_dict(__import__("tomllib").loads(robot_to_toml(robot)))
    np.testing.assert_allclose(again.dh, robot.dh, rtol=1e-15, atol=1e-15)


@pytest.mark.parametrize("field, value", [("name", "arm\r"), ("name", "a\u001fb"), ("source", "x\u2028y"),
                                          ("notes key", "a\tb"), ("notes", "fine\u0000")])
def test_control_characters_are_refused_with_the_field_named(field, value):
    table = {"name": "arm", "convention": "modified",
             "joints": [{"alpha": 0.0, "a": 0.0, "d": 0.0, "limits": [-1.0, 1.0]}]}
    if field == "notes key":
        table["notes"] = {value: "x"}
        where = "[notes] key"
    elif field == "notes":
        table["notes"] = {"joint_limits": value}
        where = "[notes] joint_limits"
    else:
        table[field] = value
        where = field
    with pytest.raises(RobotError, match=re.escape(where) + ".*control character"):
        robot_from_dict(table)


def test_tabs_and_newlines_are_fine_in_texts():
    table = {"name": "arm", "convention": "modified", "source": "line 1\nline\t2", "notes": {"a b": "x\ny"},
             "joints": [{"alpha": 0.0, "a": 0.0, "d": 0.0, "limits": [-1.0, 1.0]}]}
    robot = robot_from_dict(table)
    assert robot_from_dict(__import__("tomllib").loads(robot_to_toml(robot))).notes == {"a b": "x\ny"}


def test_a_name_must_be_a_string():
    with pytest.raises(RobotError, match="name must be a string"):
        robot_from_dict({"name": 5, "convention": "modified",
                         "joints": [{"alpha": 0.0, "a": 0.0, "d": 0.0, "limits": [-1.0, 1.0]}]})


def test_compliance_table_is_checked(tmp_path):
    robot = load_robot("ur10").replace(compliance={2: 1e-4, 3: -2e-5})
    path = write_robot_file(robot, tmp_path / "c.toml")
    assert read_robot_file(path).compliance == {2: 1e-4, 3: -2e-5}
    text = path.read_text()
    for bad, message in ((text.replace('"gravity-lever"', '"spring"'), "model 'spring'"),
                         (text.replace("joints = [\n    2,", "joints = [\n    9,"), "compliance joint 9"),
                         (text.replace("k_rad_per_m", "k"), "unknown key")):
        (tmp_path / "bad.toml").write_text(bad)
        with pytest.raises(RobotError, match=message):
            read_robot_file(tmp_path / "bad.toml")


def test_urdf_name_with_a_control_character_is_refused(tmp_path):
    from kincal.formats.urdf import robot_to_urdf

    text = robot_to_urdf(load_robot("ur5")).replace('<robot name="Universal Robots UR5"', '<robot name="UR5&#13;"')
    path = tmp_path / "arm.urdf"
    path.write_text(text, encoding="utf-8")
    with pytest.raises(RobotError, match=r"robot name.*control character '\\r'"):
        load_robot(path)


def test_export_urdf_of_a_compliant_robot_says_what_urdf_cannot_hold(tmp_path, capsys):
    from kincal.cli import main

    robot = load_robot("ur10").replace(compliance={2: 1e-4})
    source = write_robot_file(robot, tmp_path / "arm.toml")
    assert main(["export", str(source), "--format", "urdf", "--out", str(tmp_path / "arm.urdf")]) == 0
    err = capsys.readouterr().err
    assert "gravity compliance" in err and "arm.urdf.kincal.toml" in err
    assert read_robot_file(tmp_path / "arm.urdf.kincal.toml").compliance == {2: 1e-4}
    # a rigid robot: no warning, no sidecar
    assert main(["export", "ur10", "--format", "urdf", "--out", str(tmp_path / "rigid.urdf")]) == 0
    assert "warning" not in capsys.readouterr().err and not (tmp_path / "rigid.urdf.kincal.toml").exists()


def test_fk_applies_the_compliance(tmp_path, capsys):
    from kincal.cli import main

    path = write_robot_file(load_robot("ur10").replace(compliance={2: 1e-3}), tmp_path / "arm.toml")
    assert main(["fk", str(path), "--joints", "0,-90,0,0,0,0", "--angle-unit", "deg"]) == 0
    compliant = capsys.readouterr().out
    assert main(["fk", "ur10", "--joints", "0,-90,0,0,0,0", "--angle-unit", "deg"]) == 0
    rigid = capsys.readouterr().out
    assert "gravity compliance" in compliant and compliant.splitlines()[-1] != rigid.splitlines()[-1]
