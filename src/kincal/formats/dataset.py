"""Measurement files: a :class:`~kincal.model.dataset.Dataset` as CSV plus a JSON sidecar.

File format (``kincal-dataset/1``)
----------------------------------
**CSV.**  One header line, then one line per configuration (a *data row*; data rows are
numbered from 1, the header is file line 1, so data row ``r`` is file line ``r + 1``).  Every
column name carries its unit, so units are never guessed:

==========================  ====================================================================
column                      meaning
==========================  ====================================================================
``q1_deg`` … ``qN_deg``     revolute joint values in degrees, or ``q1_rad`` … in radians
``qK_mm`` / ``qK_m``        prismatic joint K in millimetres / metres
``x_mm, y_mm, z_mm``        measured SMR position in mm, or ``x_m, y_m, z_m``
``x_true_mm`` … (optional)  noise-free SMR position (simulations), same unit
``sx_mm, sy_mm, sz_mm``     (optional) per-point standard deviation of the position, or ``_m``
``rx_deg, ry_deg, rz_deg``  (optional) measured tool (probe) orientation in the tracker frame,
                            roll/pitch/yaw ``R = Rz(rz) Ry(ry) Rx(rx)`` (the robot files' ``rpy``),
                            or ``_rad``
``srx_deg … srz_deg``       (optional) per-point standard deviations of the orientation (small
                            rotations about the tracker axes), or ``_rad``
``temperature_degc``        (optional) temperature at the measurement [°C]
==========================  ====================================================================

The optional full-pose columns come in complete groups of three, each group in one unit.  A
file uses *one* angle unit (all revolute joints) and *one* length unit (prismatic joints,
measured and true positions); the joint type of a column follows from its unit.  Column order
is free; :func:`write_dataset` writes joints, positions, true positions, then the optional groups.

Numbers are written with :func:`repr` (the shortest decimal that reads back to the same double),
so a file in ``rad``/``mm`` round-trips **bit-exactly**; in ``deg`` or ``m`` the conversion
factor costs at most a few units in the last place (relative error ≲ 4.5e-16).

**Sidecar.**  ``<stem>.meta.json`` beside the CSV (``identification.csv`` →
``identification.meta.json``), optional on reading, always written::

    {
      "schema": "kincal-dataset/1",
      "csv": "identification.csv",          # the file it describes
      "csv_sha256": "…",                    # hash of the CSV bytes written
      "robot": "Kawasaki RS10N",
      "joint_types": "RRRRRR",
      "units": {"angle": "deg", "length": "mm"},   # informative; the header rules
      "truth": {...} | null,                # e.g. {"deviations": {name: value}}
      "metadata": {...}                     # tracker, noise, seed, ... (JSON)
    }

A sidecar whose hash does not match the CSV (edited since) is still used, with a warning.

Validation on reading
---------------------
:func:`read_dataset` raises :class:`~kincal.model.dataset.DatasetError` naming the file, the
data row and the column for: an empty file, unknown, duplicate or missing columns, mixed units,
a wrong field count, non-numeric values, NaN/inf, values impossible for the declared unit (see
:data:`MAX_ABS_ANGLE_TURNS` and :data:`MAX_ABS_LENGTH_MM`), duplicated rows, a joint count or
joint type that does not match the robot, and fewer distinct configurations than needed to
identify the parameters (3 equations per configuration).  Joint values outside the robot's
limits only warn (:class:`DatasetWarning`), naming the rows, as do degree columns whose values
all look like radians.
"""

from __future__ import annotations

import hashlib
import json
import math
import re
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from kincal.formats.robots import load_robot
from kincal.formats.table import (LazyRows, check_finite, fast_values, header_cells_of, library_units, parse_numbers,
                                  suggest)
