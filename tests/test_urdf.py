"""URDF export checked against an independent URDF library (yourdfpy), and URDF import.

yourdfpy's values are stored in ``tests/data/urdf_yourdfpy.json`` (computed once by
``tests/data/make_urdf_reference.py``, which names the version and date): the tests check that
kincal still writes the URDF yourdfpy read and still computes the positions yourdfpy gave.
"""

from __future__ import annotations

import functools
import json
import math
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

from kincal.model.kinematics import forward_kinematics, smr_positions
from kincal.model.orientation import matrix_to_rpy, rpy_to_matrix
from kincal.model.robot import Robot
from kincal.formats.robots import load_robot
from kincal.formats.urdf import (
    URDFError,
    parse_urdf,
    read_urdf,
    robot_to_urdf,
    urdf_forward,
    write_urdf,
)

TOLERANCE_MM = 1e-9


def ur10() -> Robot:
    """UR10 (CB3), Universal Robots' published DH table (standard convention), mm."""
    deg = math.radians
    dh = [[deg(90), 0.0, 127.3, 0.0], [0.0, -612.0, 0.0, 0.0], [0.0, -572.3, 0.0, 0.0],
          [deg(90), 0.0, 163.941, 0.0], [deg(-90), 0.0, 115.7, 0.0], [0.0, 0.0, 92.2, 0.0]]
    return Robot(name="Universal Robots UR10", convention="standard", dh=dh, joint_types="RRRRRR",
                 joint_limits=[[-2 * math.pi, 2 * math.pi]] * 6, smr=[40.0, 0.0, 60.0])


def calibrated_rs10n() -> Robot:
    """An RS10N with a tracker base frame, Hayati joint 3, deviations on every parameter and an SMR offset."""
    rng = np.random.default_rng(3)
    nominal = load_robot("rs10n").replace(hayati=(3,))
    scale = np.concatenate([np.full(6, 2e-4), np.full(6, 0.3), np.full(6, 0.3), np.full(6, 2e-4)])
    scale[14] = 2e-4  # the d3 slot holds beta2 [rad] at the Hayati joint
    deviations = rng.normal(size=24) * scale
    base = np.eye(4)
    base[:3, :3] = rpy_to_matrix([0.03, -0.02, 2.1])
    base[:3, 3] = [2500.0, -800.0, -350.0]
    flange = np.eye(4)
    flange[:3, :3] = rpy_to_matrix([0.001, -0.002, 0.3])
    flange[:3, 3] = [0.2, -0.1, 0.05]
    return nominal.with_deviations(deviations).replace(base=base, flange=flange, smr=[31.2, 18.7, 52.4])


def robots():
    return {
        "rs10n": load_robot("rs10n"),
        "ur5": load_robot("ur5"),
        "ur10": ur10(),
        "calibrated-rs10n": calibrated_rs10n(),
    }


def _configurations(robot, rng, m=1000):
    low = np.maximum(robot.joint_limits[:, 0], -2 * math.pi)
    high = np.minimum(robot.joint_limits[:, 1], 2 * math.pi)
    return rng.uniform(low, high, size=(m, robot.n_joints))


@functools.cache
def yourdfpy_reference() -> dict:
    """yourdfpy's values for the cases below (see ``tests/data/make_urdf_reference.py``)."""
    return json.loads((Path(__file__).parent / "data" / "urdf_yourdfpy.json").read_text())


def _numbers(value: str):
    try:
        return [float(x) for x in value.split()]
    except ValueError:
        return None


def assert_same_urdf(text: str, reference: str) -> None:
    """Same elements, attributes and text as the URDF yourdfpy read; numbers [m, rad] within 1e-12.

    (1e-12 m is ``TOLERANCE_MM``: the numbers are computed, so rounding may differ across CPUs.)
    """
    def walk(a, b, where):
        assert a.tag == b.tag, f"{where}: <{a.tag}> instead of <{b.tag}>"
        assert set(a.attrib) == set(b.attrib), f"{where}/{a.tag}: attributes {sorted(a.attrib)} != {sorted(b.attrib)}"
        for key, value in a.attrib.items():
            x, y = _numbers(value), _numbers(b.attrib[key])
            if x is None or y is None or len(x) != len(y):
                assert value == b.attrib[key], f"{where}/{a.tag}@{key}: {value!r} != {b.attrib[key]!r}"
            else:
                np.testing.assert_allclose(x, y, rtol=1e-12, atol=1e-12, err_msg=f"{where}/{a.tag}@{key}")
        assert (a.text or "").strip() == (b.text or "").strip(), f"{where}/{a.tag}: text differs"
        assert len(a) == len(b), f"{where}/{a.tag}: {len(a)} children instead of {len(b)}"
        for k, (ca, cb) in enumerate(zip(a, b)):
            walk(ca, cb, f"{where}/{a.tag}[{k}]")
    walk(ET.fromstring(text), ET.fromstring(reference), "")


