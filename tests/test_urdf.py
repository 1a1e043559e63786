"""URDF export checked against an independent URDF library (yourdfpy), and URDF import."""

from __future__ import annotations

import math

import numpy as np
import pytest
import yourdfpy

from kincal.kinematics import forward_kinematics, smr_positions
from kincal.orientation import matrix_to_rpy, rpy_to_matrix
from kincal.robot import Robot, load_robot
from kincal.urdf import (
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


def _yourdfpy_smr(path, q, names, joint_types=None):
    """SMR positions [mm] by yourdfpy; prismatic joint values go in as metres."""
    model = yourdfpy.URDF.load(str(path), build_scene_graph=True, load_meshes=False)
    assert list(model.actuated_joint_names) == names
    to_urdf = np.array([1.0 if t == "R" else 1e-3 for t in (joint_types or "R" * len(names))])
    out = np.empty((q.shape[0], 3))
    for k in range(q.shape[0]):
        model.update_cfg(dict(zip(names, q[k] * to_urdf)))
        out[k] = model.get_transform("smr", "world")[:3, 3] * 1000.0  # m -> mm
    return out


@pytest.mark.parametrize("name", list(robots()))
def test_yourdfpy_gives_kincal_smr_positions(name, tmp_path):
    robot = robots()[name]
    path = write_urdf(robot, tmp_path / f"{name}.urdf")
    q = _configurations(robot, np.random.default_rng(11))
    expected = smr_positions(robot, q)
    got = _yourdfpy_smr(path, q, [f"joint{i + 1}" for i in range(robot.n_joints)], robot.joint_types)
    difference = np.abs(got - expected).max()
    assert difference < TOLERANCE_MM, f"{name}: yourdfpy differs from kincal by {difference:.3g} mm"


@pytest.mark.parametrize("name", list(robots()))
def test_flange_and_world_links(name, tmp_path):
    robot = robots()[name]
    path = write_urdf(robot, tmp_path / "arm.urdf")
    model = yourdfpy.URDF.load(str(path), build_scene_graph=True, load_meshes=False)
    assert model.base_link == "world"
    assert {"world", "flange", "smr"} <= set(model.link_map)
    q = _configurations(robot, np.random.default_rng(5), m=20)
    flange = forward_kinematics(robot, q)
    for k in range(q.shape[0]):
        model.update_cfg(dict(zip(model.actuated_joint_names, q[k])))
        got = model.get_transform("flange", "world").copy()
        got[:3, 3] *= 1000.0
        np.testing.assert_allclose(got, flange[k], atol=1e-10)
    for i in range(robot.n_joints):
        joint = model.joint_map[f"joint{i + 1}"]
        assert joint.type == ("revolute" if robot.joint_types[i] == "R" else "prismatic")
        assert joint.limit.lower == robot.joint_limits[i, 0] and joint.limit.upper == robot.joint_limits[i, 1]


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


def test_prismatic_joint(tmp_path):
    robot = Robot(name="RPR", convention="standard", dh=[[math.pi / 2, 100.0, 300.0, 0.0],
                                                           [-math.pi / 2, 0.0, 50.0, 0.2],
                                                           [0.0, 80.0, 40.0, 0.0]],
                  joint_types="RPR", joint_limits=[[-3, 3], [0, 500], [-3, 3]], smr=[10.0, 5.0, 20.0])
    path = write_urdf(robot, tmp_path / "rpr.urdf")
    q = _configurations(robot, np.random.default_rng(8), m=200)
    got = _yourdfpy_smr(path, q, ["joint1", "joint2", "joint3"], "RPR")
    assert np.abs(got - smr_positions(robot, q)).max() < TOLERANCE_MM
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
    q = np.random.default_rng(4).uniform(-2, 2, size=(500, 4))
    model = yourdfpy.URDF.load(str(path), build_scene_graph=True, load_meshes=False)
    expected = np.empty((500, 3))
    for k in range(500):
        model.update_cfg(dict(zip(["j1", "j2", "j3", "j4"], q[k])))
        expected[k] = model.get_transform("tool0", "base_link")[:3, 3] * 1000.0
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