from kincal.io.csv import format_csv as format_table
from kincal.io.files import InputFileError, atomic_write, read_input
from kincal.io.json import read_json, to_jsonable
from kincal.model.dataset import Dataset, DatasetError
from kincal.units import ANGLE_TO_RAD, LENGTH_TO_MM, joint_factors

SCHEMA = "kincal-dataset/1"

#: A joint angle beyond this many full turns is impossible for its declared unit (typically
#: degrees in a ``_rad`` column); a robot with wider limits raises the bound to its limits.
MAX_ABS_ANGLE_TURNS = 2.0

#: A length beyond 100 m is impossible for its declared unit (typically millimetres in an
#: ``_m`` column): laser trackers measure over tens of metres at most.
MAX_ABS_LENGTH_MM = 100_000.0

#: Largest measurement file read [bytes] (about 6 million rows of a 6-joint campaign), counted
#: while reading; a bigger file is refused with this limit named.
MAX_FILE_BYTES = 1_000_000_000

#: Most rows listed in one warning or error message.
_MAX_LISTED = 10

_Q_RE = re.compile(r"^q(\d+)_([a-z]+)$")
_P_RE = re.compile(r"^([xyz])(_true)?_([a-z]+)$")
_EXTRA_RE = re.compile(r"^(s[xyz]|s?r[xyz])_([a-z]+)$|^temperature_degc$")

#: Optional column groups: Dataset attribute, column prefixes, kind of unit.
_EXTRA_GROUPS = (
    ("position_std", ("sx", "sy", "sz"), "length"),
    ("orientations", ("rx", "ry", "rz"), "angle"),
    ("orientation_std", ("srx", "sry", "srz"), "angle"),
)
_UNITS = {"length": LENGTH_TO_MM, "angle": ANGLE_TO_RAD}
_EMPTY = "empty file (expected a header line such as q1_deg,...,x_mm,y_mm,z_mm)"


class DatasetWarning(UserWarning):
    """Suspicious but legal dataset content (joint-limit violations, unit hints)."""


# ---------------------------------------------------------------------------
# Writing
# ---------------------------------------------------------------------------


def sidecar_path(path) -> Path:
    """The JSON sidecar of a dataset CSV: ``name.csv`` → ``name.meta.json``."""
    path = Path(path)
    return path.with_name(f"{path.stem}.meta.json")


def column_names(joint_types, *, angle_unit: str = "deg", length_unit: str = "mm",
                 true_positions: bool = False) -> list[str]:
    """CSV header for joints of the given types, e.g. ``q1_deg, …, x_mm, y_mm, z_mm``."""
    for unit, table, name in ((angle_unit, ANGLE_TO_RAD, "angle_unit"), (length_unit, LENGTH_TO_MM, "length_unit")):
        if unit not in table:
            raise ValueError(f"{name} must be one of {', '.join(sorted(table))}, got {unit!r}")
    names = [f"q{k + 1}_{angle_unit if t == 'R' else length_unit}" for k, t in enumerate(joint_types)]
    names += [f"{axis}_{length_unit}" for axis in "xyz"]
    if true_positions:
        names += [f"{axis}_true_{length_unit}" for axis in "xyz"]
    return names


def format_csv(dataset: Dataset, *, angle_unit: str = "deg", length_unit: str = "mm") -> str:
    """The CSV text :func:`write_dataset` writes (header and rows, ``\\n`` line ends)."""
    header = column_names(dataset.joint_types, angle_unit=angle_unit, length_unit=length_unit,
                          true_positions=dataset.true_positions is not None)
    to_mm = LENGTH_TO_MM[length_unit]
    blocks = [(dataset.joints, joint_factors(dataset.joint_types, angle_unit, length_unit)),
              (dataset.positions, to_mm), (dataset.true_positions, to_mm)]
    for attr, prefixes, kind in _EXTRA_GROUPS:
        unit = length_unit if kind == "length" else angle_unit
        if getattr(dataset, attr) is not None:
            header += [f"{p}_{unit}" for p in prefixes]
        blocks.append((getattr(dataset, attr), _UNITS[kind][unit]))
    if dataset.temperature is not None:
        header.append("temperature_degc")
        blocks.append((dataset.temperature[:, None], 1.0))
    # Divide only where the factor is not 1, so rad/mm values are written untouched.
    values = np.hstack([b if np.all(f == 1.0) else b / f for b, f in blocks if b is not None])
    return format_table(header, values.tolist())


