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

import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from kincal.errors import InputError
from kincal.formats.table import data_rows, parse_numbers, suggest
from kincal.io.csv import rows as read_rows
from kincal.io.files import InputFileError, read_text
from kincal.model.orientation import rpy_to_matrix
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
        text = read_text(path, "targets file").removeprefix("\ufeff")
    except (InputFileError, FileNotFoundError) as exc:
        raise TargetsError(str(exc)) from None
    reader = read_rows(text, where, error=TargetsError)
    header = next((h for h in reader if any(cell.strip() for cell in h)), None)
    if header is None:
        raise TargetsError(f"{where} is empty (expected a header x_mm,y_mm,z_mm[,rx_deg,ry_deg,rz_deg][,q1_deg...])")
    header = [h.strip() for h in header]
    columns, joints = _parse_header(header, where, robot)
    rows = data_rows(reader, len(header), where, TargetsError)
    numeric = [columns[a] for a in ("x", "y", "z", "rx", "ry", "rz") if a in columns] + [joints[j] for j in sorted(joints)]
    values = parse_numbers(rows, [k for k, _ in numeric], header, where, TargetsError)
    values *= [LENGTH_TO_MM.get(unit) or ANGLE_TO_RAD[unit] for _, unit in numeric]
    rotations = None
    if "rx" in columns:
        rotations = rpy_to_matrix(values[:, 3:6])  # Rz(rz) Ry(ry) Rx(rx)
    name_column = header.index("name") if "name" in header else None
    names = tuple(row[name_column] if name_column is not None else str(r) for r, row in enumerate(rows, start=1))
    return Targets(positions=values[:, :3], rotations=rotations, joints=values[:, 6 if rotations is not None else 3:]
                   if joints else None, names=names, source=str(path))


def _parse_header(header: list[str], where: str, robot):
    """``{axis: (column, unit)}`` of positions and rotations, ``{joint number: (column, unit)}``."""
    columns: dict[str, tuple[int, str]] = {}
    joints: dict[int, tuple[int, str]] = {}
    units: dict[str, str] = {}
    for k, name in enumerate(header):
        if not name:
            raise TargetsError(f"{where}: column {k + 1} has an empty name")
        if name in header[:k]:
            raise TargetsError(f"{where}: duplicate column {name!r} (columns {header.index(name) + 1} and {k + 1})")
        m = _POSITION.match(name) or _ROTATION.match(name)
        kind = None if m is None else "length" if len(m.group(1)) == 1 else "angle"
        if m and m.group(2) in (LENGTH_TO_MM if kind == "length" else ANGLE_TO_RAD):
            if units.setdefault(kind, m.group(2)) != m.group(2):
                what = "position" if kind == "length" else "orientation"
                raise TargetsError(f"{where}: mixed {kind} units in the {what} columns ({name!r})")
            columns[m.group(1)] = (k, m.group(2))
        elif (m := _JOINT.match(name)) and (m.group(2) in ANGLE_TO_RAD or m.group(2) in LENGTH_TO_MM) \
                and int(m.group(1)) >= 1:
            joints[int(m.group(1))] = (k, m.group(2))
        elif name != "name":
            known = ["x_mm", "y_mm", "z_mm", "rx_deg", "ry_deg", "rz_deg", "q1_deg", "name"]
            raise TargetsError(f"{where}: unknown column {name!r}{suggest(name, known)}; expected x_mm,y_mm,z_mm "
                               "(or _m), optionally rx_deg,ry_deg,rz_deg (or _rad), q1_deg..qN_deg (the "
                               "controller's joints) and name")
    missing = [a for a in "xyz" if a not in columns]
    if missing:
        raise TargetsError(f"{where}: missing position column(s) {', '.join(f'{a}_mm' for a in missing)}")
    absent = [a for a in ("rx", "ry", "rz") if a not in columns]
    if 0 < len(absent) < 3:
        raise TargetsError(f"{where}: orientation needs rx, ry and rz; missing {', '.join(f'{a}_deg' for a in absent)}")
    if joints:
        n = max(joints)
        absent = [f"q{j}" for j in range(1, n + 1) if j not in joints]
        if absent:
            raise TargetsError(f"{where}: missing joint column(s) {', '.join(absent)}")
        if robot is not None and n != robot.n_joints:
            raise TargetsError(f"{where}: {n} joint columns but robot {robot.name!r} has {robot.n_joints} joints")
        for j, kind in enumerate(robot.joint_types if robot is not None else (), start=1):
            if (joints[j][1] in ANGLE_TO_RAD) != (kind == "R"):
                raise TargetsError(f"{where}: column {header[joints[j][0]]!r} has the wrong unit for joint {j} "
                                   f"({'revolute: _deg or _rad' if kind == 'R' else 'prismatic: _mm or _m'})")
    return columns, joints
