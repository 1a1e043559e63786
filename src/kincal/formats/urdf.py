"""URDF export and import of a serial arm, keeping the (calibrated) geometry exactly.

Export (:func:`robot_to_urdf`, :func:`write_urdf`).  The URDF tree is one chain::

    world --base_joint (fixed, robot.base)--> base_link
          --joint1 (revolute/prismatic)--> link1 ... --jointN--> linkN
          --flange_joint (fixed)--> flange --smr_joint (fixed, robot.smr)--> smr

Every movable joint turns (or slides) about its own z axis, ``<axis xyz="0 0 1"/>``,
and its ``<origin>`` is the constant part of the DH link transform:

modified (Craig), also with Hayati's beta
    ``RotX(alpha_{i-1}) [RotY(beta_{i-1})] TransX(a_{i-1}) RotZ(theta_i) TransZ(d_i)``,
    then the joint motion ``RotZ(q_i)`` (``TransZ(q_i)`` for a prismatic joint),
    which commutes with ``TransZ(d_i)``: ``link_i`` *is* DH frame i;
standard (distal)
    ``T_i = RotZ(q_i) · C_i`` with ``C_i = RotZ(theta_i) TransZ(d_i) TransX(a_i) RotX(alpha_i)``:
    the motion comes first, so joint i's origin is ``C_{i-1}`` (identity for joint 1) and
    ``C_n`` goes into ``flange_joint``; ``link_i`` is DH frame i-1 turned by ``q_i``
    (its z axis is joint axis i, as URDF tools expect).

The URDF joint value is kincal's joint value ``q`` (the DH offset ``theta_i`` is in the
origin), so joint limits carry over unchanged.  Units: URDF is metres and radians,
kincal millimetres and radians; every number is written with ``repr`` (the shortest
decimal that reads back to the same double), so the only loss is the mm → m division,
a relative 1e-16.  Rotations are written as URDF ``rpy`` (``R = Rz(y) Ry(p) Rx(r)``),
computed so that the rotation is reproduced to rounding even at pitch = ±90°
(:func:`kincal.model.orientation.matrix_to_rpy`).

Import (:func:`read_urdf`).  Any URDF whose path from the root link to the tip
(``smr`` if there is such a link, else ``flange``, else the single leaf) is a chain of
fixed, revolute, continuous and prismatic joints.  The joint *axes* (lines in space at
q = 0, wherever the file put its link frames and whatever the axis vectors) are
re-described in the modified DH convention (common normals; Hayati's beta where
consecutive revolute axes are parallel within 0.01 rad but not exactly), with the
root link as kincal's world frame, the base frame on joint axis 1, the flange link
(or the tip) as the flange and the tip as the SMR; a ``continuous`` joint gets the limits
±2π (kincal's samplers need finite limits).  The result is checked: its forward
kinematics must equal the URDF chain's (:func:`urdf_forward`) on random configurations.
A kincal export of a modified-DH arm without near-parallel axes reads back to the same
DH table; other arms read back as the same arm in re-chosen DH frames (same positions
for every joint value, different-looking numbers, e.g. a standard-DH UR5 comes back in
the modified convention).
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from kincal.errors import InputError
from kincal.formats.robot_file import check_text
from kincal.io.files import atomic_write, read_text
from kincal.io.numbers import first_non_number
from kincal.model.kinematics import smr_positions
from kincal.model.orientation import matrix_to_rpy, nearest_rotation, rotation_exp, rpy_to_matrix
from kincal.model.robot import Robot, RobotError, require_robot
from kincal.model.transforms import invert_transform, link_transform, rot, trans
from kincal.units import LENGTH_TO_MM

_MM_PER_M = LENGTH_TO_MM["m"]

#: Consecutive revolute axes closer to parallel than this [rad] (but not exactly
#: parallel) are read with Hayati's beta instead of a far-away common normal.
NEAR_PARALLEL_RAD = 1e-2

#: Largest difference [mm] between the URDF chain and the DH description
#: :func:`read_urdf` builds from it, on random configurations.
READ_TOLERANCE_MM = 1e-6


class URDFError(RobotError):
    """A URDF file cannot be read as a serial arm."""


def _origin_element(parent: ET.Element, transform: np.ndarray) -> None:
    xyz = transform[:3, 3] / _MM_PER_M
    rpy = matrix_to_rpy(transform)
    ET.SubElement(parent, "origin", xyz=" ".join(repr(float(v) + 0.0) for v in xyz),  # + 0.0: no "-0.0"
                  rpy=" ".join(repr(float(v) + 0.0) for v in rpy))


# ---------------------------------------------------------------------------
# Export
# ---------------------------------------------------------------------------


def link_origins(robot: Robot) -> tuple[list[np.ndarray], np.ndarray]:
    """The constant transforms of the URDF chain, in mm.

    Returns
    -------
    joint_origins : list of ndarray, each (4, 4)
        ``<origin>`` of joint i (parent link → joint frame before the motion).
    flange_origin : ndarray, shape (4, 4)
        ``<origin>`` of ``flange_joint`` (link n → flange).
    """
    alpha, a, d, theta = robot.dh.T
    if robot.convention == "modified":
        beta = np.where(np.isin(np.arange(1, robot.n_joints + 1), robot.hayati), robot.beta, 0.0)
        origins = rot("x", alpha) @ rot("y", beta) @ trans(a) @ rot("z", theta) @ trans(0.0, 0.0, d)
        return list(origins), robot.flange.copy()
    constant = link_transform("standard", alpha, a, d, theta)
    return [np.eye(4), *constant[:-1]], constant[-1] @ robot.flange


def robot_to_urdf(robot) -> str:
    """The URDF text of a robot (see the module notes for the tree).

    Parameters
    ----------
    robot : Robot or str
        Any kincal robot (built-in name, robot file or :class:`~kincal.model.robot.Robot`).

    Returns
    -------
    str
        UTF-8 XML, lengths in metres, angles in radians.
    """
    robot = require_robot(robot)
    origins, flange = link_origins(robot)
    root = ET.Element("robot", name=robot.name)
    root.append(ET.Comment(
        f" Written by kincal from a {robot.convention}-DH description"
        + (f" with Hayati joints {list(robot.hayati)}" if robot.hayati else "")
        + ". Lengths in metres, angles in radians, every number to full double precision. "
        "Effort and velocity limits are not known to kincal: they are written as 0; "
        "set them before using this file for motion planning. "))
    n = robot.n_joints
    links = ["world", "base_link", *(f"link{i + 1}" for i in range(n)), "flange", "smr"]
    for name in links:
        ET.SubElement(root, "link", name=name)
    tool = np.eye(4)
    tool[:3, 3] = robot.smr
    names = ["base_joint", *(f"joint{i + 1}" for i in range(n)), "flange_joint", "smr_joint"]
    for k, (name, transform) in enumerate(zip(names, [robot.base, *origins, flange, tool])):
        kind = "fixed" if not 1 <= k <= n else "revolute" if robot.joint_types[k - 1] == "R" else "prismatic"
        joint = ET.SubElement(root, "joint", name=name, type=kind)
        _origin_element(joint, transform)
        ET.SubElement(joint, "parent", link=links[k])
        ET.SubElement(joint, "child", link=links[k + 1])
        if kind != "fixed":
            ET.SubElement(joint, "axis", xyz="0 0 1")
            lower, upper = robot.joint_limits[k - 1] / (1.0 if kind == "revolute" else _MM_PER_M)
            ET.SubElement(joint, "limit", lower=repr(float(lower)), upper=repr(float(upper)), effort="0",
                          velocity="0")
    ET.indent(root, space="  ")
    return '<?xml version="1.0" encoding="utf-8"?>\n' + ET.tostring(root, encoding="unicode") + "\n"


def urdf_omissions(robot) -> list[str]:
    """What of ``robot`` a URDF cannot hold, one sentence each (empty: the URDF is the whole model).

    URDF describes rigid links: a robot's gravity compliance (``robot.compliance``,
    :mod:`kincal.model.compliance`) has no place in it.
    """
    robot = require_robot(robot)
    if not robot.compliance:
        return []
    terms = ", ".join(f"joint {j}: k = {k:.6g} rad/m" for j, k in robot.compliance.items())
    return [(f"the gravity compliance ({terms}; q_j -> q_j + k_j g_j(q)): URDF has rigid links only, so the URDF "
             "alone predicts the arm as if it were rigid")]


def write_urdf(robot, path) -> Path:
    """Write :func:`robot_to_urdf` to ``path`` atomically (:func:`kincal.io.files.atomic_write`)."""
    return atomic_write(path, robot_to_urdf(robot))


# ---------------------------------------------------------------------------
# Import: the chain
# ---------------------------------------------------------------------------


@dataclass(frozen=True)
class URDFJoint:
    """One joint on the root-to-tip path (lengths in mm)."""

    name: str
    kind: str  # "fixed", "revolute", "continuous", "prismatic"
    parent: str
    child: str
    origin: np.ndarray  # (4, 4), parent link -> joint frame
    axis: np.ndarray  # (3,), unit, in the joint frame
    limits: tuple[float, float] | None  # rad or mm


@dataclass(frozen=True)
class URDFChain:
    """The root-to-tip path of a URDF (see :func:`parse_urdf`)."""

    name: str
    root: str
    tip: str
    flange: str
    joints: tuple[URDFJoint, ...]

    @property
    def movable(self) -> tuple[URDFJoint, ...]:
        return tuple(j for j in self.joints if j.kind != "fixed")


def _floats(text, count, where):
    """``count`` finite numbers of an attribute (the strict syntax of :mod:`kincal.io.numbers`)."""
    cells = (text or "").split()
    if len(cells) != count or first_non_number(cells) is not None:
        raise URDFError(f"{where} must be {count} numbers, got {text!r}")
    values = np.array(cells, dtype=float)
    if not np.all(np.isfinite(values)):
        raise URDFError(f"{where} must be {count} finite numbers, got {text!r}")
    return values


def parse_urdf(source, *, tip: str | None = None, where: str | None = None) -> URDFChain:
    """Parse the serial chain of a URDF from its root link to ``tip``.

    Parameters
    ----------
    source : str or os.PathLike
        URDF file path, or the XML text itself (starting with ``<``).
    tip : str, optional
        Tip link; default ``smr`` if present, else ``flange``, else the only leaf.
    where : str, optional
        Name used in error messages (default: the path).

    Raises
    ------
    URDFError
        Malformed XML, no single root, no path to the tip, unsupported joint types
        (floating, planar, mimic), or bad numbers; the message names the file and joint.
    """
    text = str(source)
    if text.lstrip().startswith("<"):
        where = where or "URDF text"
    else:
        where = where or f"URDF file {text!r}"
        try:
            text = read_text(text, "URDF file")
        except InputError as exc:
            raise URDFError(str(exc)) from None
    try:
        root = ET.fromstring(text)
    except ET.ParseError as exc:
        raise URDFError(f"{where} is not valid XML: {exc}") from None
    if root.tag != "robot":
        raise URDFError(f"{where}: the root element must be <robot>, got <{root.tag}>")
    links = [link.get("name") for link in root.findall("link")]
    joints = {}  # by child link
    for element in root.findall("joint"):
        joint = _read_joint(element, where)
        if joint.child in joints:
            raise URDFError(f"{where}: link {joint.child!r} is the child of two joints")
        joints[joint.child] = joint
    roots = [link for link in links if link not in joints]
    if len(roots) != 1:
        raise URDFError(f"{where}: expected one root link, found {roots or 'none'}")
    if tip is None:
        parents = {joint.parent for joint in joints.values()}
        leaves = [link for link in links if link not in parents]
        tip = "smr" if "smr" in links else "flange" if "flange" in links else (leaves[0] if len(leaves) == 1 else None)
        if tip is None:
            raise URDFError(f"{where}: the tree has several leaves ({', '.join(leaves)}); "
                            "name the tip link 'smr' or 'flange'")
    if tip not in links:
        raise URDFError(f"{where}: no link named {tip!r}")
    path, link = [], tip
    while link != roots[0]:
        if link not in joints:
            raise URDFError(f"{where}: link {link!r} is not connected to the root {roots[0]!r}")
        path.append(joints[link])
        link = joints[link].parent
    path.reverse()
    for joint in path:
        if joint.kind in ("floating", "planar"):
            raise URDFError(f"{where}: joint {joint.name!r} is {joint.kind}: not a serial arm joint")
    if not any(j.kind != "fixed" for j in path):
        raise URDFError(f"{where}: no movable joint between {roots[0]!r} and {tip!r}")
    flange = "flange" if "flange" in [j.child for j in path] else tip
    return URDFChain(name=root.get("name") or "URDF robot", root=roots[0], tip=tip, flange=flange, joints=tuple(path))


def _read_joint(element: ET.Element, where: str) -> URDFJoint:
    """One ``<joint>`` element: type, links, origin [mm], unit axis and limits [rad or mm]."""
    name = element.get("name") or "?"
    where = f"{where}: joint {name!r}"
    kind = element.get("type")
    if kind not in ("fixed", "revolute", "continuous", "prismatic", "floating", "planar"):
        raise URDFError(f"{where}: unknown type {kind!r}")
    parent, child = element.find("parent"), element.find("child")
    if parent is None or child is None:
        raise URDFError(f"{where}: needs <parent link=...> and <child link=...>")
    origin = np.eye(4)
    node = element.find("origin")
    if node is not None:
        origin[:3, 3] = _floats(node.get("xyz", "0 0 0"), 3, f"{where} origin xyz") * _MM_PER_M
        origin[:3, :3] = rpy_to_matrix(_floats(node.get("rpy", "0 0 0"), 3, f"{where} origin rpy"))
    node = element.find("axis")
    axis = np.array([1.0, 0.0, 0.0]) if node is None else _floats(node.get("xyz"), 3, f"{where} axis xyz")
    norm = float(np.linalg.norm(axis))
    if kind != "fixed" and norm < 1e-12:
        raise URDFError(f"{where}: axis is the zero vector")
    limits = (-2 * math.pi, 2 * math.pi) if kind == "continuous" else None
    node = element.find("limit")
    if kind in ("revolute", "prismatic"):
        if node is None or node.get("lower") is None or node.get("upper") is None:
            raise URDFError(f"{where}: a {kind} joint needs <limit lower=... upper=...>")
        factor = 1.0 if kind == "revolute" else _MM_PER_M
        lower, upper = (_floats(node.get(key), 1, f"{where} limit {key}")[0] * factor for key in ("lower", "upper"))
        if lower > upper:
            raise URDFError(f"{where}: limit lower {lower} > upper {upper}")
        limits = (lower, upper)
    if element.find("mimic") is not None:
        raise URDFError(f"{where}: mimic joints are not part of a serial arm kincal can calibrate")
    return URDFJoint(name, kind, parent.get("link"), child.get("link"), origin, axis / (norm or 1.0), limits)


def urdf_forward(chain: URDFChain, q, *, link: str | None = None) -> np.ndarray:
    """Root-to-link transforms of a URDF chain, batched, in mm.

    Parameters
    ----------
    chain : URDFChain
    q : array_like, shape (M, n_movable)
        Joint values [rad, mm] in chain order.
    link : str, optional
        Link on the chain (default the tip).

    Returns
    -------
    root_T_link : ndarray, shape (M, 4, 4)
    """
    q = np.atleast_2d(np.asarray(q, dtype=float))
    if q.shape[1] != len(chain.movable):
        raise ValueError(f"q has {q.shape[1]} values per configuration, the chain {len(chain.movable)} joints")
    link = link or chain.tip
    out = np.broadcast_to(np.eye(4), (q.shape[0], 4, 4)).copy()
    k = 0
    for joint in chain.joints:
        out = out @ joint.origin
        if joint.kind != "fixed":
            motion = np.broadcast_to(np.eye(4), out.shape).copy()
            if joint.kind == "prismatic":
                motion[:, :3, 3] = q[:, k, None] * joint.axis
            else:
                motion[:, :3, :3] = rotation_exp(q[:, k, None] * joint.axis)  # joint.axis is a unit vector
            out = out @ motion
            k += 1
        if joint.child == link:
            return out
    if link != chain.root:
        raise ValueError(f"link {link!r} is not on the chain")
    return out


# ---------------------------------------------------------------------------
# Import: the DH description
# ---------------------------------------------------------------------------


def _unit(v):
    return v / np.linalg.norm(v)


def _perp(v, axis):
    """Component of v perpendicular to a unit axis."""
    return v - (v @ axis) * axis


def _first_perp(axis, *candidates):
    """The first of the ``candidates``' components perpendicular to ``axis`` that is not (nearly) zero, else the last."""
    for v in candidates:
        x = _perp(v, axis)
        if not np.linalg.norm(x) < 1e-9:
            break
    return x