def write_dataset(dataset: Dataset, path, *, angle_unit: str = "deg", length_unit: str = "mm") -> Path:
    """Write ``dataset`` as a CSV file and its JSON sidecar, each atomically.

    Parameters
    ----------
    dataset : Dataset
    path : str or os.PathLike
        CSV file to write; its sidecar is :func:`sidecar_path` ``(path)``.
    angle_unit : {"deg", "rad"}
        Unit of the revolute joint columns.  ``"rad"`` round-trips bit-exactly.
    length_unit : {"mm", "m"}
        Unit of prismatic joint and position columns.  ``"mm"`` round-trips bit-exactly.

    Returns
    -------
    pathlib.Path
        The CSV file written.  The sidecar, written after it, records the CSV's SHA-256, so a
        crash between the two is detected on reading (as a warning).
    """
    if not isinstance(dataset, Dataset):
        raise TypeError(f"dataset must be a kincal Dataset, got {type(dataset).__name__}")
    path = Path(path)
    data = format_csv(dataset, angle_unit=angle_unit, length_unit=length_unit).encode("utf-8")
    sidecar = {"schema": SCHEMA, "csv": path.name, "csv_sha256": hashlib.sha256(data).hexdigest(),
               "robot": dataset.robot, "joint_types": "".join(dataset.joint_types),
               "units": {"angle": angle_unit, "length": length_unit}, "truth": dataset.truth,
               "metadata": dataset.metadata}
    try:  # serialised before touching the disk, so a non-JSON value fails cleanly
        meta = json.dumps(to_jsonable(sidecar, nonfinite="keep"), indent=2, allow_nan=False)
    except (TypeError, ValueError) as exc:
        raise DatasetError(f"cannot write {path}: truth/metadata are not JSON-serialisable ({exc})") from None
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write(path, data)
    atomic_write(sidecar_path(path), meta + "\n")
    return path


# ---------------------------------------------------------------------------
# Reading
# ---------------------------------------------------------------------------


@dataclass(frozen=True)
class _Header:
    """What a dataset header says: names in file order, the columns of joints/positions/true positions."""

    names: list
    order: list  # file columns of q1..qn, x, y, z (and x_true, y_true, z_true)
    types: tuple
    angle_unit: str
    length_unit: str
    has_true: bool


def read_dataset(path, robot=None, *, n_parameters: int | None = None) -> Dataset:
    """Read and validate a dataset CSV (and its sidecar, if present).

    Parameters
    ----------
    path : str or os.PathLike
        CSV file in the format of this module's docstring.
    robot : Robot or str, optional
        If given, the joint count and types must match it, joint values are checked against its
        limits (warning) and its name is used when there is no sidecar.
    n_parameters : int, optional
        Number of parameters the dataset must be able to identify; the file needs at least
        ``ceil(n_parameters / 3)`` distinct configurations (3 equations each, as in the memoir's
        "24 parameters, at least 8 measurements").  Defaults to the robot's parameter count (or
        ``4 n`` for the n joints of the file).  Pass 0 to skip the check.

    Returns
    -------
    Dataset
        Joint values in rad/mm, positions in mm, ``source`` the path.

    Raises
    ------
    DatasetError
        Malformed content (see the module notes); the message names the file, the data row and the column.
    FileNotFoundError
        If the file does not exist.

    Warns
    -----
    DatasetWarning
        Joint values outside the robot's limits, degree columns that look like radians, a stale sidecar.
    """
    path = Path(path)
    where = str(path)
    text, csv_sha256 = read_table_text(path, "dataset file")
    robot = load_robot(robot) if robot is not None else None
    header_cells = header_cells_of(text, where, DatasetError)
    if not any(h.strip() for h in header_cells):
        raise DatasetError(f"{where}: {_EMPTY}")
    header = _parse_header(header_cells, where, robot)
    values, rows = _read_values(text, header.names, where)
    extras, temperature = _pose_extras(header.names, where)
    arrays = library_units(values, rows, range(len(header.names)), header.names, _blocks(header, robot) + extras,
                           where, DatasetError)
    if temperature is not None:
        arrays["temperature"] = values[:, temperature]
    needed = _check_rows(values[:, header.order], len(header.types), robot, n_parameters, where)
    _warn_suspicious(values[:, header.order], arrays["joints"], header, robot, needed, where)
    robot_name, truth, metadata = _read_sidecar(path, csv_sha256, header.types, robot)
    return Dataset(robot=robot_name, truth=truth, metadata=metadata, source=where, joint_types=header.types,
                   **arrays)


