"""Cartesian target files for :mod:`kincal.arm.compensation` (read, validated, with named errors).

A targets file is a CSV with one header line and one target per line; every column name
carries its unit, as in measurement files (:mod:`kincal.formats.dataset`):

=============================  =============================================================
column                         meaning
=============================  =============================================================
``x_mm, y_mm, z_mm``           tool-point position in the world frame (or ``x_m`` …), required
``rx_deg, ry_deg, rz_deg``     optional tool orientation, ``R = Rz(rz) Ry(ry) Rx(rx)``
                               (or ``_rad``); all three or none
``q1_deg`` … ``qN_deg``        optional: the controller's own joint solution for the target
                               (or ``_rad``; ``_mm``/``_m`` for prismatic joints)
``name``                       optional label (e.g. the program's point name)
=============================  =============================================================

Errors (:class:`TargetsError`) name the file, the data row (file line = row + 1) and the
column: unknown or duplicate columns, missing axes, mixed units, empty or non-numeric
cells, NaN or infinite values, joint columns that do not match the robot.
"""

from __future__ import annotations

import difflib
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from kincal.errors import InputError
from kincal.io.csv import rows as csv_rows
from kincal.io.files import MAX_CONFIG_BYTES, InputFileError, read_input
from kincal.units import ANGLE_TO_RAD, LENGTH_TO_MM

_POSITION = re.compile(r"^([xyz])_([a-z]+)$")
_ROTATION = re.compile(r"^(r[xyz])_([a-z]+)$")
_JOINT = re.compile(r"^q(\d+)_([a-z]+)$")


class TargetsError(InputError):
    """A targets file is malformed; the message names the file, row and column."""


@dataclass(frozen=True, eq=False)
class Targets:
    """Targets read from a file.

    Attributes
    ----------
    positions : ndarray, shape (M, 3)
        [mm], world frame.
    rotations : ndarray, shape (M, 3, 3) or None
    joints : ndarray, shape (M, n) or None
        The controller's joint solutions [rad, mm].
    names : tuple of str, length M
        Labels (``"1"``, ``"2"``… when the file has no ``name`` column).
    source : str
    """

    positions: np.ndarray
    rotations: np.ndarray | None
    joints: np.ndarray | None
    names: tuple
    source: str = ""

    def __len__(self) -> int:
        return self.positions.shape[0]


def _row(r: int) -> str:
    return f"data row {r} (file line {r + 1})"


