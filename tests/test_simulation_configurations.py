"""Configuration generation (kincal.simulation.configurations)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from kincal.model.kinematics import forward_kinematics, use_kernel
from kincal.model.robot import Robot
from kincal.formats.robots import rs10n
from kincal.simulation.configurations import (
    ConfigurationError,
    Coverage,
    Workcell,
    check_configurations,
    collision_pairs,
    coverage_region,
    default_workcell,
    link_segments,
    random_configurations,
    segment_distances,
)

DEG = math.pi / 180


# ------------------------------------------------------- segment distances


def brute_distance(p0, p1, q0, q1, k=801):
    s = np.linspace(0, 1, k)[:, None]
    a = p0 + s * (p1 - p0)
    b = q0 + s * (q1 - q0)
    return np.min(np.linalg.norm(a[:, None] - b[None], axis=-1))


coord = st.floats(-100, 100, allow_nan=False)
point = st.tuples(coord, coord, coord).map(np.array)


@settings(max_examples=60, deadline=None)
@given(point, point, point, point)
def test_segment_distance_matches_dense_sampling(p0, p1, q0, q1):
    exact = segment_distances(p0, p1, q0, q1)
    brute = brute_distance(p0, p1, q0, q1)
    step = (np.linalg.norm(p1 - p0) + np.linalg.norm(q1 - q0)) / 800
    assert exact <= brute + 1e-9
    assert brute <= exact + step + 1e-9


def test_segment_distance_special_cases():
    o = np.zeros(3)
    x = np.array([1.0, 0, 0])
    y = np.array([0, 1.0, 0])
    assert segment_distances(o, x, o + 2 * y, x + 2 * y) == pytest.approx(2.0)  # parallel
    assert segment_distances(o, x, 3 * x, 4 * x) == pytest.approx(2.0)  # collinear, apart
    assert segment_distances(-x, x, -y, y) == pytest.approx(0.0)  # crossing
    assert segment_distances(o, o, y, y) == pytest.approx(1.0)  # two points
    assert segment_distances(y, y, -x, x) == pytest.approx(1.0)  # point and segment
    batch = segment_distances(np.zeros((4, 2, 3)), np.ones((4, 2, 3)), o + 5 * y, x + 5 * y)
    assert batch.shape == (4, 2)
    # Nearly anti-parallel segments meeting at an end (found by Hypothesis: 6e-8 was returned).
    assert segment_distances(o, y, y, np.array([0.0, 0.0, 5.960464477539063e-08])) == 0.0
    assert segment_distances(o, 2 * x, x, 3 * x + 1e-9 * y) == pytest.approx(0.0, abs=1e-12)  # overlapping
    # Parallel, side by side, one past the other's end: the end-to-end gap.
    assert segment_distances(o, x, 2 * x + y, 3 * x + y) == pytest.approx(math.sqrt(2.0))


# -------------------------------------------- a planar arm with known geometry


def planar_arm() -> Robot:
    """Three links of 500, 500, 400 mm moving in the world x–z plane (axes along −y).

    RotX(90°) at the base turns every joint axis to −y; the flange z axis
    is −y, so the SMR (50 mm along flange z) sits at y = −50 and faces a
    tracker far out along −y.
    """
    return Robot(
        name="planar test arm", convention="modified",
        dh=[[90 * DEG, 0, 0, 0], [0, 500, 0, 0], [0, 500, 0, 0], [0, 400, 0, 0]],
        joint_types="RRRR", joint_limits=[[-math.pi, math.pi]] * 4, smr=[0, 0, 50],
    )


def planar_cell(**changes) -> Workcell:
    settings_ = dict(tracker_position=[600.0, -3000.0, 300.0], floor_z=-600.0, keepout_radius=50.0,
                     keepout_top=100.0, link_radius=40.0)
    settings_.update(changes)
    return Workcell(**settings_)


def verdict(q_deg, **changes):
    q = np.radians(np.atleast_2d(q_deg))
    return {k: bool(v[0]) for k, v in check_configurations(planar_arm(), q, planar_cell(**changes)).items()}


def failing(result):
    return sorted(k for k, v in result.items() if not v and k != "valid")


def test_planar_arm_geometry_is_as_designed():
    starts, ends, labels = link_segments(planar_arm(), np.radians([[30, -60, 0, 0]]))
    assert labels == ("o1-corner2", "o2-corner3", "o3-corner4", "flange-smr")
    assert np.allclose(ends[0, 1], [866.0254, 0, 0], atol=1e-3)
    assert np.allclose(ends[0, 3] - starts[0, 3], [0, -50, 0])


def test_valid_configuration_is_kept():
    result = verdict([30, -60, 0, 0])
    assert result["valid"], failing(result)


def test_floor_collision_is_rejected():
    # Elbow at z = −500 (clear by 60 mm), hand at z = −846: below the floor at −600.
    assert failing(verdict([-30, 0, -30, 0])) == ["floor"]


def test_self_collision_is_rejected():
    # Link 3 folds back across link 1 (crosses z = 0 at x ≈ 211 mm).
    assert failing(verdict([0, 150, 150, 0])) == ["self_collision"]


def test_self_collision_respects_clearance():
    # Link 3 rises from 87 mm above link 1: 7 mm clear of the two 40 mm
    # capsules, so a 10 mm clearance rejects it (keep-out switched off).
    q = [0, 170, -80, 0]
    assert "self_collision" not in failing(verdict(q, keepout_radius=0.0))
    assert "self_collision" in failing(verdict(q, keepout_radius=0.0, clearance=10.0))


def test_keepout_zone_is_rejected():
    # Link 2 folds back so link 3 starts 8 mm from the base axis, then rises.
    assert failing(verdict([0, 170, -80, 0])) == ["keepout"]


def test_not_facing_the_tracker_is_rejected():
    # Tracker along +x: the line of sight is 90° from the SMR axis (−y).
    assert failing(verdict([30, -60, 0, 0], tracker_position=[4000.0, 0.0, 0.0])) == ["facing"]


@pytest.mark.parametrize("angle, facing", [(25.0, True), (29.0, True), (31.0, False), (60.0, False)])
def test_acceptance_cone_boundary(angle, facing):
    q = np.radians([[30, -60, 0, 0]])
    flange = forward_kinematics(planar_arm(), q)[0]
    smr = flange[:3, :3] @ planar_arm().smr + flange[:3, 3]
    direction = np.array([math.sin(angle * DEG), -math.cos(angle * DEG), 0.0])  # from −y toward +x
    cell = planar_cell(tracker_position=smr + 3000.0 * direction)
    result = check_configurations(planar_arm(), q, cell)
    assert bool(result["facing"][0]) is facing
    assert bool(result["valid"][0]) is facing


def test_coverage_region_is_applied():
    q = np.radians([[30, -60, 0, 0]])  # SMR at about (1212, -50, -200)
    inside = Coverage("box", radius=(1100, 1300), height=(-300, -100), azimuth_halfwidth=math.pi)
    outside = Coverage("box", radius=(0, 1000))
    cell = planar_cell()
    assert check_configurations(planar_arm(), q, cell, inside)["valid"][0]
    result = check_configurations(planar_arm(), q, cell, outside)
    assert not result["coverage"][0] and not result["valid"][0]


# ------------------------------------------------------------- the RS10N


def brute_checks(robot, q, cell):
    """Independent floor/self/keep-out/beam verdicts by dense point sampling."""
    starts, ends, labels = link_segments(robot, q[None])
    starts, ends = starts[0], ends[0]
    n = len(labels)
    radii = np.full(n, cell.link_radius)
    radii[-1] = cell.tool_radius
    s = np.linspace(0, 1, 300)[:, None]  # <= 2.4 mm apart on a 700 mm link
    pts = [a + s * (b - a) for a, b in zip(starts, ends)]
    floor = all(p[:, 2].min() - r >= cell.floor_z for p, r in zip(pts, radii))
    # Shape parameters of collision_pairs from the same layout (the rule, not the geometry).
    from kincal.simulation.configurations import _layout

    layout = _layout(robot)
    self_ok = True
    for i, j in collision_pairs(layout, radii):
        d = np.min(np.linalg.norm(pts[i][:, None] - pts[j][None], axis=-1))
        self_ok &= d >= radii[i] + radii[j]
    axis = np.stack([np.zeros(300), np.zeros(300), cell.floor_z + s[:, 0] * (cell.keepout_top - cell.floor_z)], 1)
    keep = True
    for k in range(n):
        if layout.on_turret[k]:
            continue
        d = np.min(np.linalg.norm(pts[k][:, None] - axis[None], axis=-1))
        keep &= d >= radii[k] + cell.keepout_radius
    smr = ends[-1]
    beam = smr + np.linspace(0, 1, 1500)[:, None] * (cell.tracker_position - smr)
    clear = all(np.min(np.linalg.norm(beam[:, None] - pts[k][None], axis=-1)) >= radii[k] for k in range(n - 2))
    clear &= np.min(np.linalg.norm(beam[:, None] - axis[None], axis=-1)) >= cell.keepout_radius
    return {"floor": floor, "self_collision": self_ok, "keepout": keep, "line_of_sight": clear}


def test_rs10n_geometry_tests_agree_with_brute_force():
    robot = rs10n()
    cell = default_workcell(robot)
    rng = np.random.default_rng(11)
    q = rng.uniform(*robot.joint_limits.T, size=(40, 6))
    fast = check_configurations(robot, q, cell)
    # Sampling makes the brute-force distances up to ~2.5 mm too long, so
    # verdicts within 6 mm of a threshold are not compared: only where the
    # fast test with a 6 mm clearance and with capsules 6 mm thinner agree.
    margin = 6.0
    strict = check_configurations(robot, q, cell.replace(clearance=margin))
    lax = check_configurations(robot, q, cell.replace(
        link_radius=cell.link_radius - margin, tool_radius=cell.tool_radius - margin,
        keepout_radius=cell.keepout_radius - margin))
    compared = 0
    for m in range(len(q)):
        brute = brute_checks(robot, q[m], cell)
        for key, value in brute.items():
            if strict[key][m] == lax[key][m]:
                assert bool(fast[key][m]) == value, (m, key)
                compared += 1
    assert compared > 120


def test_rs10n_segments_follow_table2():
    starts, ends, labels = link_segments(rs10n(), np.zeros((1, 6)))
    lengths = np.linalg.norm(ends - starts, axis=-1)[0]
    assert labels == ("o1-corner2", "o2-corner3", "corner4-o4", "corner6-o6", "flange-smr")
    assert np.allclose(lengths, [99.5, 650.7, 700.2, 88.0, np.linalg.norm([30, 20, 50])])


def test_random_configurations_are_valid_and_within_limits():
    robot = rs10n()
    rng = np.random.default_rng(12)
    q, stats = random_configurations(robot, 300, rng, coverage="large", return_stats=True)
    assert q.shape == (300, 6)
    assert robot.within_limits(q).all()
    assert check_configurations(robot, q, default_workcell(robot), "large")["valid"].all()
    assert 0 < stats["acceptance"] < 1


def test_random_configurations_prefix_is_stable():
    robot = rs10n()
    a = random_configurations(robot, 40, np.random.default_rng(13))
    b = random_configurations(robot, 90, np.random.default_rng(13))
    assert np.array_equal(a, b[:40])


@pytest.mark.parametrize("coverage", ["full", "large", "small"])
def test_the_compiled_kernel_gives_the_numpy_verdicts_and_campaigns(coverage):
    """The flange tests on the compiled kernel (SMR and flange axis from two position passes) and on
    the numpy frames agree on every candidate, so the same seed draws the same configurations."""
    robot = rs10n()
    q = np.random.default_rng(21).uniform(robot.joint_limits[:, 0], robot.joint_limits[:, 1], size=(20000, 6))
    verdicts, drawn = {}, {}
    for kernel in ("numpy", "numba"):
        with use_kernel(kernel):
            verdicts[kernel] = check_configurations(robot, q, coverage=coverage)
            drawn[kernel] = random_configurations(robot, 50, np.random.default_rng(22), coverage=coverage)
    assert verdicts["numpy"]["facing"].any() and not verdicts["numpy"]["facing"].all()
    for test, passed in verdicts["numpy"].items():
        assert np.array_equal(verdicts["numba"][test], passed), test
    assert np.array_equal(drawn["numba"], drawn["numpy"])


def test_small_coverage_is_inside_large():
    robot = rs10n()
    small, large = coverage_region(robot, "small"), coverage_region(robot, "large")
    assert large.radius[0] <= small.radius[0] < small.radius[1] <= large.radius[1]
    assert large.height[0] <= small.height[0] < small.height[1] <= large.height[1]
    q = random_configurations(robot, 30, np.random.default_rng(14), coverage="small")
    flange = forward_kinematics(robot, q)
    smr = flange[:, :3, :3] @ robot.smr + flange[:, :3, 3]
    assert small.contains(robot, smr, default_workcell(robot).tracker_position).all()


def test_impossible_request_fails_clearly():
    robot = rs10n()
    impossible = Coverage("nowhere", radius=(5000, 6000))
    with pytest.raises(ConfigurationError, match=r"found only 0 of 5 valid configurations .* 'nowhere'"):
        random_configurations(robot, 5, np.random.default_rng(15), coverage=impossible, max_candidates=20_000)


def test_unknown_coverage_name():
    with pytest.raises(ValueError, match="unknown coverage 'medium'"):
        coverage_region(rs10n(), "medium")