def read_joints(path, robot) -> np.ndarray:
    """The joint values of a CSV with a dataset's joint columns, shape (M, n) [rad, mm].

    The columns ``q1_<unit>`` … ``qN_<unit>`` follow the rules of :func:`read_dataset` (one angle unit,
    the robot's joint count and types, finite values within two turns or 100 m); every other column is
    ignored, so a measurement file is a joints file too.

    Parameters
    ----------
    path : str or os.PathLike
    robot : Robot or str

    Raises
    ------
    DatasetError
        Naming the file, and the data row (file line) and column at fault.
    """
    path = Path(path)
    where = str(path)
    text, _ = read_table_text(path, "joints file")
    robot = load_robot(robot)
    names = [h.strip() for h in header_cells_of(text, where, DatasetError)]
    joints: dict[int, tuple[int, str]] = {}
    for k, name in enumerate(names):
        if m := _Q_RE.match(name):
            _add_joint_column(joints, names, k, m, where)
    joint_columns, types, angle_unit = _joint_layout(joints, names, where, robot)
    length_unit = _one_unit([(names[k], u) for k, u in joint_columns if u in LENGTH_TO_MM], "length units",
                            "use one length unit for the prismatic joints", where)
    rows = LazyRows(text, len(names), where, DatasetError).all()
    columns = [k for k, _ in joint_columns]
    values = parse_numbers(rows, columns, names, where, DatasetError)
    block = _joint_block(list(range(len(columns))), types, angle_unit or "deg", length_unit or "mm", robot)
    return library_units(values, rows, columns, names, [block], where, DatasetError)["joints"]


def read_table_text(path, what: str, error: type = DatasetError, *, export: bool = False) -> tuple[str, str]:
    """The text of a measurement table read once (at most :data:`MAX_FILE_BYTES`) and the SHA-256 of its bytes;
    refusals raised as ``error``.  A dataset must be UTF-8, not empty, without bare carriage returns; an
    instrument's ``export`` that is not UTF-8 is read as Latin-1 (Windows-1252)."""
    try:
        raw = read_input(path, what, limit=MAX_FILE_BYTES, limit_name="kincal.formats.dataset.MAX_FILE_BYTES")
    except InputFileError as exc:
        raise error(str(exc)) from None
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        if not export:
            raise error(f"{path}: not a UTF-8 text file ({exc})") from None
        text = raw.decode("latin-1")
    if not export and not text.strip():
        raise error(f"{path}: {_EMPTY}")
    if not export and text.count("\r") != text.count("\r\n"):
        raise error(f"{path}: lines end with a bare carriage return (\\r, old Mac line ends); save the file "
                    "with \\n or \\r\\n line ends")
    return text, hashlib.sha256(raw).hexdigest()


