"""Random measurement configurations for a laser-tracker campaign, procedure (III.3).

Steps (1)–(2) of the memoir's procedure as batched rejection sampling: joint
values uniform in the limits, kept if the SMR faces the tracker and nothing
collides; :mod:`kincal.simulation.campaign` does step (3), the split.

Geometry (world/tracker frame, z up, mm): the links are capsules around
segments between the joint-frame origins and the corners of each DH link,
then flange → SMR (:func:`link_segments`).  A configuration is rejected by

- ``floor``: a capsule below ``z = floor_z``;
- ``self_collision``: two non-adjacent capsules (not both on the turret) closer than their radii;
- ``keepout``: a capsule beyond the turret inside the keep-out cylinder around the base;
- ``facing``: the SMR axis (flange z) more than ``acceptance_angle`` from the line of sight
  SMR → tracker (±30° for a standard 1.5" SMR);
- ``line_of_sight``: the beam SMR → tracker through a capsule (not the wrist and tool ones) or the
  keep-out cylinder;
- ``coverage``: the SMR outside the requested region (:class:`Coverage`).

Cheap tests come first (the SMR's position: coverage and floor; then its axis for
the survivors: facing), link geometry last; the batch size is fixed, so the first k
configurations do not depend on how many were requested.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass

import numpy as np

from kincal.errors import InputError
from kincal.formats.robots import load_robot
from kincal.model.kinematics import check_joints, compiled_kernel, forward_kinematics, joint_frames, smr_positions
from kincal.model.robot import Robot
from kincal.units import DEG

#: Candidates evaluated per numpy pass by :func:`random_configurations`.
DEFAULT_BATCH = 8192

#: Segments shorter than this are dropped from the link geometry [mm].
_MIN_SEGMENT_MM = 1.0


@dataclass(frozen=True)
class Workcell:
    """The environment of a laser-tracker campaign (world frame, z up, mm, rad).

    Parameters
    ----------
    tracker_position : array_like, shape (3,)
        Laser-tracker head position in the world frame [mm].
    floor_z : float
        Height of the floor plane in the world frame [mm].
    keepout_radius : float
        Radius of the keep-out cylinder around the base z axis [mm].
    keepout_top : float
        Top of the keep-out cylinder, along the base z axis from the base
        origin [mm]; the cylinder runs from the floor to this height.
    link_radius : float
        Radius of every arm capsule [mm].
    tool_radius : float
        Radius of the flange→SMR capsule [mm] (a 1.5" SMR has radius 19.05 mm).
    acceptance_angle : float
        Half-angle of the SMR acceptance cone [rad].
    clearance : float
        Extra distance required in every collision and beam test [mm].
    line_of_sight : bool
        Check that the beam is not blocked by the arm or the keep-out zone.
    """

    tracker_position: np.ndarray
    floor_z: float
    keepout_radius: float
    keepout_top: float
    link_radius: float
    tool_radius: float = 19.05
    acceptance_angle: float = 30.0 * DEG
    clearance: float = 0.0
    line_of_sight: bool = True

    def __post_init__(self) -> None:
        tracker = np.array(self.tracker_position, dtype=float)
        if tracker.shape != (3,) or not np.all(np.isfinite(tracker)):
            raise InputError(f"tracker_position must be 3 finite numbers [mm], got {self.tracker_position!r}")
        object.__setattr__(self, "tracker_position", tracker)
        for name in ("keepout_radius", "link_radius", "tool_radius", "clearance"):
            value = float(getattr(self, name))
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"{name} must be a finite non-negative length [mm], got {value!r}")
        if not 0 < self.acceptance_angle <= math.pi:
            raise ValueError(f"acceptance_angle must be in (0, pi] rad, got {self.acceptance_angle!r}")

    def replace(self, **changes) -> "Workcell":
        """A copy with some fields replaced."""
        return dataclasses.replace(self, **changes)

    def describe(self) -> dict:
        """JSON-ready description (mm, deg for the cone)."""
        lengths = ("floor_z", "keepout_radius", "keepout_top", "link_radius", "tool_radius")
        return {"tracker_position_mm": self.tracker_position.tolist(),
                **{f"{name}_mm": float(getattr(self, name)) for name in lengths},
                "acceptance_angle_deg": self.acceptance_angle / DEG, "clearance_mm": float(self.clearance),
                "line_of_sight": bool(self.line_of_sight)}


def reach(robot: Robot) -> float:
    """Upper bound of the base-origin-to-SMR distance [mm]: all DH lengths (prismatic at full
    extent), the flange offset and the SMR offset."""
    dh = robot.dh
    length = np.abs(dh[:, 1]).sum()
    for i, kind in enumerate(robot.joint_types):
        extra = np.abs(robot.joint_limits[i]).max() if kind == "P" else 0.0
        length += abs(dh[i, 2]) + extra
    return float(length + np.linalg.norm(robot.flange[:3, 3]) + np.linalg.norm(robot.smr))


def default_workcell(robot, *, tracker_position=None, **changes) -> Workcell:
    """A plausible workcell scaled on the robot's reach R (assumed, not from the memoir).

    Tracker 2 R along the base x axis at base height (3.3 m for the RS10N); floor 0.3 R
    below the base origin; keep-out cylinder of radius 0.2 R up to 0.1 R above it; arm
    capsules of radius 0.05 R, SMR capsule 19.05 mm, cone ±30°.  Keyword arguments
    override any field of :class:`Workcell`.
    """
    robot = load_robot(robot)
    r = reach(robot)
    base_origin = robot.base[:3, 3]
    if tracker_position is None:
        tracker_position = base_origin + robot.base[:3, 0] * round(2.0 * r, -2)
    return Workcell(**{"tracker_position": tracker_position, "floor_z": float(base_origin[2] - round(0.3 * r, -1)),
                       "keepout_radius": round(0.2 * r, -1), "keepout_top": round(0.1 * r, -1),
                       "link_radius": round(0.05 * r), **changes})


@dataclass(frozen=True)
class Coverage:
    """A workspace region for the SMR, in cylindrical coordinates of the base frame.

    Parameters
    ----------
    name : str
        ``"small"``, ``"large"``, ``"full"`` or a name of your choice.
    radius : (float, float)
        Range of the SMR distance from the base z axis [mm].
    height : (float, float)
        Range of the SMR height along the base z axis [mm].
    azimuth_halfwidth : float
        Largest azimuth of the SMR about the base z axis, measured from the
        tracker's azimuth [rad]; ``pi`` means all round.
    """

    name: str
    radius: tuple[float, float] = (0.0, math.inf)
    height: tuple[float, float] = (-math.inf, math.inf)
    azimuth_halfwidth: float = math.pi

    def contains(self, robot: Robot, points, tracker_position) -> np.ndarray:
        """Boolean mask ``(...)`` of world points ``(..., 3)`` inside the region."""
        points = np.asarray(points, dtype=float)
        rot, origin = robot.base[:3, :3], robot.base[:3, 3]
        local = (points - origin) @ rot  # world -> base frame
        rho = np.hypot(local[..., 0], local[..., 1])
        inside = np.asarray((rho >= self.radius[0]) & (rho <= self.radius[1])
                            & (local[..., 2] >= self.height[0]) & (local[..., 2] <= self.height[1]))
        if self.azimuth_halfwidth < math.pi:  # the azimuth of the points inside the radius and height ranges
            tracker = (np.asarray(tracker_position, dtype=float) - origin) @ rot
            near = local[inside]
            azimuth = np.arctan2(near[:, 1], near[:, 0]) - math.atan2(tracker[1], tracker[0])
            inside[inside] = np.abs((azimuth + math.pi) % (2 * math.pi) - math.pi) <= self.azimuth_halfwidth
        return inside

    def describe(self) -> dict:
        """JSON-ready description (mm, deg)."""
        return {
            "name": self.name,
            "radius_mm": [float(v) if math.isfinite(v) else None for v in self.radius],  # None: unbounded
            "height_mm": [float(v) if math.isfinite(v) else None for v in self.height],
            "azimuth_halfwidth_deg": self.azimuth_halfwidth / DEG,
        }


#: Coverage presets as fractions of the reach R: (radius, height, azimuth half-width in deg).
COVERAGE_PRESETS = {
    # Figure 20, "large configuration": as much of the reachable space in front
    # of the tracker as possible.
    "large": ((0.30, 0.95), (-0.25, 0.75), 60.0),
    # Figure 19, "small configuration": a compact block (about 0.2 R deep,
    # 0.25 R high, 0.2 R wide) in front of the arm, at mid reach.
    "small": ((0.45, 0.65), (0.0, 0.25), 12.0),
}


def coverage_region(robot, coverage) -> Coverage:
    """The :class:`Coverage` for a preset name (``"small"``, ``"large"``, ``"full"``) or a Coverage.

    The presets are our reading of the memoir's "small" and "large" configuration sets
    (Figures 19–20), scaled on the reach R (:data:`COVERAGE_PRESETS`); ``"full"`` restricts
    nothing.
    """
    if isinstance(coverage, Coverage):
        return coverage
    robot = load_robot(robot)
    if coverage == "full":
        return Coverage("full")
    if coverage not in COVERAGE_PRESETS:
        raise ValueError(
            f"unknown coverage {coverage!r} (known: {', '.join([*COVERAGE_PRESETS, 'full'])}, or a Coverage)"
        )
    r = reach(robot)
    (r0, r1), (z0, z1), azimuth = COVERAGE_PRESETS[coverage]
    return Coverage(coverage, radius=(r0 * r, r1 * r), height=(z0 * r, z1 * r),
                    azimuth_halfwidth=azimuth * DEG)


def segment_distances(p0, p1, q0, q1) -> np.ndarray:
    """Smallest distance between segments ``[p0, p1]`` and ``[q0, q1]``, batched.

    Closest points of two segments (Ericson, *Real-Time Collision Detection*, 2005, §5.1.9),
    vectorised, degenerate and parallel segments included.

    Parameters
    ----------
    p0, p1, q0, q1 : array_like, shape (..., 3)
        Segment end points [mm]; broadcast against each other.

    Returns
    -------
    distance : ndarray, shape (...)
        [mm].
    """
    p0, p1, q0, q1 = np.broadcast_arrays(*(np.asarray(v, dtype=float) for v in (p0, p1, q0, q1)))
    d1 = p1 - p0
    d2 = q1 - q0
    r = p0 - q0
    a = np.einsum("...i,...i->...", d1, d1)
    e = np.einsum("...i,...i->...", d2, d2)
    f = np.einsum("...i,...i->...", d2, r)
    c = np.einsum("...i,...i->...", d1, r)
    b = np.einsum("...i,...i->...", d1, d2)
    tiny = 1e-12
    # Only an exactly zero-length segment is a point: a short one (even 1e-7 mm) keeps its extent,
    # and the ratios below stay exact because numerator and denominator scale together.
    point_p, point_q = a <= np.finfo(float).tiny, e <= np.finfo(float).tiny
    a_safe, e_safe = np.where(point_p, 1.0, a), np.where(point_q, 1.0, e)
    denom = a * e - b * b
    parallel = denom <= tiny * a * e  # relative: sin² of the angle between the segments below 1e-12
    # General case: closest points of the infinite lines, s clamped (s = 0 if parallel) ...
    s = np.where(parallel, 0.0, np.clip((b * f - c * e) / np.where(parallel, 1.0, denom), 0.0, 1.0))
    t = (b * s + f) / e_safe
    # ... then t clamped and s recomputed for the clamped t.
    t_clamped = np.clip(t, 0.0, 1.0)
    s = np.where(t != t_clamped, np.clip((b * t_clamped - c) / a_safe, 0.0, 1.0), s)
    t = t_clamped
    # Degenerate segments: a point against a segment, or two points.
    s = np.where(point_q, np.clip(-c / a_safe, 0.0, 1.0), s)
    t = np.where(point_q, 0.0, t)
    s = np.where(point_p, 0.0, s)
    t = np.where(point_p, np.where(point_q, 0.0, np.clip(f / e_safe, 0.0, 1.0)), t)
    closest = (p0 + s[..., None] * d1) - (q0 + t[..., None] * d2)
    distance = np.sqrt(np.einsum("...i,...i->...", closest, closest))
    # (Near-)parallel segments: s = 0 above picks one end of [p0, p1], which is not the closest
    # point when the segments overlap or share the other end (e.g. 6e-8 mm reported for two
    # segments meeting at an end).  Their smallest distance is reached at an end point of one of
    # them, so the four end-point-to-segment distances are taken too, where parallel only.
    if np.any(parallel & ~point_p & ~point_q):
        where = parallel & ~point_p & ~point_q
        ends = [_point_segment_distance(p0[where], q0[where], q1[where]),
                _point_segment_distance(p1[where], q0[where], q1[where]),
                _point_segment_distance(q0[where], p0[where], p1[where]),
                _point_segment_distance(q1[where], p0[where], p1[where])]
        distance = np.array(distance, copy=True)
        distance[where] = np.minimum(distance[where], np.min(ends, axis=0))
    return distance


def _point_segment_distance(x, a, b) -> np.ndarray:
    """Distance from points ``x`` to segments ``[a, b]`` (non-degenerate), all (K, 3) [mm]: (K,)."""
    d = b - a
    u = np.clip(np.einsum("ki,ki->k", x - a, d) / np.einsum("ki,ki->k", d, d), 0.0, 1.0)
    gap = x - (a + u[:, None] * d)
    return np.sqrt(np.einsum("ki,ki->k", gap, gap))


@dataclass(frozen=True)
class _Layout:
    """Which chain points are joined by link segments (computed once per robot)."""

    n_points: int
    segments: tuple[tuple[int, int], ...]
    labels: tuple[str, ...]
    turret: tuple[bool, ...]  # segment moved by joint 1 only
    on_turret: tuple[bool, ...]  # segment starts at a point moved by joint 1 only
    lengths: tuple[float, ...]  # nominal segment lengths [mm]


def _chain_points(robot: Robot, q: np.ndarray):
    """World points along the chain, shape (M, P, 3), and the last joint each depends on."""
    n = robot.n_joints
    all_frames = joint_frames(robot, q)  # (M, n + 1, 4, 4), one batched pass
    frames = [all_frames[:, k] for k in range(n + 1)]
    dh = robot.dh
    points, depends, labels = [frames[0][:, :3, 3]], [0], ["base"]
    for i in range(1, n + 1):
        before, after = frames[i - 1], frames[i]
        prismatic = robot.joint_types[i - 1] == "P"
        d = dh[i - 1, 2] + (q[:, i - 1 : i] if prismatic else 0.0)
        if robot.convention == "modified":
            # o_i = corner + d_i z_i (exact also for Hayati links, where TransX follows RotY)
            corner = after[:, :3, 3] - d * after[:, :3, 2]
            depends += [i - 1, i if prismatic else i - 1]
        else:
            corner = before[:, :3, 3] + d * before[:, :3, 2]
            depends += [i if prismatic else i - 1, i]
        points += [corner, after[:, :3, 3]]
        labels += [f"corner{i}", f"o{i}"]
    flange = frames[n] @ robot.flange
    points += [flange[:, :3, 3], flange[:, :3, :3] @ robot.smr + flange[:, :3, 3]]
    depends += [n, n]
    labels += ["flange", "smr"]
    return np.stack(points, axis=1), depends, labels


@functools.lru_cache(maxsize=32)  # by identity: a Robot is frozen and its arrays are read-only
def _layout(robot: Robot) -> _Layout:
    q_mid = robot.joint_limits.mean(axis=1)[None, :]
    q_wide = robot.joint_limits[:, 1][None, :]
    pts_mid, depends, labels = _chain_points(robot, q_mid)
    pts_wide, _, _ = _chain_points(robot, q_wide)
    length = np.maximum(np.linalg.norm(np.diff(pts_mid[0], axis=0), axis=1),
                        np.linalg.norm(np.diff(pts_wide[0], axis=0), axis=1))
    segments, names, turret, on_turret, lengths = [], [], [], [], []
    # Zero-length steps are skipped: a segment starts at the last distinct point.
    start = 0
    for k in range(1, len(labels)):
        if length[k - 1] < _MIN_SEGMENT_MM:
            if start == k - 1:
                start = k  # the previous point coincides with this one: move the start along
            continue
        segments.append((start, k))
        names.append(f"{labels[start]}-{labels[k]}")
        turret.append(max(depends[start], depends[k]) <= 1)
        on_turret.append(depends[start] <= 1)
        lengths.append(float(np.linalg.norm(pts_mid[0, k] - pts_mid[0, start])))
        start = k
    return _Layout(len(labels), tuple(segments), tuple(names), tuple(turret), tuple(on_turret),
                   tuple(lengths))


def collision_pairs(layout: _Layout, radii) -> list[tuple[int, int]]:
    """Segment pairs tested for self-collision: not adjacent, not both on the turret, and
    farther apart along the chain than the sum of their radii (else the capsules overlap at
    the joint by construction, e.g. the RS10N forearm and SMR across the 88 mm wrist)."""
    n_seg = len(layout.segments)
    return [(i, j) for i in range(n_seg) for j in range(i + 2, n_seg)
            if not (layout.turret[i] and layout.turret[j]) and not sum(layout.lengths[i + 1 : j]) <= radii[i] + radii[j]]


def link_segments(robot, q):
    """Capsule axes of the arm's links in the world frame.

    Points: the base origin, per joint i the DH link corner (modified ``o_{i-1} + a_{i-1}
    x_{i-1}``, standard ``o_{i-1} + d_i z_{i-1}``) and ``o_i``, then flange and SMR;
    consecutive distinct points form the segments.

    Parameters
    ----------
    robot : Robot or str
    q : array_like, shape (M, n)
        Joint values [rad, mm].

    Returns
    -------
    starts, ends : ndarray, shape (M, S, 3)
        Segment end points [mm].
    labels : tuple of str, length S
        ``"<point>-<point>"`` names, e.g. ``"o2-o3"`` (the RS10N upper arm).
    """
    robot = load_robot(robot)
    q = check_joints(robot, q)
    layout = _layout(robot)
    points, _, _ = _chain_points(robot, q)
    idx = np.array(layout.segments)
    return points[:, idx[:, 0]], points[:, idx[:, 1]], layout.labels


CRITERIA = ("floor", "self_collision", "keepout", "facing", "line_of_sight", "coverage")


def _smr_tests(robot, q, workcell, coverage):
    """The SMR ``(M, 3)`` [mm] and two cheap tests ``(M,)``: inside the coverage region, above the floor."""
    smr = smr_positions(robot, q)
    inside = coverage.contains(robot, smr, workcell.tracker_position)
    above = smr[:, 2] - workcell.tool_radius - workcell.clearance >= workcell.floor_z
    return smr, inside, above


def _facing(robot, q, smr, workcell):
    """Whether the SMR's axis (the flange's z) lies within the acceptance cone of its line of sight, ``(M,)``.

    On the compiled kernel the axis is a second position pass, of the point one unit along the
    flange's z axis from the SMR: :func:`random_configurations` makes it only for the candidates that
    pass :func:`_smr_tests` (10 % of the RS10N's in the large region, 0.16 % in the small one).
    """
    kernel = compiled_kernel(robot)
    if kernel is None:
        axis = forward_kinematics(robot, q)[:, :3, 2]
    else:
        axis = kernel.positions(robot, q, np.zeros(robot.n_parameters), robot.tool_point + robot.flange[:3, 2])[0] - smr
    sight = workcell.tracker_position - smr
    distance = np.linalg.norm(sight, axis=1)
    cos_angle = np.einsum("mi,mi->m", axis, sight) / np.where(distance > 0, distance, 1.0)
    return (cos_angle >= math.cos(workcell.acceptance_angle)) & (distance > 0)


def _geometry_tests(robot, q, workcell, layout):
    """Floor, self-collision, keep-out and beam tests from the link capsules."""
    m = q.shape[0]
    if m == 0:
        return (np.zeros(0, dtype=bool),) * 4
    points, _, _ = _chain_points(robot, q)
    idx = np.array(layout.segments)
    starts, ends = points[:, idx[:, 0]], points[:, idx[:, 1]]
    n_seg = len(layout.segments)
    radii = np.full(n_seg, float(workcell.link_radius))
    radii[-1] = workcell.tool_radius  # flange -> SMR
    margin = workcell.clearance
    # Floor.
    lowest = np.minimum(starts[..., 2], ends[..., 2]) - radii
    floor_ok = np.all(lowest - margin >= workcell.floor_z, axis=1)
    # Self-collision between non-adjacent segments, not both on the turret.
    pairs = collision_pairs(layout, radii)
    if pairs:
        pi, pj = np.array(pairs).T
        dist = segment_distances(starts[:, pi], ends[:, pi], starts[:, pj], ends[:, pj])
        self_ok = np.all(dist - margin >= radii[pi] + radii[pj], axis=1)
    else:
        self_ok = np.ones(m, dtype=bool)
    # Keep-out cylinder, approximated by the capsule around its axis segment.
    axis_z = robot.base[:3, 2]
    origin = robot.base[:3, 3]
    bottom_s = (workcell.floor_z - origin[2]) / axis_z[2] if abs(axis_z[2]) > 1e-9 else -1e4
    k0 = origin + bottom_s * axis_z
    k1 = origin + workcell.keepout_top * axis_z
    moving = np.array([not t for t in layout.on_turret])
    if moving.any():
        dist = segment_distances(starts[:, moving], ends[:, moving], k0, k1)
        keep_ok = np.all(dist - margin >= radii[moving] + workcell.keepout_radius, axis=1)
    else:
        keep_ok = np.ones(m, dtype=bool)
    # Beam from the SMR to the tracker.
    if workcell.line_of_sight:
        smr = points[:, -1]
        tracker = np.broadcast_to(workcell.tracker_position, smr.shape)
        blockers = np.arange(max(n_seg - 2, 0))
        dist = segment_distances(smr[:, None], tracker[:, None], starts[:, blockers], ends[:, blockers])
        beam_ok = np.all(dist - margin >= radii[blockers], axis=1)
        beam_ok &= segment_distances(smr, tracker, k0, k1) - margin >= workcell.keepout_radius
    else:
        beam_ok = np.ones(m, dtype=bool)
    return floor_ok, self_ok, keep_ok, beam_ok


def check_configurations(robot, q, workcell: Workcell | None = None, coverage="full") -> dict:
    """Evaluate every rejection test on configurations ``q``.

    Parameters
    ----------
    robot : Robot or str
    q : array_like, shape (M, n)
        Joint values [rad, mm].
    workcell : Workcell, optional
        Defaults to :func:`default_workcell` ``(robot)``.
    coverage : str or Coverage
        Workspace region (:func:`coverage_region`); ``"full"`` by default.

    Returns
    -------
    dict of str to ndarray of bool, shape (M,)
        ``True`` where the configuration passes: ``"limits"``, ``"floor"``,
        ``"self_collision"``, ``"keepout"``, ``"facing"``, ``"line_of_sight"``,
        ``"coverage"``, and ``"valid"`` (all of them).
    """
    robot = load_robot(robot)
    q = check_joints(robot, q)
    workcell = workcell or default_workcell(robot)
    coverage = coverage_region(robot, coverage)
    smr, inside, _ = _smr_tests(robot, q, workcell, coverage)
    facing = _facing(robot, q, smr, workcell)
    floor_ok, self_ok, keep_ok, beam_ok = _geometry_tests(robot, q, workcell, _layout(robot))
    result = {"limits": robot.within_limits(q), **dict(zip(CRITERIA, (floor_ok, self_ok, keep_ok, facing, beam_ok, inside)))}
    result["valid"] = np.logical_and.reduce(list(result.values()))
    return result


class ConfigurationError(RuntimeError):
    """Not enough valid configurations could be found."""


def random_configurations(robot, n: int, rng: np.random.Generator, *, workcell: Workcell | None = None,
                          coverage="large", batch: int = DEFAULT_BATCH, max_candidates: int | None = None,
                          return_stats: bool = False):
    """Draw ``n`` valid measurement configurations by batched rejection, (III.3): uniform in
    the joint limits, kept if they pass every test of :func:`check_configurations`.

    Parameters
    ----------
    robot : Robot or str
    n : int
        Number of valid configurations wanted.
    rng : numpy.random.Generator
    workcell : Workcell, optional
        Defaults to :func:`default_workcell` ``(robot)``.
    coverage : str or Coverage
        ``"large"`` (default), ``"small"``, ``"full"`` or a :class:`Coverage`.
    batch : int
        Candidates per numpy pass (results depend on it, not on ``n``).
    max_candidates : int, optional
        Give up after this many candidates (default ``max(10**6, 2000 n)``).
    return_stats : bool
        Also return a dict of candidate counts and acceptance per test.

    Returns
    -------
    q : ndarray, shape (n, n_joints)
        Valid configurations [rad, mm], in the order they were found.
    stats : dict, only if ``return_stats``

    Raises
    ------
    ConfigurationError
        Fewer than ``n`` valid configurations within ``max_candidates``.
    """
    robot = load_robot(robot)
    if not isinstance(rng, np.random.Generator):
        raise TypeError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
    n = int(n)
    if n < 0:
        raise ValueError(f"n must be non-negative, got {n}")
    workcell = workcell or default_workcell(robot)
    coverage = coverage_region(robot, coverage)
    layout = _layout(robot)
    max_candidates = max_candidates or max(10**6, 2000 * n)
    low, high = robot.joint_limits[:, 0], robot.joint_limits[:, 1]
    found, count, candidates = [], 0, 0
    passed = {"facing+coverage+smr_above_floor": 0, "geometry": 0}
    while count < n and candidates < max_candidates:
        q = rng.uniform(low, high, size=(batch, robot.n_joints))
        candidates += batch
        smr, inside, above = _smr_tests(robot, q, workcell, coverage)
        q, smr = q[inside & above], smr[inside & above]
        q = q[_facing(robot, q, smr, workcell)]
        passed["facing+coverage+smr_above_floor"] += q.shape[0]
        floor_ok, self_ok, keep_ok, beam_ok = _geometry_tests(robot, q, workcell, layout)
        q = q[floor_ok & self_ok & keep_ok & beam_ok]
        passed["geometry"] += q.shape[0]
        found.append(q)
        count += q.shape[0]
    if count < n:
        raise ConfigurationError(
            f"found only {count} of {n} valid configurations for {robot.name!r} in {candidates} candidates "
            f"({passed['facing+coverage+smr_above_floor']} faced the tracker inside the {coverage.name!r} "
            f"region, {passed['geometry']} of those were collision-free with a clear beam); widen the "
            "coverage region or the acceptance cone, or move the tracker"
        )
    q = np.concatenate(found)[:n] if found else np.zeros((0, robot.n_joints))
    if return_stats:
        stats = {"candidates": candidates, "valid": count, "acceptance": count / max(candidates, 1), **passed}
        return q, stats
    return q
