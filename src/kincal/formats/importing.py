"""Import measurement files as instruments and controllers export them.

A laser tracker or a robot controller writes its own kind of table: another
delimiter, a decimal comma, its own column names, joints in rad or deg,
positions in m or mm, sometimes per-point standard deviations and a measured
orientation.  An :class:`ImportMapping` says how to read such a file, and
:func:`import_measurements` turns it into a :class:`~kincal.formats.dataset.Dataset`
(written by :func:`kincal.formats.dataset.write_dataset` in the project's format:
unit-named CSV and JSON sidecar).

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

**Euler conventions.**  ``convention`` names the axis sequence of the three
orientation angles the way :meth:`scipy.spatial.transform.Rotation.from_euler`
does: upper case for intrinsic rotations (``"XYZ"``: ``R = Rx(a) Ry(b) Rz(c)``),
lower case for extrinsic ones (``"xyz"``: ``R = Rz(c) Ry(b) Rx(a)``, the
robot files' roll/pitch/yaw).  The dataset always stores roll/pitch/yaw
(``R = Rz(rz) Ry(ry) Rx(rx)``); other conventions are converted on import.
The standard deviations of the angles are kept as per-axis standard
deviations of a small rotation (exact for ``"xyz"`` at small angles, an
approximation otherwise; it only sets weights).

Every column not named in the mapping is ignored and listed in the
sidecar's metadata (``ignored_columns``).  Errors (:class:`ImportFileError`,
a :class:`~kincal.formats.dataset.DatasetError`) name the file, the data row (numbered
from 1; data row r is file line r + 1) and the column, or the mapping key.
"""

from __future__ import annotations

import hashlib
import math
import tomllib
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from kincal.formats.dataset import MAX_ABS_ANGLE_TURNS, MAX_ABS_LENGTH_MM, MAX_FILE_BYTES, Dataset, DatasetError
from kincal.io.csv import rows as csv_rows
from kincal.io.files import InputFileError, read_input
from kincal.io.json import read_toml
from kincal.io.numbers import first_non_number
from kincal.formats.robots import load_robot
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
_CONVENTIONS = {"".join(p) for p in ("xyz", "xzy", "yxz", "yzx", "zxy", "zyx", "xyx", "xzx", "yxy",
                                     "yzy", "zxz", "zyz")}


class ImportFileError(DatasetError):
    """A measurement file or a mapping cannot be imported (names file, row, column or key)."""


@dataclass(frozen=True)
class ImportMapping:
    """How to read one kind of measurement file.

    Attributes
    ----------
    joint_columns : tuple of str, length n
        Source columns of q1..qn, in joint order.
    joint_unit : {"rad", "deg", "mm", "m"}
        Unit of every joint column (angle units: revolute joints; length units: prismatic).
    position_columns : tuple of 3 str
        Measured x, y, z.
    position_unit : {"mm", "m"}
    position_std_columns : tuple of 3 str, optional
        Per-point standard deviations of x, y, z (same unit as the positions).
    orientation_columns : tuple of 3 str, optional
        Three Euler angles of the measured tool (probe) frame in the tracker frame.
    orientation_unit : {"deg", "rad"}
    orientation_convention : str
        Axis sequence (see the module docstring), default ``"xyz"`` (roll/pitch/yaw).
    orientation_std_columns : tuple of 3 str, optional
        Standard deviations of the three angles (same unit).
    temperature_column : str, optional
        Temperature [°C].
    std_optional : bool
        Read a file that has none of the standard-deviation columns without
        them (a file with only some of them is still an error).
    delimiter : str
        One character.
    decimal : {".", ","}
    robot : str
        Optional robot name or file the joints are checked against.
    metadata : dict
        Copied into the dataset's metadata.
    source : str
        Where the mapping came from (messages).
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
        used = list(self.joint_columns) + list(self.position_columns)
        for group in (self.position_std_columns, self.orientation_columns, self.orientation_std_columns):
            used += list(group or ())
        used += [self.temperature_column] if self.temperature_column else []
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


def _named_errors(rows):
    """``rows`` with the io layer's CSV errors (a cell too long, ...) as :class:`ImportFileError`."""
    try:
        yield from rows
    except InputFileError as exc:
        raise ImportFileError(str(exc)) from None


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
    """Convert Euler angles of any axis sequence to roll/pitch/yaw (``R = Rz Ry Rx``).

    Parameters
    ----------
    angles : array_like, shape (..., 3)
        Angles [rad] in the order of ``convention``.
    convention : str
        Axis sequence, upper case intrinsic, lower case extrinsic (scipy's rule).

    Returns
    -------
    ndarray, shape (..., 3)
        Roll, pitch, yaw [rad]; unchanged (bit-exact) for ``"xyz"``.
    """
    angles = np.asarray(angles, dtype=float)
    if convention == "xyz":
        return angles.copy()
    from scipy.spatial.transform import Rotation

    flat = angles.reshape(-1, 3)
    rpy = Rotation.from_euler(convention, flat).as_euler("xyz")
    return rpy.reshape(angles.shape)


