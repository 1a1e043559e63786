"""Import measurement files as instruments and controllers export them.

A laser tracker or a robot controller writes its own kind of table: another delimiter, a decimal
comma, its own column names, joints in rad or deg, positions in m or mm, sometimes per-point
standard deviations and a measured orientation.  An :class:`ImportMapping` says how to read such a
file, and :func:`import_measurements` turns it into a :class:`~kincal.model.dataset.Dataset` (written
by :func:`kincal.formats.dataset.write_dataset` in the project's format).

Mapping file (``schema = "kincal-import/1"``, TOML)::

    schema = "kincal-import/1"
    delimiter = ";"                 # one character; "\\t" for tabs
    decimal = ","                   # "." (default) or ","
    robot = "ur10"                  # optional: checked against, named in the sidecar

    [joints]
    columns = ["shoulder_pan_joint", "...", "wrist_3_joint"]   # q1..qn, in order
    unit = "rad"                    # "rad" or "deg" (revolute); "mm" or "m" (prismatic)

    [position]
    columns = ["measurement_x", "measurement_y", "measurement_z"]
    unit = "mm"                     # "mm" or "m"
    std_columns = ["measurement_std_x", "measurement_std_y", "measurement_std_z"]  # optional
    std_optional = true             # optional: a file without *all* std columns is read without them

    [orientation]                   # optional: full-pose measurements
    columns = ["measurement_rx", "measurement_ry", "measurement_rz"]
    unit = "deg"
    convention = "XYZ"              # Euler sequence, see below
    std_columns = ["measurement_std_rx", "measurement_std_ry", "measurement_std_rz"]  # optional

    [temperature]                   # optional
    column = "measurement_temperature"   # in degrees Celsius

    [metadata]                      # optional, copied into the sidecar
    instrument = "Leica AT960 with T-Mac"

**Euler conventions.**  ``convention`` names the axis sequence of the three orientation angles the
way :meth:`scipy.spatial.transform.Rotation.from_euler` does: upper case for intrinsic rotations
(``"XYZ"``: ``R = Rx(a) Ry(b) Rz(c)``), lower case for extrinsic ones (``"xyz"``: ``R = Rz(c) Ry(b)
Rx(a)``, the robot files' roll/pitch/yaw, which the dataset stores; other conventions are converted).
The standard deviations of the angles are kept as per-axis standard deviations of a small rotation
(exact for ``"xyz"`` at small angles, an approximation otherwise; it only sets weights).

Every column not named in the mapping is ignored and listed in the sidecar's metadata
(``ignored_columns``).  Errors (:class:`ImportFileError`, a
:class:`~kincal.model.dataset.DatasetError`) name the file, the data row and the column, or the
mapping key.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from kincal.formats.dataset import MAX_ABS_ANGLE_TURNS, MAX_ABS_LENGTH_MM, read_table_text
from kincal.formats.robots import load_robot
from kincal.formats.table import data_rows, library_units, parse_numbers, suggest
from kincal.io.csv import rows as read_rows
from kincal.io.files import InputFileError
from kincal.io.json import read_toml
from kincal.model.dataset import Dataset, DatasetError
from kincal.units import ANGLE_TO_RAD, LENGTH_TO_MM

__all__ = ["ImportFileError", "ImportMapping", "import_measurements", "read_mapping", "euler_to_rpy"]

SCHEMA = "kincal-import/1"

_TOP_KEYS = {"schema", "delimiter", "decimal", "robot", "joints", "position", "orientation", "temperature",
             "metadata"}
_SECTION_KEYS = {
    "joints": {"columns", "unit"},
    "position": {"columns", "unit", "std_columns", "std_optional"},
    "orientation": {"columns", "unit", "convention", "std_columns", "std_optional"},
    "temperature": {"column"},
}
_CONVENTIONS = {"xyz", "xzy", "yxz", "yzx", "zxy", "zyx", "xyx", "xzx", "yxy", "yzy", "zxz", "zyz"}


class ImportFileError(DatasetError):
    """A measurement file or a mapping cannot be imported (names file, row, column or key)."""


@dataclass(frozen=True)
class ImportMapping:
    """How to read one kind of measurement file: the mapping file's keys (module notes) as fields.

    ``joint_columns`` (q1..qn in order), ``position_columns`` and the optional ``*_std_columns``
    and ``orientation_columns`` are source column names (three each but the joints);
    ``joint_unit`` is an angle unit (revolute joints) or a length unit (prismatic);
    ``std_optional`` reads a file that has *none* of a group's standard-deviation columns without
    them; ``robot`` (name or file) is checked against; ``metadata`` is copied into the dataset's;
    ``source`` names the mapping in messages.
    """

    joint_columns: tuple
    joint_unit: str
    position_columns: tuple
    position_unit: str = "mm"
    position_std_columns: tuple | None = None
    orientation_columns: tuple | None = None
    orientation_unit: str = "deg"
    orientation_convention: str = "xyz"
    orientation_std_columns: tuple | None = None
    temperature_column: str | None = None
    std_optional: bool = False
    delimiter: str = ","
    decimal: str = "."
    robot: str = ""
    metadata: dict = field(default_factory=dict)
    source: str = "mapping"

    def __post_init__(self) -> None:
        where = self.source
        object.__setattr__(self, "joint_columns", _names(self.joint_columns, f"{where}: [joints] columns"))
        if not self.joint_columns:
            raise ImportFileError(f"{where}: [joints] columns is empty (name the q1..qn columns)")
        _unit(self.joint_unit, {**ANGLE_TO_RAD, **LENGTH_TO_MM}, f"{where}: [joints] unit")
        object.__setattr__(self, "position_columns", _names(self.position_columns, f"{where}: [position] columns", 3))
        _unit(self.position_unit, LENGTH_TO_MM, f"{where}: [position] unit")
        for attr, key in (("position_std_columns", "[position] std_columns"),
                          ("orientation_columns", "[orientation] columns"),
                          ("orientation_std_columns", "[orientation] std_columns")):
            value = getattr(self, attr)
            if value is not None:
                object.__setattr__(self, attr, _names(value, f"{where}: {key}", 3))
        if self.orientation_std_columns is not None and self.orientation_columns is None:
            raise ImportFileError(f"{where}: [orientation] std_columns given without columns")
        _unit(self.orientation_unit, ANGLE_TO_RAD, f"{where}: [orientation] unit")
        if self.orientation_convention.lower() not in _CONVENTIONS or not (
                self.orientation_convention.islower() or self.orientation_convention.isupper()):
            raise ImportFileError(
                f"{where}: [orientation] convention {self.orientation_convention!r} is not an Euler axis sequence "
                "(e.g. 'xyz' extrinsic = roll/pitch/yaw, 'XYZ' intrinsic, 'ZYX', 'zyz')")
        if len(self.delimiter) != 1 or self.delimiter in "\r\n\"":
            raise ImportFileError(f"{where}: delimiter must be one character (not a quote or newline), "
                                  f"got {self.delimiter!r}")
        if self.decimal not in (".", ","):
            raise ImportFileError(f"{where}: decimal must be '.' or ',', got {self.decimal!r}")
        if self.decimal == self.delimiter:
            raise ImportFileError(f"{where}: decimal {self.decimal!r} is also the delimiter")
        used = self.columns
        repeated = sorted({c for c in used if used.count(c) > 1})
        if repeated:
            raise ImportFileError(f"{where}: column(s) {', '.join(map(repr, repeated))} mapped twice")

    @property
    def columns(self) -> list[str]:
        """Every source column the mapping reads."""
        out = list(self.joint_columns) + list(self.position_columns)
        for group in (self.position_std_columns, self.orientation_columns, self.orientation_std_columns):
            out += list(group or ())
        return out + ([self.temperature_column] if self.temperature_column else [])

    def as_dict(self) -> dict:
        """JSON-ready description (recorded in the sidecar)."""
        return {
            "schema": SCHEMA, "delimiter": self.delimiter, "decimal": self.decimal, "robot": self.robot,
            "joints": {"columns": list(self.joint_columns), "unit": self.joint_unit},
            "position": {"columns": list(self.position_columns), "unit": self.position_unit,
                         "std_columns": None if self.position_std_columns is None else list(self.position_std_columns)},
            "orientation": None if self.orientation_columns is None else {
                "columns": list(self.orientation_columns), "unit": self.orientation_unit,
                "convention": self.orientation_convention,
                "std_columns": None if self.orientation_std_columns is None else list(self.orientation_std_columns)},
            "temperature": None if self.temperature_column is None else {"column": self.temperature_column},
            "std_optional": self.std_optional,
        }

    def replace(self, **changes) -> "ImportMapping":
        """A copy with some fields replaced (command-line overrides); ``None`` values are ignored."""
        return replace(self, **{k: v for k, v in changes.items() if v is not None})


def _names(value, where: str, count: int | None = None) -> tuple:
    if isinstance(value, str):
        value = [v.strip() for v in value.split(",")]
    if not isinstance(value, (list, tuple)) or not all(isinstance(v, str) and v.strip() for v in value):
        raise ImportFileError(f"{where} must be a list of non-empty column names, got {value!r}")
    if count is not None and len(value) != count:
        raise ImportFileError(f"{where} must name {count} columns, got {len(value)}: {list(value)!r}")
    return tuple(v.strip() for v in value)


def _unit(unit, table, where: str) -> None:
    if unit not in table:
        raise ImportFileError(f"{where} must be one of {', '.join(sorted(table))}, got {unit!r}")


def read_mapping(path) -> ImportMapping:
    """Read an import mapping (TOML, schema ``kincal-import/1``).

    Raises
    ------
    ImportFileError
        Unknown or missing keys, wrong types or units; the message names the file and key.
    FileNotFoundError
    """
    path = Path(path)
    where = str(path)
    try:
        data = read_toml(path, "mapping file")
    except InputFileError as exc:
        raise ImportFileError(str(exc)) from None
    except tomllib.TOMLDecodeError as exc:
        raise ImportFileError(f"{where}: not a valid TOML file ({exc})") from None
    if data.get("schema") != SCHEMA:
        raise ImportFileError(f"{where}: schema must be {SCHEMA!r}, got {data.get('schema')!r}")
    unknown = sorted(set(data) - _TOP_KEYS)
    if unknown:
        raise ImportFileError(f"{where}: unknown key(s) {', '.join(unknown)} (known: {', '.join(sorted(_TOP_KEYS))})")
    for section, keys in _SECTION_KEYS.items():
        if section in data:
            if not isinstance(data[section], dict):
                raise ImportFileError(f"{where}: [{section}] must be a table")
            extra = sorted(set(data[section]) - keys)
            if extra:
                raise ImportFileError(f"{where}: [{section}] has unknown key(s) {', '.join(extra)} "
                                      f"(known: {', '.join(sorted(keys))})")
    for section, key in (("joints", "columns"), ("joints", "unit"), ("position", "columns")):
        if key not in data.get(section, {}):
            raise ImportFileError(f"{where}: missing [{section}] {key}")
    joints, position = data["joints"], data["position"]
    orientation = data.get("orientation", {})
    if orientation and "columns" not in orientation:
        raise ImportFileError(f"{where}: missing [orientation] columns")
    metadata = data.get("metadata", {})
    if not isinstance(metadata, dict):
        raise ImportFileError(f"{where}: [metadata] must be a table")
    delimiter = data.get("delimiter", ",")
    delimiter = "\t" if delimiter == "\\t" else delimiter
    for key in ("delimiter", "decimal", "robot"):
        if key in data and not isinstance(data[key], str):
            raise ImportFileError(f"{where}: {key} must be a string, got {data[key]!r}")
    return ImportMapping(
        joint_columns=joints["columns"], joint_unit=joints["unit"],
        position_columns=position["columns"], position_unit=position.get("unit", "mm"),
        position_std_columns=position.get("std_columns"),
        orientation_columns=orientation.get("columns"), orientation_unit=orientation.get("unit", "deg"),
        orientation_convention=orientation.get("convention", "xyz"),
        orientation_std_columns=orientation.get("std_columns"),
        temperature_column=data.get("temperature", {}).get("column"),
        std_optional=bool(position.get("std_optional", False) or orientation.get("std_optional", False)),
        delimiter=delimiter, decimal=data.get("decimal", "."), robot=data.get("robot", ""),
        metadata=dict(metadata), source=where,
    )


def euler_to_rpy(angles, convention: str) -> np.ndarray:
    """Euler angles ``(..., 3)`` [rad] of the axis sequence ``convention`` (scipy's rule: upper case
    intrinsic, lower case extrinsic) as roll/pitch/yaw ``(..., 3)`` [rad] (``R = Rz Ry Rx``; a copy for ``"xyz"``)."""
    angles = np.array(angles, dtype=float)
    if convention == "xyz":
        return angles
    return Rotation.from_euler(convention, angles.reshape(-1, 3)).as_euler("xyz").reshape(angles.shape)


def import_measurements(path, mapping: ImportMapping, *, robot=None) -> Dataset:
    """Read a measurement file with ``mapping`` into a :class:`~kincal.model.dataset.Dataset`.

    Parameters
    ----------
    path : str or os.PathLike
        The file as exported (one header line, then one line per measurement).
    mapping : ImportMapping
    robot : Robot or str, optional
        Overrides ``mapping.robot``; the joint count and type must match it.

    Returns
    -------
    Dataset
        Joints [rad or mm], positions [mm], and when mapped ``position_std`` [mm], ``orientations``
        (roll/pitch/yaw [rad]), ``orientation_std`` [rad], ``temperature`` [°C]; ``metadata``
        records the source file, the mapping and the ignored columns.

    Raises
    ------
    ImportFileError
        Missing or repeated columns, wrong field counts, cells that are not numbers (naming the
        row and column), values impossible for the declared unit, a joint count or type that
        does not match the robot.
    FileNotFoundError
    """
    path = Path(path)
    where = str(path)
    text, source_sha256 = read_table_text(path, "measurement file", ImportFileError, export=True)
    robot_ref = robot if robot is not None else (mapping.robot or None)
    robot = load_robot(robot_ref) if robot_ref is not None else None
    reader = read_rows(text, where, error=ImportFileError, delimiter=mapping.delimiter)
    header = _read_header(reader, text, mapping, where)
    mapping = _drop_absent_std(mapping, header, where)
    rows = data_rows(reader, len(header), where, ImportFileError, trailing_delimiter=True)
    columns = [header.index(c) for c in mapping.columns]
    values = parse_numbers(rows, columns, header, where, ImportFileError, decimal=mapping.decimal)
    arrays = _to_library_units(values, rows, columns, header, mapping, robot, where)
    metadata = dict(mapping.metadata)
    metadata["import"] = {"source_file": path.name, "rows": len(rows), "mapping": mapping.as_dict(),
                          "ignored_columns": [h for h in header if h not in set(mapping.columns)],
                          "orientation_frame": None if mapping.orientation_columns is None else
                          "tool (probe) frame in the tracker frame, roll/pitch/yaw R = Rz Ry Rx",
                          "source_sha256": source_sha256}
    return Dataset(robot=robot.name if robot is not None else "", metadata=metadata, source=where,
                   joint_types=("R" if mapping.joint_unit in ANGLE_TO_RAD else "P",) * len(mapping.joint_columns),
                   **arrays)


def _read_header(reader, text: str, mapping: ImportMapping, where: str) -> list[str]:
    """The header (first non-blank row), refusing a missing delimiter and mapped columns given twice."""
    header = next((h for h in reader if h and any(c.strip() for c in h)), None)
    if header is None:
        raise ImportFileError(f"{where}: empty file (expected a header line)")
    header = [h.strip() for h in header]
    line = text.splitlines()[0]
    if len(header) == 1 and mapping.delimiter not in line:
        raise ImportFileError(f"{where}: the header has no {mapping.delimiter!r} delimiter "
                              f"(line 1: {line[:80]!r}); set the mapping's delimiter")
    for name in mapping.columns:
        if header.count(name) > 1:
            first = header.index(name)
            raise ImportFileError(f"{where}: column {name!r} appears twice (columns {first + 1} and "
                                  f"{header.index(name, first + 1) + 1})")
    return header


def _drop_absent_std(mapping: ImportMapping, header: list[str], where: str) -> ImportMapping:
    """With ``std_optional``, forget standard-deviation groups none of whose columns is in the file; refuse
    any other mapped column missing from the header."""
    if mapping.std_optional:
        absent = {attr: None for attr in ("position_std_columns", "orientation_std_columns")
                  if getattr(mapping, attr) is not None and not set(getattr(mapping, attr)) & set(header)}
        mapping = replace(mapping, **absent)
    missing = [c for c in mapping.columns if c not in header]
    if missing:
        raise ImportFileError(f"{where}: mapped column(s) "
                              f"{', '.join(repr(c) + suggest(c, header) for c in missing)} not in the header "
                              f"({mapping.source})")
    return mapping


def _to_library_units(values, rows, columns, header, mapping: ImportMapping, robot, where: str) -> dict:
    """The mapped blocks as :class:`Dataset` keywords in mm, rad and °C, refusing impossible values."""
    n = len(mapping.joint_columns)
    revolute = mapping.joint_unit in ANGLE_TO_RAD
    if robot is not None and n != robot.n_joints:
        raise ImportFileError(f"{mapping.source}: [joints] maps {n} columns but robot {robot.name!r} has "
                              f"{robot.n_joints} joints")
    if robot is not None and any(t != ("R" if revolute else "P") for t in robot.joint_types):
        raise ImportFileError(f"{mapping.source}: [joints] unit {mapping.joint_unit!r} does not fit robot "
                              f"{robot.name!r} (joint types {''.join(robot.joint_types)})")
    max_angle = MAX_ABS_ANGLE_TURNS * 2 * math.pi
    joint_bound = max_angle if revolute else MAX_ABS_LENGTH_MM
    if robot is not None and revolute:
        joint_bound = max(joint_bound, float(np.abs(robot.joint_limits).max()))
    length, angle = mapping.position_unit, mapping.orientation_unit
    groups = [("joints", mapping.joint_columns, mapping.joint_unit, joint_bound),
              ("positions", mapping.position_columns, length, MAX_ABS_LENGTH_MM),
              ("position_std", mapping.position_std_columns, length, MAX_ABS_LENGTH_MM),
              ("orientations", mapping.orientation_columns, angle, max_angle),
              ("orientation_std", mapping.orientation_std_columns, angle, max_angle)]
    blocks, start = [], 0
    for key, group, unit, bound in groups:
        if group is not None:
            blocks.append((key, range(start, start + len(group)), {**ANGLE_TO_RAD, **LENGTH_TO_MM}[unit], bound,
                           f"in the declared unit {unit!r} (wrong unit in the mapping?)"))
            start += len(group)
    arrays = library_units(values, rows, columns, header, blocks, where, ImportFileError)
    if "orientations" in arrays:
        arrays["orientations"] = euler_to_rpy(arrays["orientations"], mapping.orientation_convention)
    if mapping.temperature_column is not None:
        arrays["temperature"] = values[:, start]
    return arrays