def _parse_header(header: list[str], where: str, robot) -> _Header:
    """Map column names to joints and positions; validate names, duplicates, completeness and units."""
    names = [h.strip() for h in header]
    joints, positions, true_positions = _classify_columns(names, where, robot)
    joint_columns, types, angle_unit = _joint_layout(joints, names, where, robot)
    for label, suffix, group, required in (("position", "", positions, True),
                                           ("true position", "_true", true_positions, False)):
        absent = [a for a in "xyz" if a not in group]
        if absent and (group or required):
            raise DatasetError(f"{where}: missing {label} column(s) "
                               + ", ".join(f"{a}{suffix}_<unit>" for a in absent))
    length_unit = _one_unit([(names[k], u) for k, u in joint_columns if u in LENGTH_TO_MM]
                            + [(names[k], u) for k, u in [*positions.values(), *true_positions.values()]],
                            "length units", "use one length unit for the whole file", where)
    order = [k for k, _ in joint_columns] + [positions[a][0] for a in "xyz"]
    order += [true_positions[a][0] for a in "xyz"] if true_positions else []
    return _Header(names, order, types, angle_unit or "deg", length_unit or "mm", bool(true_positions))


def _classify_columns(names: list[str], where: str, robot):
    """``{joint number: (column, unit)}``, ``{axis: (column, unit)}`` of positions and of true positions."""
    joints: dict[int, tuple[int, str]] = {}
    positions: dict[str, tuple[int, str]] = {}
    true_positions: dict[str, tuple[int, str]] = {}
    n_hint = robot.n_joints if robot is not None else 6
    examples = column_names("R" * n_hint, angle_unit="deg") + column_names("R" * n_hint, angle_unit="rad")
    seen: dict[str, int] = {}
    for k, name in enumerate(names):
        if seen.setdefault(name, k) != k:
            raise DatasetError(f"{where}: duplicate column {name!r} (columns {seen[name] + 1} and {k + 1})")
        if not name:
            raise DatasetError(f"{where}: column {k + 1} has an empty name")
        if _EXTRA_RE.match(name):
            continue  # optional full-pose columns: read by _pose_extras
        if m := _Q_RE.match(name):
            _add_joint_column(joints, names, k, m, where)
        elif m := _P_RE.match(name):
            axis, true, unit = m.groups()
            if unit not in LENGTH_TO_MM:
                raise DatasetError(f"{where}: column {name!r} has unknown length unit {unit!r} (use _mm or _m)")
            target = true_positions if true else positions
            if axis in target:
                raise DatasetError(f"{where}: axis {axis} appears twice, as {names[target[axis][0]]!r} and {name!r}")
            target[axis] = (k, unit)
        else:
            raise DatasetError(f"{where}: unknown column {name!r}{suggest(name, examples)}; expected "
                               "q1_<unit>…qN_<unit> (deg/rad/mm/m), x_<unit>, y_<unit>, z_<unit> (mm/m) and "
                               "optionally x_true_<unit>…")
    return joints, positions, true_positions


def _add_joint_column(joints: dict, names: list[str], k: int, match: re.Match, where: str) -> None:
    """Record column k (``q<number>_<unit>``, matched by ``_Q_RE``) in ``joints``; refuse an unknown unit,
    joint 0 and a joint named twice."""
    name, number, unit = names[k], int(match.group(1)), match.group(2)
    if unit not in ANGLE_TO_RAD and unit not in LENGTH_TO_MM:
        raise DatasetError(f"{where}: column {name!r} has unknown unit {unit!r} (joint columns end in _deg "
                           "or _rad for revolute, _mm or _m for prismatic joints)")
    if number < 1:
        raise DatasetError(f"{where}: column {name!r}: joints are numbered from 1")
    if number in joints:
        raise DatasetError(f"{where}: joint {number} appears twice, as {names[joints[number][0]]!r} and {name!r}")
    joints[number] = (k, unit)


