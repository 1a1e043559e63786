"""Robot files: read and write :class:`~kincal.model.robot.Robot` as TOML (``schema = "kincal-robot/2"``).

The keys are those of the book chapter "Calibrate your own arm" (section "The robot file"):
``schema``, ``name``, ``convention``, ``length_unit`` (mm/m), ``angle_unit`` (deg/rad), ``source``,
``[notes]``, one ``[[joints]]`` table per joint (``type``, ``alpha``, ``a``, ``d``, ``theta``,
``limits``, optionally ``hayati`` and ``beta``), ``[base]`` and ``[flange]`` (``translation`` and
``rpy``, ``R = Rz(yaw) Ry(pitch) Rx(roll)``, or ``matrix``), ``[smr] position`` and ``[compliance]``
(``model = "gravity-lever"``, ``joints``, ``k_rad_per_m`` in rad/m whatever the units).

Strings (``name``, ``source``, ``[notes]`` keys and values) may not hold control characters (``source`` and
the notes may hold tabs and newlines).  The writer goes through :mod:`tomli_w`, so every robot the
reader accepts is written and read back equal (exactly with ``angle_unit="rad"``).  Every error
names the file and the key (and joint) at fault.
"""

from __future__ import annotations

import math
import tomllib
import unicodedata
from pathlib import Path

import numpy as np
import tomli_w

from kincal.errors import InputError
from kincal.io.files import atomic_write
from kincal.io.json import read_toml
from kincal.model.orientation import rpy_to_matrix
from kincal.model.robot import Robot, RobotError
from kincal.units import angle_factor, length_factor

SCHEMA = "kincal-robot/2"
#: The one compliance model a robot file holds (:mod:`kincal.model.compliance`).
COMPLIANCE_MODEL = "gravity-lever"
_TOP_KEYS = {"schema", "name", "convention", "length_unit", "angle_unit", "source", "notes",
             "joints", "base", "flange", "smr", "compliance"}
_COMPLIANCE_KEYS = {"model", "joints", "k_rad_per_m"}
_JOINT_KEYS = {"type", "alpha", "a", "d", "theta", "limits", "hayati", "beta"}
_FRAME_KEYS = {"matrix", "translation", "rpy"}
_TYPE_ALIASES = {"R": "R", "revolute": "R", "P": "P", "prismatic": "P"}