def _where_row(where: str, r: int) -> str:
    return f"{where}: data row {r} (file line {r + 1})"


def import_measurements(path, mapping: ImportMapping, *, robot=None) -> Dataset:
    """Read a measurement file with ``mapping`` into a :class:`~kincal.formats.dataset.Dataset`.

    Parameters
    ----------
    path : str or os.PathLike
        The file as exported (one header line, then one line per measurement).
    mapping : ImportMapping
    robot : Robot or str, optional
        Overrides ``mapping.robot``; the joint count must match it.

    Returns
    -------
    Dataset
        Joints [rad], positions [mm], and when mapped ``position_std`` [mm],
        ``orientations`` (roll/pitch/yaw [rad]), ``orientation_std`` [rad],
        ``temperature`` [°C]; ``metadata`` records the source file, the mapping
        and the ignored columns.

    Raises
    ------
    ImportFileError
        Missing or repeated columns, wrong field counts, cells that are not
        numbers (naming the row and column), values impossible for the
        declared unit, a joint count that does not match the robot.
    FileNotFoundError
    """
    path = Path(path)
    where = str(path)
    try:
        raw = read_input(path, "measurement file", limit=MAX_FILE_BYTES, limit_name="kincal.formats.dataset.MAX_FILE_BYTES")
    except InputFileError as exc:
        raise ImportFileError(str(exc)) from None
    robot_ref = robot if robot is not None else (mapping.robot or None)
    robot_obj = load_robot(robot_ref) if robot_ref is not None else None
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError:
        text = raw.decode("latin-1")  # instrument exports are often Windows-1252/Latin-1
    source_sha256 = hashlib.sha256(raw).hexdigest()  # of the bytes read, not of a second read
    del raw
    reader = _named_errors(csv_rows(text, where, delimiter=mapping.delimiter))
    header = next((h for h in reader if h and any(c.strip() for c in h)), None)
    if header is None:
        raise ImportFileError(f"{where}: empty file (expected a header line)")
    header = [h.strip() for h in header]
    if len(header) == 1 and mapping.delimiter not in text.splitlines()[0]:
        raise ImportFileError(f"{where}: the header has no {mapping.delimiter!r} delimiter "
                              f"(line 1: {text.splitlines()[0][:80]!r}); set the mapping's delimiter")
    index = {}
    for k, name in enumerate(header):
        if name in index and name in mapping.columns:
            raise ImportFileError(f"{where}: column {name!r} appears twice (columns {index[name] + 1} and {k + 1})")
        index.setdefault(name, k)
    if mapping.std_optional:
        absent = {}
        for attr in ("position_std_columns", "orientation_std_columns"):
            group = getattr(mapping, attr)
            if group is not None and not any(c in index for c in group):
                absent[attr] = None
        if absent:
            mapping = replace(mapping, **absent)
    missing = [c for c in mapping.columns if c not in index]
    if missing:
        import difflib

        hints = []
        for c in missing:
            lower = {h.lower(): h for h in header}
            close = difflib.get_close_matches(c.lower(), list(lower), n=1, cutoff=0.6)
            hints.append(f"{c!r}" + (f" (did you mean {lower[close[0]]!r}?)" if close else ""))
        raise ImportFileError(f"{where}: mapped column(s) {', '.join(hints)} not in the header "
                              f"({mapping.source})")
    rows: list[list[str]] = []
    for fields in reader:
        if not fields or all(not f.strip() for f in fields):
            rows.append(None)  # type: ignore[arg-type]
            continue
        if fields and not fields[-1].strip() and len(fields) == len(header) + 1:
            fields = fields[:-1]  # a trailing delimiter
        rows.append(fields)
    while rows and rows[-1] is None:
        rows.pop()
    if not rows:
        raise ImportFileError(f"{where}: no data rows after the header")
    for r, row in enumerate(rows, start=1):
        if row is None:
            raise ImportFileError(f"{_where_row(where, r)} is blank (blank lines are allowed only at the end)")
        if len(row) != len(header):
            raise ImportFileError(f"{_where_row(where, r)} has {len(row)} fields but the header has "
                                  f"{len(header)} columns")
    columns = mapping.columns
    cols = [index[c] for c in columns]
    values = np.empty((len(rows), len(cols)))
    for j, (name, k) in enumerate(zip(columns, cols)):
        cells = [row[k].strip() for row in rows]
        if mapping.decimal == ",":
            bad = next((r for r, c in enumerate(cells) if "." in c), None)  # 1.5e0 too: a point, not a comma
            if bad is not None:
                raise ImportFileError(f"{_where_row(where, bad + 1)}, column {name!r}: {cells[bad]!r} has a "
                                      "decimal point but the mapping says decimal = ','")
            cells = [c.replace(",", ".") for c in cells]
        r = first_non_number(cells)  # the strict syntax (kincal.io.numbers): no 17_97, no non-ASCII digits
        if r is not None:
            raise ImportFileError(f"{_where_row(where, r + 1)}, column {name!r}: "
                                  f"{rows[r][k].strip() or '<empty>'!r} is not a number")
        values[:, j] = np.array(cells, dtype=float)
    bad = ~np.isfinite(values)
    if bad.any():
        r, j = np.argwhere(bad)[0]
        raise ImportFileError(f"{_where_row(where, r + 1)}, column {columns[j]!r}: "
                              f"{rows[r][cols[j]].strip()!r} is not a finite number")
    n = len(mapping.joint_columns)
    if robot_obj is not None and n != robot_obj.n_joints:
        raise ImportFileError(f"{mapping.source}: [joints] maps {n} columns but robot {robot_obj.name!r} has "
                              f"{robot_obj.n_joints} joints")
    revolute = mapping.joint_unit in ANGLE_TO_RAD
    joint_factor = ANGLE_TO_RAD[mapping.joint_unit] if revolute else LENGTH_TO_MM[mapping.joint_unit]
    if robot_obj is not None and any(t != ("R" if revolute else "P") for t in robot_obj.joint_types):
        raise ImportFileError(f"{mapping.source}: [joints] unit {mapping.joint_unit!r} does not fit robot "
                              f"{robot_obj.name!r} (joint types {''.join(robot_obj.joint_types)})")
    length = LENGTH_TO_MM[mapping.position_unit]
    angle = ANGLE_TO_RAD[mapping.orientation_unit]
    blocks = {"joints": (slice(0, n), joint_factor, MAX_ABS_ANGLE_TURNS * 2 * math.pi if revolute else MAX_ABS_LENGTH_MM)}
    start = n
    blocks["positions"] = (slice(start, start + 3), length, MAX_ABS_LENGTH_MM)
    start += 3
    for key, group, factor, bound in (
            ("position_std", mapping.position_std_columns, length, MAX_ABS_LENGTH_MM),
            ("orientations", mapping.orientation_columns, angle, MAX_ABS_ANGLE_TURNS * 2 * math.pi),
            ("orientation_std", mapping.orientation_std_columns, angle, MAX_ABS_ANGLE_TURNS * 2 * math.pi)):
        if group is not None:
            blocks[key] = (slice(start, start + 3), factor, bound)
            start += 3
    if robot_obj is not None and revolute:
        blocks["joints"] = (blocks["joints"][0], joint_factor,
                            max(blocks["joints"][2], float(np.abs(robot_obj.joint_limits).max())))
    arrays = {}
    for key, (part, factor, bound) in blocks.items():
        block = values[:, part] * factor if factor != 1.0 else values[:, part].copy()
        too_big = np.abs(block) > bound
        nonpositive = (block <= 0) if key.endswith("_std") else np.zeros_like(too_big)
        if too_big.any() or nonpositive.any():
            r, c = np.argwhere(too_big | nonpositive)[0]
            name = columns[part.start + c]
            unit = {"joints": mapping.joint_unit, "positions": mapping.position_unit,
                    "position_std": mapping.position_unit}.get(key, mapping.orientation_unit)
            why = ("a standard deviation must be positive" if nonpositive[r, c]
                   else f"impossible in the declared unit {unit!r} (wrong unit in the mapping?)")
            raise ImportFileError(f"{_where_row(where, r + 1)}, column {name!r}: {rows[r][cols[part.start + c]].strip()!r} "
                                  f"is {why}")
        arrays[key] = block
    if "orientations" in arrays:
        arrays["orientations"] = euler_to_rpy(arrays["orientations"], mapping.orientation_convention)
    temperature = None
    if mapping.temperature_column is not None:
        temperature = values[:, start]
    ignored = [h for h in header if h not in set(columns)]
    metadata = dict(mapping.metadata)
    metadata["import"] = {"source_file": path.name, "rows": len(rows), "mapping": mapping.as_dict(),
                          "ignored_columns": ignored,
                          "orientation_frame": None if mapping.orientation_columns is None else
                          "tool (probe) frame in the tracker frame, roll/pitch/yaw R = Rz Ry Rx",
                          "source_sha256": source_sha256}
    return Dataset(
        joints=arrays["joints"], positions=arrays["positions"],
        robot=robot_obj.name if robot_obj is not None else "",
        metadata=metadata, source=where,
        joint_types=("R" if revolute else "P",) * n,
        position_std=arrays.get("position_std"), orientations=arrays.get("orientations"),
        orientation_std=arrays.get("orientation_std"), temperature=temperature,
    )