@pytest.mark.parametrize("name", list(robots()))
def test_yourdfpy_gives_kincal_smr_positions(name):
    robot = robots()[name]
    reference = yourdfpy_reference()["arms"][name]
    assert_same_urdf(robot_to_urdf(robot), reference["urdf"])
    q = np.array(reference["q"])
    assert q.shape == (1000, robot.n_joints)
    difference = np.abs(np.array(reference["smr_mm"]) - smr_positions(robot, q)).max()
    assert difference < TOLERANCE_MM, f"{name}: yourdfpy differs from kincal by {difference:.3g} mm"


@pytest.mark.parametrize("name", list(robots()))
def test_flange_and_world_links(name, tmp_path):
    robot = robots()[name]
    path = write_urdf(robot, tmp_path / "arm.urdf")
    tree = ET.parse(path).getroot()
    children = {joint.find("child").get("link") for joint in tree.iter("joint")}
    assert [link.get("name") for link in tree.iter("link") if link.get("name") not in children] == ["world"]
    assert {"world", "flange", "smr"} <= {link.get("name") for link in tree.iter("link")}
    reference = yourdfpy_reference()["arms"][name]
    assert_same_urdf(path.read_text(), reference["urdf"])
    q = np.array(reference["flange_q"])
    assert q.shape == (20, robot.n_joints)
    np.testing.assert_allclose(np.array(reference["flange"]), forward_kinematics(robot, q), atol=1e-10)
    joints = {joint.get("name"): joint for joint in tree.iter("joint")}
    for i in range(robot.n_joints):
        joint = joints[f"joint{i + 1}"]
        assert joint.get("type") == ("revolute" if robot.joint_types[i] == "R" else "prismatic")
        limit = joint.find("limit")
        assert float(limit.get("lower")) == robot.joint_limits[i, 0]
        assert float(limit.get("upper")) == robot.joint_limits[i, 1]


def test_full_precision_numbers(tmp_path):
    robot = calibrated_rs10n()
    text = robot_to_urdf(robot)
    assert repr(float(robot.base[0, 3] / 1000.0)) in text  # metres, repr floats


@pytest.mark.parametrize("name", list(robots()))
def test_read_back_same_positions(name, tmp_path):
    robot = robots()[name]
    path = write_urdf(robot, tmp_path / "arm.urdf")
    back = read_urdf(path)
    q = _configurations(robot, np.random.default_rng(2))
    assert np.abs(smr_positions(back, q) - smr_positions(robot, q)).max() < TOLERANCE_MM
    np.testing.assert_array_equal(back.joint_limits, robot.joint_limits)
    assert back.joint_types == robot.joint_types


def test_modified_dh_reads_back_to_the_same_table(tmp_path):
    robot = load_robot("rs10n")
    back = read_urdf(write_urdf(robot, tmp_path / "rs10n.urdf"))
    np.testing.assert_allclose(back.dh, robot.dh, atol=1e-12)
    np.testing.assert_allclose(back.base, robot.base, atol=1e-12)
    np.testing.assert_allclose(back.smr, robot.smr, atol=1e-12)


def test_hayati_joint_is_recovered(tmp_path):
    robot = calibrated_rs10n()
    back = read_urdf(write_urdf(robot, tmp_path / "arm.urdf"))
    assert back.hayati == (3,)
    assert back.beta[2] == pytest.approx(robot.beta[2], abs=1e-9)


def test_kincal_accepts_a_urdf_as_robot(tmp_path):
    path = write_urdf(load_robot("ur5"), tmp_path / "ur5.urdf")
    robot = load_robot(path)
    assert robot.name == "Universal Robots UR5"
    assert load_robot(str(path)).n_joints == 6


def rpr() -> Robot:
    """A revolute-prismatic-revolute arm (standard DH, mm)."""
    return Robot(name="RPR", convention="standard", dh=[[math.pi / 2, 100.0, 300.0, 0.0],
                                                         [-math.pi / 2, 0.0, 50.0, 0.2],
                                                         [0.0, 80.0, 40.0, 0.0]],
                 joint_types="RPR", joint_limits=[[-3, 3], [0, 500], [-3, 3]], smr=[10.0, 5.0, 20.0])


def test_prismatic_joint(tmp_path):
    robot = rpr()
    path = write_urdf(robot, tmp_path / "rpr.urdf")
    reference = yourdfpy_reference()["arms"]["rpr"]
    assert_same_urdf(path.read_text(), reference["urdf"])
    q = np.array(reference["q"])  # the prismatic joint in mm (yourdfpy was given metres)
    assert q.shape == (200, 3)
    assert np.abs(np.array(reference["smr_mm"]) - smr_positions(robot, q)).max() < TOLERANCE_MM
    back = read_urdf(path)
    assert np.abs(smr_positions(back, q) - smr_positions(robot, q)).max() < TOLERANCE_MM