def _link_parameters(before: np.ndarray, after: np.ndarray):
    """Modified-DH (Hayati) parameters of the link from frame ``before`` to ``after`` (world 4x4)."""
    r, o = before[:3, :3], before[:3, 3]
    z = r.T @ after[:3, 2]
    beta = math.asin(max(-1.0, min(1.0, z[0])))
    alpha = math.atan2(-z[1], z[2])
    x_prime = r @ (rot("x", alpha) @ rot("y", beta))[:3, 0]
    step = after[:3, 3] - o
    a = float(step @ x_prime)
    d = float(step @ after[:3, 2])
    x_after = after[:3, 0]
    theta = math.atan2(float(np.cross(x_prime, x_after) @ after[:3, 2]), float(x_prime @ x_after))
    return alpha, beta, a, d, theta


def _frame(x, z, origin):
    """The frame with axes ``x`` and ``z`` (unit) at ``origin``; ``x`` is made exactly perpendicular to ``z``.

    A second projection: an ``x`` taken as the small perpendicular part of a vector nearly along
    ``z`` (a URDF ``rpy`` of 1.5708 rather than π/2) keeps a relative error of ``eps / |perp|``
    after one, enough to read as a Hayati tilt of the next link.
    """
    x = _unit(_perp(x, z))
    m = np.eye(4)
    m[:3, 0], m[:3, 2] = x, z
    m[:3, 1] = np.cross(z, x)
    m[:3, 3] = origin
    return m


