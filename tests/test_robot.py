"""Robot descriptions and robot files (kincal.model.robot, kincal.formats.robot_file)."""

import numpy as np
import pytest

import kincal
from kincal.model.robot import RobotError
from kincal.formats.robots import builtin_robot_names, load_robot
from kincal.formats.robot_file import read_robot_file, robot_to_toml, write_robot_file

RS10N = kincal.rs10n()


def test_rs10n_parameter_vector_follows_memoir_order():
    names = RS10N.parameter_names
    assert names[:6] == tuple(f"alpha{i}" for i in range(6))
    assert names[6:12] == tuple(f"a{i}" for i in range(6))
    assert names[12:18] == tuple(f"d{i}" for i in range(1, 7))
    assert names[18:] == tuple(f"theta{i}" for i in range(1, 7))
    nominal = RS10N.nominal_parameters
    assert nominal[RS10N.parameter_index("a2")] == 650.7
    assert nominal[RS10N.parameter_index("d4")] == 700.2
    assert nominal[RS10N.parameter_index("alpha1")] == pytest.approx(-np.pi / 2)
    assert RS10N.parameter_units[:6] == ("rad",) * 6 and RS10N.parameter_units[6] == "mm"


def test_rs10n_provenance_is_stated():
    assert "Table 2" in RS10N.source
    assert "Assumed" in RS10N.notes["joint_limits"]
    assert "Assumed" in RS10N.notes["smr"]
    assert "rs10n" in builtin_robot_names()
    # The SMR sits off the joint-6 axis (z6), so dtheta6 is observable.
    assert np.hypot(*RS10N.smr[:2]) > 0


def test_deviation_dicts_round_trip():
    x = np.arange(24) * 0.001
    assert np.array_equal(RS10N.deviations_from_dict(RS10N.deviations_to_dict(x)), x)
    with pytest.raises(KeyError, match="no parameter 'd0'"):
        RS10N.deviations_from_dict({"d0": 1.0})


def test_with_deviations_adds_to_the_table():
    x = np.zeros(24)
    x[RS10N.parameter_index("d4")] = 1.5
    calibrated = RS10N.with_deviations(x)
    assert calibrated.dh[3, 2] == pytest.approx(701.7)
    assert calibrated.name.endswith("(calibrated)")
    q = np.random.default_rng(0).uniform(-1, 1, (4, 6))
    np.testing.assert_allclose(kincal.smr_positions(calibrated, q), kincal.smr_positions(RS10N, q, x), atol=1e-12)


def test_within_limits():
    q = np.zeros((3, 6))
    q[1, 1] = np.deg2rad(150)  # JT2 upper limit is +145 deg
    q[2, 4] = np.deg2rad(-145)  # exactly on the limit is inside
    assert RS10N.within_limits(q).tolist() == [True, False, True]


def test_robot_is_immutable():
    with pytest.raises(ValueError):
        RS10N.dh[0, 0] = 1.0


@pytest.mark.parametrize("angle_unit, length_unit", [("rad", "mm"), ("deg", "mm"), ("deg", "m")])
def test_robot_file_round_trip(tmp_path, angle_unit, length_unit):
    rng = np.random.default_rng(4)
    base = np.eye(4)
    c, s = np.cos(0.3), np.sin(0.3)
    base[:3, :3] = [[c, -s, 0], [s, c, 0], [0, 0, 1]]
    base[:3, 3] = [1200.5, -300.25, 15.0]
    robot = RS10N.with_deviations(rng.normal(scale=0.01, size=24), name="RS10N #4711").replace(base=base)
    path = write_robot_file(robot, tmp_path / "arm.toml", angle_unit=angle_unit, length_unit=length_unit)
    back = read_robot_file(path)
    exact = angle_unit == "rad" and length_unit == "mm"
    compare = np.testing.assert_array_equal if exact else (lambda a, b: np.testing.assert_allclose(a, b, rtol=1e-14, atol=1e-12))
    for field in ("dh", "joint_limits", "base", "flange", "smr"):
        compare(getattr(back, field), getattr(robot, field))
    assert (back.name, back.convention, back.joint_types, back.source, back.notes) == (
        robot.name, robot.convention, robot.joint_types, robot.source, robot.notes)
    assert load_robot(str(path)).name == "RS10N #4711"