def _joint_layout(joints: dict, names: list[str], where: str, robot) -> tuple[list, tuple, str | None]:
    """The joint columns ``[(column, unit)]`` in joint order, the joint types and the angle unit, checked:
    joints 1..n all present, n and the types those of ``robot`` (if given), one angle unit."""
    if not joints:
        raise DatasetError(f"{where}: no joint columns (expected q1_deg… or q1_rad…)")
    n = max(joints)
    missing = [f"q{j}" for j in range(1, n + 1) if j not in joints]
    if missing:
        raise DatasetError(f"{where}: missing joint column(s) {', '.join(missing)} (joints numbered 1..{n})")
    if robot is not None and n != robot.n_joints:
        raise DatasetError(f"{where}: file has {n} joint columns (q1..q{n}) but robot {robot.name!r} has "
                           f"{robot.n_joints} joints")
    joint_columns = [joints[j] for j in range(1, n + 1)]
    angle_unit = _one_unit([(names[k], u) for k, u in joint_columns if u in ANGLE_TO_RAD], "angle units",
                           "use one angle unit for all revolute joints", where)
    types = tuple("R" if u in ANGLE_TO_RAD else "P" for _, u in joint_columns)
    kind = {"R": "revolute (deg/rad)", "P": "prismatic (mm/m)"}
    for j, (t, want) in enumerate(zip(types, robot.joint_types if robot is not None else types), start=1):
        if t != want:
            raise DatasetError(f"{where}: column {names[joints[j][0]]!r} is a {kind[t]} joint but joint {j} of "
                               f"robot {robot.name!r} is {kind[want]}")
    return joint_columns, types, angle_unit


def _one_unit(columns, what: str, advice: str, where: str) -> str | None:
    """The one unit of ``columns`` (``(name, unit)`` pairs), None if there are none; mixed units are refused."""
    first: dict[str, str] = {}
    for name, unit in columns:
        first.setdefault(unit, name)
    if len(first) > 1:
        raise DatasetError(f"{where}: mixed {what} ({' and '.join(map(repr, first.values()))}); {advice}")
    return next(iter(first), None)


def _read_values(text: str, names: list[str], where: str):
    """Every data cell as a float (M, n_columns) in file column order, and the cells as text (:class:`~kincal.formats.table.LazyRows`)."""
    values, rows = fast_values(text, len(names)), LazyRows(text, len(names), where, DatasetError)
    if values is None:
        return parse_numbers(rows.all(), range(len(names)), names, where, DatasetError), rows
    return check_finite(values, rows, range(len(names)), names, where, DatasetError), rows  # loadtxt reads nan/inf


def _blocks(header: _Header, robot) -> list:
    """The :func:`~kincal.formats.table.library_units` blocks of joints, positions and true positions."""
    n, order, to_mm = len(header.types), header.order, LENGTH_TO_MM[header.length_unit]
    blocks = [_joint_block(order[:n], header.types, header.angle_unit, header.length_unit, robot),
              ("positions", order[n:n + 3], to_mm, MAX_ABS_LENGTH_MM, _why_length(MAX_ABS_LENGTH_MM, header.length_unit))]
    if header.has_true:
        blocks.append(("true_positions", order[n + 3:], to_mm, MAX_ABS_LENGTH_MM, blocks[-1][-1]))
    return blocks


def _joint_block(part: list, types: tuple, angle_unit: str, length_unit: str, robot) -> tuple:
    """The :func:`~kincal.formats.table.library_units` block of the joint values in the columns ``part``
    of the values read: to rad and mm, and no larger than two turns or 100 m (or the robot's limits)."""
    to_rad = ANGLE_TO_RAD[angle_unit]
    reach = np.abs(robot.joint_limits).max(axis=1) if robot is not None else np.zeros(len(types))
    bounds = np.where(np.array(types) == "R", np.maximum(MAX_ABS_ANGLE_TURNS * 2 * math.pi, reach),
                      np.maximum(MAX_ABS_LENGTH_MM, reach))
    why = [_why(f"{bound / to_rad:g} {angle_unit} ({bound / (2 * math.pi):g} turns)",
                "degrees written in a _rad column?" if angle_unit == "rad" else "check the values")
           if kind == "R" else _why_length(bound, length_unit) for kind, bound in zip(types, bounds)]
    return "joints", part, joint_factors(types, angle_unit, length_unit), bounds, why