VENDOR_URDF = """<?xml version="1.0"?>
<robot name="vendor arm">
  <link name="base_link"/><link name="shoulder"/><link name="upper_arm"/><link name="forearm"/>
  <link name="wrist"/><link name="tool0"/><link name="camera"/>
  <joint name="j1" type="revolute"><parent link="base_link"/><child link="shoulder"/>
    <origin xyz="0 0 0.4" rpy="0 0 0.3"/><axis xyz="0 0 1"/><limit lower="-3" upper="3" effort="1" velocity="1"/></joint>
  <joint name="j2" type="revolute"><parent link="shoulder"/><child link="upper_arm"/>
    <origin xyz="0.1 0.05 0.0" rpy="1.5707963267948966 0 0"/><axis xyz="0 -1 0"/><limit lower="-2" upper="2" effort="1" velocity="1"/></joint>
  <joint name="j3" type="continuous"><parent link="upper_arm"/><child link="forearm"/>
    <origin xyz="0.6 0.01 0.02" rpy="0.1 0.2 0.3"/><axis xyz="0.6 0.8 0"/></joint>
  <joint name="j4" type="revolute"><parent link="forearm"/><child link="wrist"/>
    <origin xyz="0.05 0.5 -0.03" rpy="-0.4 0.1 1.2"/><axis xyz="1 0 0"/><limit lower="-3" upper="3" effort="1" velocity="1"/></joint>
  <joint name="flange_fixed" type="fixed"><parent link="wrist"/><child link="tool0"/>
    <origin xyz="0.1 0 0.02" rpy="0 1.5707963267948966 0"/></joint>
  <joint name="cam" type="fixed"><parent link="wrist"/><child link="camera"/><origin xyz="0 0.1 0"/></joint>
</robot>
"""


def test_vendor_style_urdf_with_arbitrary_frames_and_axes(tmp_path):
    path = tmp_path / "vendor.urdf"
    path.write_text(VENDOR_URDF)
    robot = read_urdf(path, tip="tool0")
    assert robot.n_joints == 4 and robot.convention == "modified"
    reference = yourdfpy_reference()["vendor"]
    assert reference["urdf"] == VENDOR_URDF
    q = np.array(reference["q"])
    assert q.shape == (500, 4)
    expected = np.array(reference["tool0_mm"])  # yourdfpy's tool0 in base_link [mm]
    assert np.abs(smr_positions(robot, q) - expected).max() < TOLERANCE_MM
    np.testing.assert_allclose(urdf_forward(parse_urdf(path, tip="tool0"), q)[:, :3, 3], expected, atol=TOLERANCE_MM)


def test_several_leaves_need_a_tip(tmp_path):
    path = tmp_path / "vendor.urdf"
    path.write_text(VENDOR_URDF)
    with pytest.raises(URDFError, match="several leaves"):
        read_urdf(path)


@pytest.mark.parametrize("rpy", [(0.3, math.pi / 2, -1.1), (0.3, -math.pi / 2, 2.0), (1.0, 0.2, -3.0),
                                 (0.0, math.pi / 2 - 1e-9, 0.5)])
def test_rpy_reproduces_the_rotation_at_gimbal_lock(rpy):
    rotation = rpy_to_matrix(rpy)
    np.testing.assert_allclose(rpy_to_matrix(matrix_to_rpy(rotation)), rotation, atol=2e-16 * 8)


@pytest.mark.parametrize("text, match", [
    ("<robot><link name='a'/><link name='b'/></robot>", "one root link"),
    ("<robot", "not valid XML"),
    ("<robot name='x'><link name='a'/><link name='b'/><joint name='j' type='revolute'><parent link='a'/>"
     "<child link='b'/><axis xyz='0 0 1'/></joint></robot>", "needs <limit"),
    ("<robot name='x'><link name='a'/><link name='b'/><joint name='j' type='floating'><parent link='a'/>"
     "<child link='b'/></joint></robot>", "floating"),
    ("<robot name='x'><link name='a'/><link name='b'/><joint name='j' type='revolute'><parent link='a'/>"
     "<child link='b'/><origin xyz='0 nan 0'/><limit lower='-1' upper='1'/></joint></robot>", "origin xyz"),
])
def test_bad_urdf_named_errors(tmp_path, text, match):
    path = tmp_path / "bad.urdf"
    path.write_text(text)
    with pytest.raises(URDFError, match=match) as info:
        read_urdf(path)
    assert "bad.urdf" in str(info.value)
