"""URDFs written with rounded angles (``rpy="0 1.5708 0"`` for π/2), as people write them by hand."""

import numpy as np
import pytest

from kincal.model.kinematics import joint_frames
from kincal.formats.urdf import parse_urdf, read_urdf, urdf_forward

LINKS = '<link name="base"/><link name="l1"/><link name="l2"/><link name="l3"/><link name="l4"/>'


def _joint(name, parent, child, xyz, rpy):
    return (f'<joint name="{name}" type="revolute"><parent link="{parent}"/><child link="{child}"/>'
            f'<origin xyz="{xyz}" rpy="{rpy}"/><axis xyz="0 0 1"/>'
            '<limit lower="-3" upper="3" effort="1" velocity="1"/></joint>')


@pytest.mark.parametrize("first_rpy", ["0 1.5708 0", "0 1.57079 0", "1.5708 0 0", "0 -1.5708 0", "0 1.5707963267948966 0"])
def test_a_first_joint_turned_by_a_rounded_right_angle_reads(tmp_path, first_rpy):
    """Issue 23: the first joint's axis turned by 1.5708 rad was refused as 'nearly parallel to the previous one'."""
    text = ('<?xml version="1.0"?><robot name="arm">' + LINKS
            + _joint("j1", "base", "l1", "0 0 0.1", first_rpy)
            + _joint("j2", "l1", "l2", "0.3 0 0", "1.5708 0 0")
            + _joint("j3", "l2", "l3", "0.3 0 0", "0 0 0")
            + _joint("j4", "l3", "l4", "0.2 0 0.05", "-1.5708 0 0") + "</robot>")
    path = tmp_path / "arm.urdf"
    path.write_text(text)
    robot = read_urdf(path)
    q = np.random.default_rng(0).uniform(-3, 3, size=(50, 4))
    ours = joint_frames(robot, q)[:, -1] @ robot.flange  # world to flange
    chain = parse_urdf(str(path))
    theirs = urdf_forward(chain, q, link=chain.flange)
    np.testing.assert_allclose(ours, theirs, rtol=0, atol=1e-9)  # mm