def _number(value, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise RobotError(f"{where} must be a number, got {value!r}")
    if not math.isfinite(value):
        raise RobotError(f"{where} must be finite, got {value!r}")
    return float(value)


def _vector(value, size: int, where: str) -> np.ndarray:
    if not isinstance(value, list) or len(value) != size:
        raise RobotError(f"{where} must be a list of {size} numbers, got {value!r}")
    return np.array([_number(v, f"{where}[{i}]") for i, v in enumerate(value)])


def check_text(value, where: str, *, multiline: bool = False) -> str:
    """A string field of a robot without control characters (tab and newline allowed where ``multiline``).

    Raises
    ------
    RobotError
        Naming ``where``, the character and its position.
    """
    if not isinstance(value, str):
        raise RobotError(f"{where} must be a string, got {value!r}")
    allowed = "\t\n" if multiline else ""
    for k, char in enumerate(value):
        if unicodedata.category(char) in ("Cc", "Zl", "Zp") and char not in allowed:
            raise RobotError(f"{where} contains the control character {char!r} at position {k}: "
                             "not allowed in a robot file" + (" (tab and newline are)" if multiline else ""))
    return value


def _compliance(table, where: str, n_joints: int) -> dict:
    _check_keys(table, _COMPLIANCE_KEYS, where)
    missing = sorted(_COMPLIANCE_KEYS - set(table))
    if missing:
        raise RobotError(f"{where}: missing key(s) {missing}")
    if table["model"] != COMPLIANCE_MODEL:
        raise RobotError(f"{where}: model {table['model']!r} is not supported (expected {COMPLIANCE_MODEL!r})")
    joints, k = table["joints"], table["k_rad_per_m"]
    if not isinstance(joints, list) or not all(isinstance(j, int) and not isinstance(j, bool) for j in joints) \
            or len(set(joints)) != len(joints):
        raise RobotError(f"{where}.joints must be a list of distinct joint numbers (1..{n_joints}), got {joints!r}")
    values = _vector(k, len(joints), f"{where}.k_rad_per_m")
    return dict(zip(joints, values.tolist()))


def _frame(table, where: str, to_mm: float, to_rad: float) -> np.ndarray:
    _check_keys(table, _FRAME_KEYS, where)
    if "matrix" in table:
        if {"translation", "rpy"} & set(table):
            raise RobotError(f"{where}: give either 'matrix' or 'translation'/'rpy', not both")
        rows = table["matrix"]
        if not isinstance(rows, list) or len(rows) != 4:
            raise RobotError(f"{where}.matrix must be 4 rows of 4 numbers")
        matrix = np.array([_vector(r, 4, f"{where}.matrix[{i}]") for i, r in enumerate(rows)])
        matrix[:3, 3] *= to_mm
    else:
        matrix = np.eye(4)
        if "translation" in table:
            matrix[:3, 3] = _vector(table["translation"], 3, f"{where}.translation") * to_mm
        if "rpy" in table:
            matrix[:3, :3] = rpy_to_matrix(_vector(table["rpy"], 3, f"{where}.rpy") * to_rad)
    return matrix


def robot_from_dict(data: dict, *, where: str = "robot") -> Robot:
    """Build a :class:`Robot` from the parsed contents of a robot file.

    Parameters
    ----------
    data : dict
        Parsed TOML (see the module docstring for the schema).
    where : str
        Prefix for error messages, usually the file name.
    """
    if not isinstance(data, dict):
        raise RobotError(f"{where}: a robot file must be a TOML table")
    _check_keys(data, _TOP_KEYS, where)
    schema = data.get("schema", SCHEMA)
    if schema != SCHEMA:
        raise RobotError(f"{where}: schema {schema!r} is not supported (expected {SCHEMA!r})")
    for key in ("name", "convention", "joints"):
        if key not in data:
            raise RobotError(f"{where}: missing required key {key!r}")
    try:
        to_mm = length_factor(data.get("length_unit", "mm"), where=f"{where}: length_unit: ")
        to_rad = angle_factor(data.get("angle_unit", "deg"), where=f"{where}: angle_unit: ")
    except ValueError as exc:
        raise RobotError(str(exc)) from None
    joints = data["joints"]
    if not isinstance(joints, list) or not joints:
        raise RobotError(f"{where}: 'joints' must be a non-empty array of tables ([[joints]])")
    dh, types, limits, beta = zip(*(_joint(joint, f"{where}: joint {i}", to_mm, to_rad)
                                    for i, joint in enumerate(joints, start=1)))
    smr_table = data.get("smr", {})
    if not isinstance(smr_table, dict):
        raise RobotError(f"{where}: [smr] must be a table with the single key 'position'")
    _check_keys(smr_table, {"position"}, f"{where}: [smr]")
    notes = data.get("notes", {})
    if not isinstance(notes, dict):
        raise RobotError(f"{where}: [notes] must map field names to strings")
    for key, text in notes.items():
        check_text(key, f"{where}: [notes] key {key!r}")
        check_text(text, f"{where}: [notes] {key}", multiline=True)
    fields = dict(
        name=check_text(data["name"], f"{where}: name"),
        convention=check_text(data["convention"], f"{where}: convention"),
        base=_frame(data.get("base", {}), f"{where}: [base]", to_mm, to_rad),
        flange=_frame(data.get("flange", {}), f"{where}: [flange]", to_mm, to_rad),
        smr=_vector(smr_table.get("position", [0.0, 0.0, 0.0]), 3, f"{where}: [smr] position") * to_mm,
        source=check_text(data.get("source", ""), f"{where}: source", multiline=True),
        compliance=_compliance(data["compliance"], f"{where}: [compliance]", len(joints)) if "compliance" in data else {})
    try:
        return Robot(dh=np.array(dh), joint_types=types, joint_limits=np.array(limits), notes=notes,
                     hayati=tuple(i for i, joint in enumerate(joints, start=1) if joint.get("hayati")),
                     beta=np.array(beta), **fields)
    except RobotError as exc:
        raise RobotError(f"{where}: {exc}") from None


def _check_keys(table, allowed: set, where: str) -> None:
    if not isinstance(table, dict):
        raise RobotError(f"{where} must be a table")
    unknown = set(table) - allowed
    if unknown:
        raise RobotError(f"{where}: unknown key(s) {sorted(unknown)} (allowed: {sorted(allowed)})")


def _joint(joint, where: str, to_mm: float, to_rad: float):
    """One ``[[joints]]`` table: its DH row ``(alpha, a, d, theta)`` [rad, mm], type, limits and beta [rad]."""
    _check_keys(joint, _JOINT_KEYS, where)
    kind = joint.get("type", "R")
    if kind not in _TYPE_ALIASES:
        raise RobotError(f"{where}: type {kind!r} is not one of {sorted(_TYPE_ALIASES)}")
    kind = _TYPE_ALIASES[kind]
    for key in ("alpha", "a", "d", "limits"):
        if key not in joint:
            raise RobotError(f"{where}: missing required key {key!r}")
    row = [_number(joint["alpha"], f"{where} alpha") * to_rad, _number(joint["a"], f"{where} a") * to_mm,
           _number(joint["d"], f"{where} d") * to_mm, _number(joint.get("theta", 0.0), f"{where} theta") * to_rad]
    limits = _vector(joint["limits"], 2, f"{where} limits")
    if limits[0] > limits[1]:  # here, in the file's units (Robot would say it in mm and rad)
        raise RobotError(f"{where} limits {limits.tolist()} must be [lower, upper]")
    flag = joint.get("hayati", False)
    if not isinstance(flag, bool):
        raise RobotError(f"{where}: hayati must be true or false, got {flag!r}")
    if "beta" in joint and not flag:
        raise RobotError(f"{where}: beta is only allowed with hayati = true")
    beta = _number(joint.get("beta", 0.0), f"{where} beta") * to_rad
    return row, kind, limits * (to_rad if kind == "R" else to_mm), beta


def read_robot_file(path) -> Robot:
    """Read a robot file (TOML) through :func:`kincal.io.json.read_toml` (once, regular files only).

    Raises
    ------
    RobotError
        If the file cannot be read, is not valid TOML, or does not follow the schema; the
        message names the file and the key at fault.
    """
    path = Path(path)
    where = f"robot file {str(path)!r}"
    if path.is_dir():
        raise RobotError(f"{where} is a directory")
    try:
        data = read_toml(path, "robot file")
    except InputError as exc:  # missing, a special file, too big, not UTF-8, nested too deep
        raise RobotError(str(exc)) from None
    except tomllib.TOMLDecodeError as exc:
        raise RobotError(f"{where} is not valid TOML: {exc}") from None
    return robot_from_dict(data, where=where)


def robot_to_dict(robot: Robot, *, angle_unit: str = "deg", length_unit: str = "mm") -> dict:
    """The robot-file table of ``robot`` (the inverse of :func:`robot_from_dict`).

    Frames are written as full matrices, so a round trip is exact up to the
    unit conversion (exact for ``angle_unit="rad"``, ``length_unit="mm"``).
    """
    to_rad, to_mm = angle_factor(angle_unit), length_factor(length_unit)
    data = {"schema": SCHEMA, "name": robot.name, "convention": robot.convention, "length_unit": length_unit,
            "angle_unit": angle_unit, "source": robot.source}
    if robot.notes:
        data["notes"] = dict(robot.notes)
    data["joints"] = []
    for i, (kind, (alpha, a, d, theta)) in enumerate(zip(robot.joint_types, robot.dh.tolist())):
        joint = {"type": kind, "alpha": alpha / to_rad, "a": a / to_mm, "d": d / to_mm, "theta": theta / to_rad,
                 "limits": (robot.joint_limits[i] / (to_rad if kind == "R" else to_mm)).tolist()}
        if i + 1 in robot.hayati:
            joint.update(hayati=True, beta=float(robot.beta[i] / to_rad))
        data["joints"].append(joint)
    for key in ("base", "flange"):
        matrix = np.array(getattr(robot, key), dtype=float)
        if not np.array_equal(matrix, np.eye(4)):
            matrix[:3, 3] /= to_mm
            data[key] = {"matrix": matrix.tolist()}
    data["smr"] = {"position": (robot.smr / to_mm).tolist()}
    if robot.compliance:
        data["compliance"] = {"model": COMPLIANCE_MODEL, "joints": list(robot.compliance),
                              "k_rad_per_m": [float(k) for k in robot.compliance.values()]}
    return data


def robot_to_toml(robot: Robot, *, angle_unit: str = "deg", length_unit: str = "mm") -> str:
    """The robot-file text of ``robot`` (:func:`robot_to_dict` through :mod:`tomli_w`; it reads back equal)."""
    return (f"# kincal robot file (schema {SCHEMA}); see the book chapter 'Calibrate your own arm'\n"
            + tomli_w.dumps(robot_to_dict(robot, angle_unit=angle_unit, length_unit=length_unit)))


def write_robot_file(robot: Robot, path, **units) -> Path:
    """Write :func:`robot_to_toml` ``(robot, **units)`` to ``path`` atomically; return ``path``."""
    return atomic_write(path, robot_to_toml(robot, **units))
