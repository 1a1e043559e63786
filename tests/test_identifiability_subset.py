"""Minimal identifiable sets (QR with column pivoting), lever-arm scaling, null-space coordinates."""

from pathlib import Path

import numpy as np
import pytest

from kincal.analysis.identifiability import (
    analyse,
    identifiable_subset,
    lever_arm_scale,
    null_coordinates,
    projector,
)
from kincal.model.error_model import CalibrationModel
from kincal.simulation.configurations import random_configurations


@pytest.fixture(scope="module")
def poses(robot):
    return random_configurations(robot, 60, np.random.default_rng(7))


def _jacobian(robot, q):
    return CalibrationModel(robot, q).jacobian()


def test_plain_rs10n_drops_one_of_the_parallel_axis_offsets(robot, poses):
    subset = identifiable_subset(_jacobian(robot, poses), robot.parameter_names)
    assert subset.rank == 23 and len(subset.kept) == 23
    assert len(subset.dropped) == 1 and subset.dropped[0] in ("d2", "d3")
    assert subset.r_diagonal[23] < 1e-12 < subset.r_diagonal[22]
    kept = analyse(_jacobian(robot, poses)[..., subset.mask], subset.kept)
    assert kept.rank == 23 and kept.deficiency == 0


def test_hayati_model_keeps_all_24_parameters(robot, poses):
    hayati = robot.replace(hayati=(3,))
    plain = identifiable_subset(_jacobian(robot, poses), robot.parameter_names)
    subset = identifiable_subset(_jacobian(hayati, poses), hayati.parameter_names)
    assert plain.rank == 23
    assert subset.rank == 24 and subset.dropped == () and subset.mask.all()
    assert subset.r_diagonal[-1] > 1e-4


def test_smr_on_the_joint6_axis_drops_theta6_and_more(robot, poses):
    on_axis = robot.replace(smr=np.array([0.0, 0.0, 50.0]))
    J = _jacobian(on_axis, poses)
    subset = identifiable_subset(J, on_axis.parameter_names)
    info = analyse(J, on_axis.parameter_names)
    assert "theta6" in subset.dropped
    assert len(set(subset.dropped) & {"d2", "d3"}) == 1
    assert len(subset.dropped) == info.deficiency == 24 - subset.rank
    assert analyse(J[..., subset.mask], subset.kept).deficiency == 0


def test_subset_does_not_depend_on_units(robot, poses):
    J = _jacobian(robot, poses)
    units = np.where(np.array(robot.parameter_units) == "rad", 1e3, 1e-3)  # mrad and metres
    a = identifiable_subset(J, robot.parameter_names)
    b = identifiable_subset(J / units, robot.parameter_names)
    assert a.kept == b.kept and a.dropped == b.dropped


def test_lever_arm_scale(robot, poses):
    scale = lever_arm_scale(robot.parameter_units, 800.0)
    assert scale[robot.parameter_names.index("theta2")] == pytest.approx(1 / 800)
    assert scale[robot.parameter_names.index("a2")] == 1.0
    info = analyse(_jacobian(robot, poses), robot.parameter_names, scale=scale)
    assert info.rank == 23 and info.null_directions() == ["d2 - d3"]
    with pytest.raises(ValueError, match="unknown parameter unit"):
        lever_arm_scale(["mm", "deg"])
    with pytest.raises(ValueError, match="lever_arm must be a positive"):
        lever_arm_scale(["mm"], 0.0)


def test_null_coordinates_of_d2_and_d3(robot, poses):
    info = analyse(_jacobian(robot, poses), robot.parameter_names)
    i2, i3 = robot.parameter_names.index("d2"), robot.parameter_names.index("d3")
    rng = np.random.default_rng(8)
    x = rng.normal(size=(5, 24))
    c = null_coordinates(info, x)["coordinates"]
    assert c.shape == (5, 1)
    # equal column scales for d2 and d3 (identical columns): c = (d2 - d3) / 2
    np.testing.assert_allclose(c[:, 0], (x[:, i2] - x[:, i3]) / 2, atol=1e-9)
    np.testing.assert_allclose(null_coordinates(info, x @ projector(info).T)["coordinates"], 0, atol=1e-9)
    C = np.diag(rng.uniform(0.5, 2.0, 24))
    std = null_coordinates(info, x[0], C)["std"]
    assert std[0] == pytest.approx(np.sqrt(C[i2, i2] + C[i3, i3]) / 2, rel=1e-9)
    with pytest.raises(ValueError, match="x has 3 entries"):
        null_coordinates(info, np.zeros(3))


@pytest.mark.parametrize("robot_name", ["rs10n", "ur5", "ur10"])
def test_calibrate_and_chapter_5_select_the_same_parameters(robot_name):
    """One selector (issue 12): the own-arm workflow (kincal calibrate, kincal plan) and chapter 5's
    identifiable_subset keep the same parameters on the same data, ties (d2/d3) included."""
    from kincal.calibration.selection import select_parameters
    from kincal.model.error_model import CalibrationModel
    from kincal.formats.robots import load_robot
    from kincal.simulation.configurations import random_configurations

    robot = load_robot(robot_name)
    q = random_configurations(robot, 60, np.random.default_rng(4))
    for groups in (("dh",), ("dh", "smr", "base")):
        model = CalibrationModel(robot, q, identify=groups)
        J = model.jacobian()
        chapter5 = identifiable_subset(J, model.names)
        workflow = select_parameters(J, model.names)
        assert np.array_equal(chapter5.mask, workflow.selected), (robot_name, groups)
        assert chapter5.rank == int(workflow.selected.sum())


@pytest.mark.parametrize("robot_name", ["rs10n", "ur5", "ur10"])
def test_the_study_records_the_set_calibrate_and_chapter_5_keep(robot_name):
    """The Monte Carlo study (its trial records) names the parameters the same selector leaves out, on
    the same campaign (issue 12: the CLI, chapter 5 and the study select the same set)."""
    from kincal.calibration.selection import select_parameters
    from kincal.model.error_model import CalibrationModel
    from kincal.formats.robots import load_robot
    from kincal.simulation import parse_noise, simulate_campaign
    from kincal.study.trial import campaign_floor

    robot = load_robot(robot_name)
    noise = parse_noise("gaussian:0.01")
    identification, validation = simulate_campaign(robot, truth="none", n_identification=40, n_validation=10,
                                                   noise=noise, rng=5)
    names = list(robot.parameter_names)
    floor = campaign_floor(robot, identification, validation, np.zeros(len(names)), noise)
    J = CalibrationModel(robot, identification.joints).jacobian()
    cli = select_parameters(J, names)
    chapter5 = identifiable_subset(J, names)
    left_out = [n for n, kept in zip(names, cli.selected) if not kept]
    assert floor["fixed_parameters"] == left_out == [n for n, k in zip(names, chapter5.mask) if not k]
    assert len(left_out) == len(names) - floor["rank"]


def test_there_is_one_pivoted_qr_selector():
    """The QR with column pivoting that chooses parameters lives in one function (the course's
    reference solutions in kincal/exercises re-implement it on purpose, for students)."""
    import re

    src = Path(__file__).resolve().parents[1] / "src" / "kincal"
    call = re.compile(r"qr\([^)]*pivoting=True")
    users = sorted(str(p.relative_to(src)) for p in src.rglob("*.py")
                   if "exercises" not in p.parts and call.search(p.read_text()))
    assert users == ["analysis/identifiability.py"], users