def _write(tmp_path, text):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    return path


GOOD = robot_to_toml(RS10N)


@pytest.mark.parametrize(
    "edit, message",
    [
        (lambda t: t.replace('convention = "modified"', 'convention = "craig"'), "unknown DH convention 'craig'"),
        (lambda t: t.replace("a = 650.7", 'a = "650.7"'), "joint 3 a must be a number"),
        (lambda t: t.replace("d = 700.2\n", ""), "joint 4: missing required key 'd'"),
        (lambda t: t.replace("limits = [\n    -163.0,\n    150.0,\n]", "limits = [150.0, -163.0]"),
         r"joint 3 limits \[150\.0, -163\.0\] must be \[lower, upper\]"),  # in the file's units (deg)
        (lambda t: t.replace('type = "R"', 'type = "X"', 1), "joint 1: type 'X'"),
        (lambda t: t.replace('angle_unit = "deg"', 'angle_unit = "grad"'), "unknown angle unit 'grad'"),
        (lambda t: t + "\ncolour = 'orange'\n", r"\[smr\]: unknown key\(s\) \['colour'\]"),
        (lambda t: t.replace("source =", "colour = 'orange'\nsource ="), r"unknown key\(s\) \['colour'\]"),
        (lambda t: t.replace("[smr]\nposition = [\n    30.0,\n    20.0,\n    50.0,\n]", "[smr]\nposition = [30.0, 20.0]"),
         r"\[smr\] position"),
        (lambda t: t.replace('name = "Kawasaki RS10N"', "name = [unclosed"), "not valid TOML"),
        (lambda t: t.replace('schema = "kincal-robot/2"', 'schema = "kincal-robot/9"'), "schema"),
        (lambda t: t.replace("alpha = 90.0\na = 0.0\nd = 88.0", "alpha = nan\na = 0.0\nd = 88.0"), "joint 6 alpha must be finite"),
    ],
)
def test_malformed_robot_files_name_the_fault(tmp_path, edit, message):
    edited = edit(GOOD)
    assert edited != GOOD
    path = _write(tmp_path, edited)
    with pytest.raises(RobotError, match=message) as info:
        read_robot_file(path)
    assert "bad.toml" in str(info.value)


def test_bad_frame_in_robot_file(tmp_path):
    text = GOOD + "\n[base]\nmatrix = [[1,0,0,0],[0,1,0,0],[0,0,2,0],[0,0,0,1]]\n"
    # The [base] table must come before [smr]'s keys would swallow it: write it as a separate table.
    with pytest.raises(RobotError, match="base.*not a proper rotation"):
        read_robot_file(_write(tmp_path, text))


def test_unknown_robot_names():
    with pytest.raises(RobotError, match="unknown robot 'puma9000'.*rs10n"):
        load_robot("puma9000")
    with pytest.raises(RobotError, match="does not exist"):
        load_robot("no/such/file.toml")


def test_robot_validation_errors():
    with pytest.raises(RobotError, match=r"shape \(n_joints, 4\)"):
        kincal.Robot("x", "modified", np.zeros((3, 3)), "RRR", np.zeros((3, 2)))
    with pytest.raises(RobotError, match="joint_types"):
        kincal.Robot("x", "modified", np.zeros((3, 4)), "RRQ", np.zeros((3, 2)))
    with pytest.raises(RobotError, match=r"joint_limits must have shape \(3, 2\)"):
        kincal.Robot("x", "modified", np.zeros((3, 4)), "RRR", np.zeros((2, 2)))


def test_ur5_standard_dh_example():
    """The shipped standard-DH example: UR5 zero pose is the well-known (-817.25, -191.45, -5.491) mm."""
    from kincal.model.conventions import to_modified

    ur5 = load_robot("ur5")
    assert ur5.convention == "standard" and "Universal Robots" in ur5.source
    flange = kincal.forward_kinematics(ur5, np.zeros(6))[0]
    np.testing.assert_allclose(flange[:3, 3], [-817.25, -191.45, -5.491], atol=1e-9)
    q = np.random.default_rng(0).uniform(-3, 3, (20, 6))
    np.testing.assert_allclose(kincal.smr_positions(to_modified(ur5), q), kincal.smr_positions(ur5, q), atol=1e-9)