def chain_to_robot(chain: URDFChain, *, where: str = "URDF") -> Robot:
    """Modified-DH :class:`~kincal.model.robot.Robot` with the same kinematics as a URDF chain.

    See the module notes.  The result is checked against :func:`urdf_forward`
    (:data:`READ_TOLERANCE_MM`) on 200 configurations drawn within the joint limits.
    """
    movable = chain.movable
    n = len(movable)
    zero = np.zeros((1, n))
    # Joint frames at q = 0 (world = root link): points and unit directions of the axes.
    frames = [urdf_forward(chain, zero, link=joint.child)[0] for joint in movable]  # at q = 0: joint = child frame
    parent_frame = urdf_forward(chain, zero, link=movable[0].parent)[0] if movable[0].parent != chain.root else np.eye(4)
    u = [f[:3, :3] @ j.axis for f, j in zip(frames, movable)]
    p = [f[:3, 3] for f in frames]
    types = tuple("R" if j.kind in ("revolute", "continuous") else "P" for j in movable)
    # Frame 0: z along axis 1, origin the projection of joint 1's parent-link origin on axis 1.
    o0 = p[0] + ((parent_frame[:3, 3] - p[0]) @ u[0]) * u[0]
    dh_frames = [_frame(_unit(_first_perp(u[0], parent_frame[:3, 0], parent_frame[:3, 1])), u[0], o0)]
    for i in range(n):
        z = u[i]
        urdf_x = frames[i][:3, 0]
        if i == n - 1:
            origin = p[i] + ((frames[i][:3, 3] - p[i]) @ z) * z
            dh_frames.append(_frame(_unit(_first_perp(z, urdf_x, dh_frames[-1][:3, 0])), z, origin))
            break
        nxt, pn = u[i + 1], p[i + 1]
        cross = np.cross(z, nxt)
        if np.linalg.norm(cross) > NEAR_PARALLEL_RAD:  # common normal
            normal = _unit(cross)
            w = pn - p[i]
            lhs = np.column_stack([z, -nxt])
            t = np.linalg.lstsq(lhs, w - (w @ normal) * normal, rcond=None)[0]
            origin, x = p[i] + t[0] * z, normal
        else:  # parallel or nearly: x towards the next axis; origin on this axis
            origin = p[i] + ((frames[i][:3, 3] - p[i]) @ z) * z
            x = _unit(_first_perp(z, pn - origin, urdf_x, dh_frames[-1][:3, 0]))  # the URDF's x if coincident
            y = np.cross(z, x)
            tilt = math.atan2(-(nxt @ y), nxt @ z)  # alpha of the next link
            height = (pn - origin) @ z
            if abs(math.sin(tilt) * height) > 1e-12:  # move the origin level with the next axis point
                origin = origin + height * z
        if x @ urdf_x < 0:
            x = -x
        dh_frames.append(_frame(x, z, origin))
    dh, beta, hayati = [], np.zeros(n), []
    for i in range(n):
        alpha, b, a, d, theta = _link_parameters(dh_frames[i], dh_frames[i + 1])
        if abs(b) > 1e-14:
            if types[i] != "R" or i == 0:
                raise URDFError(f"{where}: joint {movable[i].name!r}: its axis is nearly parallel to the previous "
                                "one, which only a revolute joint after the first can describe (Hayati)")
            hayati.append(i + 1)
            beta[i] = b
        dh.append([alpha, a, d, theta])
    flange_world = urdf_forward(chain, zero, link=chain.flange)[0]
    tip_world = urdf_forward(chain, zero, link=chain.tip)[0]
    flange = invert_transform(dh_frames[-1]) @ flange_world
    smr = (invert_transform(flange_world) @ tip_world)[:3, 3]
    check_text(chain.name, f"{where}: robot name")
    robot = Robot(name=chain.name, convention="modified", dh=np.array(dh), joint_types=types,
                  joint_limits=np.array([j.limits for j in movable]), base=_orthonormalise(dh_frames[0]),
                  flange=_orthonormalise(flange), smr=smr,
                  source=f"read from {where} by kincal.formats.urdf.read_urdf (modified DH re-derived from the joint axes)",
                  hayati=tuple(hayati), beta=beta)
    _check_against_chain(robot, chain, where)
    return robot