def read_targets(path, robot=None) -> Targets:
    """Read a targets CSV (module notes).

    Parameters
    ----------
    path : str or os.PathLike
    robot : Robot, optional
        Checks the joint columns (count and type) against the arm.

    Raises
    ------
    TargetsError
    """
    path = Path(path)
    where = f"targets file {str(path)!r}"
    try:
        raw = read_input(path, "targets file", limit=MAX_CONFIG_BYTES, limit_name="kincal.io.files.MAX_CONFIG_BYTES")
    except (InputFileError, FileNotFoundError) as exc:
        raise TargetsError(str(exc)) from None
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError:
        raise TargetsError(f"{where} is not a UTF-8 text file") from None
    try:
        rows = list(csv_rows(text, where))
    except InputFileError as exc:
        raise TargetsError(str(exc)) from None
    rows = [r for r in rows if any(cell.strip() for cell in r)]
    if not rows:
        raise TargetsError(f"{where} is empty (expected a header x_mm,y_mm,z_mm[,rx_deg,ry_deg,rz_deg][,q1_deg...])")
    header = [h.strip() for h in rows[0]]
    data = rows[1:]
    if not data:
        raise TargetsError(f"{where} has a header but no targets")
    columns: dict[str, tuple[int, str]] = {}
    position_unit = rotation_unit = None
    joints: dict[int, tuple[int, str]] = {}
    name_column = None
    known = ["x_mm", "y_mm", "z_mm", "rx_deg", "ry_deg", "rz_deg", "q1_deg", "name"]
    for k, name in enumerate(header):
        if not name:
            raise TargetsError(f"{where}: column {k + 1} has an empty name")
        if name in header[:k]:
            raise TargetsError(f"{where}: duplicate column {name!r} (columns {header.index(name) + 1} and {k + 1})")
        if name == "name":
            name_column = k
            continue
        m = _POSITION.match(name)
        if m and m.group(2) in LENGTH_TO_MM:
            if position_unit not in (None, m.group(2)):
                raise TargetsError(f"{where}: mixed length units in the position columns ({name!r})")
            position_unit = m.group(2)
            columns[m.group(1)] = (k, m.group(2))
            continue
        m = _ROTATION.match(name)
        if m and m.group(2) in ANGLE_TO_RAD:
            if rotation_unit not in (None, m.group(2)):
                raise TargetsError(f"{where}: mixed angle units in the orientation columns ({name!r})")
            rotation_unit = m.group(2)
            columns[m.group(1)] = (k, m.group(2))
            continue
        m = _JOINT.match(name)
        if m and (m.group(2) in ANGLE_TO_RAD or m.group(2) in LENGTH_TO_MM) and int(m.group(1)) >= 1:
            joints[int(m.group(1))] = (k, m.group(2))
            continue
        match = difflib.get_close_matches(name.lower(), known, n=1, cutoff=0.6)
        hint = f" (did you mean {match[0]!r}?)" if match else ""
        raise TargetsError(f"{where}: unknown column {name!r}{hint}; expected x_mm,y_mm,z_mm (or _m), optionally "
                           "rx_deg,ry_deg,rz_deg (or _rad), q1_deg..qN_deg (the controller's joints) and name")
    missing = [a for a in "xyz" if a not in columns]
    if missing:
        raise TargetsError(f"{where}: missing position column(s) {', '.join(f'{a}_mm' for a in missing)}")
    rotation_axes = [a for a in ("rx", "ry", "rz") if a in columns]
    if rotation_axes and len(rotation_axes) != 3:
        absent = [a for a in ("rx", "ry", "rz") if a not in columns]
        raise TargetsError(f"{where}: orientation needs rx, ry and rz; missing {', '.join(f'{a}_deg' for a in absent)}")
    if joints:
        n = max(joints)
        absent = [f"q{j}" for j in range(1, n + 1) if j not in joints]
        if absent:
            raise TargetsError(f"{where}: missing joint column(s) {', '.join(absent)}")
        if robot is not None:
            if n != robot.n_joints:
                raise TargetsError(f"{where}: {n} joint columns but robot {robot.name!r} has {robot.n_joints} joints")
            for j, kind in enumerate(robot.joint_types, start=1):
                unit = joints[j][1]
                if (unit in ANGLE_TO_RAD) != (kind == "R"):
                    raise TargetsError(f"{where}: column {header[joints[j][0]]!r} has the wrong unit for joint {j} "
                                       f"({'revolute: _deg or _rad' if kind == 'R' else 'prismatic: _mm or _m'})")
    numeric = [columns[a] for a in "xyz"] + [columns[a] for a in rotation_axes]
    numeric += [joints[j] for j in sorted(joints)]
    values = np.empty((len(data), len(numeric)))
    for r, row in enumerate(data, start=1):
        if len(row) != len(header):
            raise TargetsError(f"{where}: {_row(r)} has {len(row)} fields, the header {len(header)}")
        for c, (k, unit) in enumerate(numeric):
            cell = row[k].strip()
            try:
                value = float(cell)
            except ValueError:
                raise TargetsError(f"{where}: {_row(r)}, column {header[k]!r}: "
                                   f"{cell or '<empty>'!r} is not a number") from None
            if not np.isfinite(value):
                raise TargetsError(f"{where}: {_row(r)}, column {header[k]!r}: {cell!r} is not a finite number")
            values[r - 1, c] = value * (LENGTH_TO_MM.get(unit) or ANGLE_TO_RAD[unit])
    positions = values[:, :3]
    rotations = None
    if rotation_axes:
        rotations = Rotation.from_euler("xyz", values[:, 3:6]).as_matrix()  # extrinsic: Rz(rz) Ry(ry) Rx(rx)
    q = values[:, 3 + len(rotation_axes):] if joints else None
    names = tuple(row[name_column].strip() for row in data) if name_column is not None else tuple(
        str(r) for r in range(1, len(data) + 1))
    return Targets(positions=positions, rotations=rotations, joints=q, names=names, source=str(path))