def _why_length(bound: float, unit: str) -> str:
    return _why(f"{bound / LENGTH_TO_MM[unit]:g} {unit}",
                "millimetres written in an _m column?" if unit == "m" else "check the values")


def _why(limit: str, hint: str = "") -> str:
    return f"for the declared unit (|value| > {limit}{'; ' + hint if hint else ''})"


def _check_rows(values: np.ndarray, n: int, robot, n_parameters: int | None, where: str) -> int:
    """Refuse duplicated rows and too few distinct configurations; return the configurations needed."""
    _, inverse, counts = np.unique(_row_keys(values), return_inverse=True, return_counts=True)
    if np.any(counts > 1):
        duplicates = np.flatnonzero(inverse.reshape(-1) == int(np.argmax(counts > 1))) + 1
        raise DatasetError(f"{where}: duplicate rows: data rows {_rows_list(duplicates)} are identical "
                           "(a repeated measurement of one configuration must differ in its measured position)")
    if n_parameters is None:
        n_parameters = robot.n_parameters if robot is not None else 4 * n
    distinct = np.unique(_row_keys(values[:, :n])).shape[0]
    needed = math.ceil(n_parameters / 3)
    if distinct < needed:
        raise DatasetError(f"{where}: {distinct} distinct configuration(s) but identifying {n_parameters} "
                           f"parameters needs at least {needed} (3 equations per configuration)")
    return needed


def _warn_suspicious(values, joints, header: _Header, robot, needed: int, where: str) -> None:
    """Warn of joint values outside the robot's limits and of degree columns that look like radians."""
    if robot is not None:
        outside = ~robot.within_limits(joints)
        if outside.any():
            low, high = robot.joint_limits[:, 0], robot.joint_limits[:, 1]
            columns = sorted({header.names[header.order[c]]
                              for c in np.flatnonzero(((joints < low) | (joints > high)).any(axis=0))})
            warnings.warn(f"{where}: data rows {_rows_list(np.flatnonzero(outside) + 1)} have joint values outside "
                          f"the limits of robot {robot.name!r} (columns {', '.join(columns)})",
                          DatasetWarning, stacklevel=3)
    revolute = np.array(header.types) == "R"
    if header.angle_unit == "deg" and revolute.any() and len(values) >= needed \
            and np.all(np.abs(values[:, :len(revolute)][:, revolute]) <= 2 * math.pi):
        warnings.warn(f"{where}: every revolute joint value is within ±6.3 deg; are the _deg columns really "
                      "radians?", DatasetWarning, stacklevel=3)