def _orthonormalise(transform):
    """``transform`` with its rotation part the nearest rotation (rounding removed)."""
    out = transform.copy()
    out[:3, :3] = nearest_rotation(transform[:3, :3])
    return out


def _check_against_chain(robot: Robot, chain: URDFChain, where: str) -> None:
    rng = np.random.default_rng(0)
    q = rng.uniform(robot.joint_limits[:, 0], robot.joint_limits[:, 1], size=(200, robot.n_joints))
    expected = urdf_forward(chain, q)[:, :3, 3]
    difference = float(np.abs(smr_positions(robot, q) - expected).max())
    if not difference <= READ_TOLERANCE_MM:
        raise URDFError(f"{where}: the DH description differs from the URDF chain by {difference:.3g} mm "
                        "(please report this file)")


def read_urdf(path, *, tip: str | None = None) -> Robot:
    """Read a URDF of a serial arm as a kincal :class:`~kincal.model.robot.Robot` (modified DH).

    Parameters
    ----------
    path : str or os.PathLike
        The URDF file.
    tip : str, optional
        Tip link (the SMR or tool point); default ``smr``, else ``flange``, else the only leaf.

    Returns
    -------
    Robot
        World frame = the URDF's root link; same SMR position as the URDF's tip for
        every joint value (checked to :data:`READ_TOLERANCE_MM`).

    Raises
    ------
    URDFError
        See :func:`parse_urdf`; also if the chain cannot be written in DH form.
    """
    where = f"URDF file {str(path)!r}"
    return chain_to_robot(parse_urdf(str(path), tip=tip, where=where), where=where)