def _read_sidecar(path: Path, csv_sha256: str, types: tuple, robot):
    """Robot name, truth and metadata from the sidecar of ``path`` (the robot's name and none without one)."""
    robot_name = robot.name if robot is not None else ""
    meta_path = sidecar_path(path)
    if not (meta_path.exists() or meta_path.is_symlink()):
        return robot_name, None, {}
    try:
        meta = read_json(meta_path, "dataset sidecar")
    except InputFileError as exc:
        raise DatasetError(str(exc)) from None
    if not isinstance(meta, dict) or meta.get("schema") != SCHEMA:
        raise DatasetError(f"{meta_path}: not a {SCHEMA} sidecar "
                           f"(schema {meta.get('schema') if isinstance(meta, dict) else None!r})")
    if meta.get("csv_sha256") not in (None, csv_sha256):
        warnings.warn(f"{meta_path}: describes a different version of {path.name} (the CSV was edited or replaced "
                      "after it was written); its truth and metadata may not match the rows",
                      DatasetWarning, stacklevel=3)
    for key, kind, label in (("robot", str, "a string"), ("joint_types", str, "a string such as \"RRRRRR\""),
                             ("csv_sha256", str, "a string"), ("truth", dict, "an object"),
                             ("metadata", dict, "an object")):
        if meta.get(key) is not None and not isinstance(meta[key], kind):
            raise DatasetError(f"{meta_path}: key {key!r} must be {label}, got {type(meta[key]).__name__} "
                               f"{meta[key]!r:.60}")
    if meta.get("joint_types") is not None and tuple(meta["joint_types"]) != types:
        raise DatasetError(f"{meta_path}: joint_types {meta['joint_types']!r} do not match the CSV columns "
                           f"({''.join(types)})")
    # The sidecar says which arm was measured: kept (a caller decides whether another robot is acceptable).
    if robot is not None and meta.get("robot") not in (None, "", robot.name):
        warnings.warn(f"{meta_path}: dataset was written for robot {meta.get('robot')!r}, read with {robot.name!r}",
                      DatasetWarning, stacklevel=3)
    return str(meta.get("robot") or robot_name), meta.get("truth"), meta.get("metadata") or {}


def _pose_extras(names: list[str], where: str):
    """The :func:`~kincal.formats.table.library_units` blocks of the optional full-pose columns, and the
    temperature column (or None); incomplete groups and unknown or mixed units are refused."""
    found = {("temperature" if name == "temperature_degc" else name.rsplit("_", 1)[0]): (k, name)
             for k, name in enumerate(names) if _EXTRA_RE.match(name)}
    blocks = []
    for attr, prefixes, kind in _EXTRA_GROUPS:
        present = [p for p in prefixes if p in found]
        if not present:
            continue
        missing = [f"{p}_<unit>" for p in prefixes if p not in found]
        if missing:
            raise DatasetError(f"{where}: column(s) {', '.join(found[p][1] for p in present)} need "
                               f"{', '.join(missing)} too (the group {'/'.join(prefixes)} comes complete)")
        table = _UNITS[kind]
        units = [(found[p][1], found[p][1].rsplit("_", 1)[1]) for p in prefixes]
        for name, unit in units:
            if unit not in table:
                raise DatasetError(f"{where}: column {name!r} has unknown {kind} unit {unit!r} "
                                   f"(use {' or '.join('_' + u for u in sorted(table))})")
        unit = _one_unit(units, "units", "use one unit per column group", where)
        bound = MAX_ABS_LENGTH_MM if kind == "length" else MAX_ABS_ANGLE_TURNS * 2 * math.pi
        blocks.append((attr, [found[p][0] for p in prefixes], table[unit], bound, _why(f"{bound / table[unit]:g} {unit}")))
    keys = {block[0] for block in blocks}
    if "orientation_std" in keys and "orientations" not in keys:
        raise DatasetError(f"{where}: orientation standard deviations (srx_…) without orientation columns (rx_…)")
    return blocks, found["temperature"][0] if "temperature" in found else None


def _rows_list(rows) -> str:
    rows = [int(r) for r in rows]
    text = ", ".join(str(r) for r in rows[:_MAX_LISTED])
    return text + (f", … ({len(rows)} rows in all)" if len(rows) > _MAX_LISTED else "")


def _row_keys(values: np.ndarray) -> np.ndarray:
    """One opaque key per row (M,), equal for equal rows: one sort of M items (``np.unique(axis=0)`` is slower)."""
    rows = np.ascontiguousarray(values + 0.0)  # + 0.0 turns -0.0 into 0.0
    return rows.view(np.dtype((np.void, rows.dtype.itemsize * rows.shape[1]))).ravel()
