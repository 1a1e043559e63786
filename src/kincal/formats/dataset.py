"""The measurement dataset shared by simulations, filters, tests and users.

A :class:`Dataset` is a laser-tracker campaign: M joint configurations and the
SMR position measured at each, in the tracker (world) frame.  Simulated
campaigns also carry the noise-free positions and the true deviations.

Units inside a :class:`Dataset`: joint values in rad (revolute) or mm
(prismatic), positions in mm.

File format (``kincal-dataset/1``)
----------------------------------
A dataset is stored as a CSV file plus an optional JSON *sidecar*.

**CSV.**  One header line, then one line per configuration (a *data row*;
data rows are numbered from 1, the header is file line 1, so data row ``r`` is
file line ``r + 1``).  Every column name carries its unit, so units are never
guessed:

==========================  ==================================================
column                      meaning
==========================  ==================================================
``q1_deg`` … ``qN_deg``     revolute joint values in degrees, or
``q1_rad`` … ``qN_rad``     … in radians
``qK_mm`` / ``qK_m``        prismatic joint K in millimetres / metres
``x_mm, y_mm, z_mm``        measured SMR position in mm, or ``x_m, y_m, z_m``
``x_true_mm`` … (optional)  noise-free SMR position (simulations), same unit
``sx_mm, sy_mm, sz_mm``     (optional) per-point standard deviation of the
                            measured position, mm or ``_m``
``rx_deg, ry_deg, rz_deg``  (optional) measured orientation of the tool
                            (probe) frame in the tracker frame, roll/pitch/yaw
                            ``R = Rz(rz) Ry(ry) Rx(rx)`` (the robot files'
                            ``rpy``), deg or ``_rad``
``srx_deg … srz_deg``       (optional) per-point standard deviations of the
                            orientation (small rotations about the tracker
                            axes), deg or ``_rad``
``temperature_degc``        (optional) temperature at the measurement [°C]
==========================  ==================================================

The optional *full-pose* columns come in complete groups of three (each
group in one unit); :func:`write_dataset` writes them after the positions in
the file's angle and length units.

A file uses *one* angle unit (all revolute joints) and *one* length unit
(prismatic joints, measured and true positions); mixing is an error.  The
joint type of a column follows from its unit (angle unit: revolute; length
unit: prismatic).  Column order is free; :func:`write_dataset` writes joints,
then positions, then true positions.

Numbers are written with :func:`repr` of the float — the shortest decimal
that reads back to the same double — so a file in ``rad``/``mm`` round-trips
**bit-exactly**.  In ``deg`` or ``m`` each value is multiplied by a
conversion factor on writing and on reading, which costs at most a few units
in the last place (relative error ≲ 4.5e-16); that is the only loss.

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

If the CSV has been edited since (hash mismatch) the sidecar is still used but
a warning says so.  Floats in the sidecar use JSON's shortest round-trip form,
so truth and metadata round-trip exactly.

Validation on reading
---------------------
:func:`read_dataset` raises :class:`DatasetError` naming the file, the data
row and the column for: an empty file, unknown, duplicate or missing columns,
mixed units, a wrong field count, non-numeric values, NaN/inf, values
impossible for the declared unit (see :data:`MAX_ABS_ANGLE_TURNS` and
:data:`MAX_ABS_LENGTH_MM`), duplicated rows, a joint count or joint type that
does not match the robot, and fewer distinct configurations than needed to
identify the parameters (3 equations per configuration).  Joint values
outside the robot's limits only warn (:class:`DatasetWarning`), naming the
rows, as do degree columns whose values all look like radians.
"""

from __future__ import annotations

import dataclasses
import difflib
import hashlib
import json
import math
import re
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from kincal.errors import InputError
from kincal.io.csv import format_csv as format_table
from kincal.io.csv import rows as csv_rows
from kincal.io.files import InputFileError, atomic_write, read_input
from kincal.io.json import read_json, to_jsonable
from kincal.io.numbers import first_non_number
from kincal.formats.robots import load_robot
from kincal.units import ANGLE_TO_RAD, LENGTH_TO_MM, joint_factors

SCHEMA = "kincal-dataset/1"

#: A joint angle beyond this many full turns is rejected as impossible for
#: its declared unit (typically degrees written in a ``_rad`` column).  The
#: widest industrial joint ranges are about ±2 turns (RS10N joint 6: ±1
#: turn); a robot with wider limits raises the bound to its limits.
MAX_ABS_ANGLE_TURNS = 2.0

#: A length beyond 100 m is rejected as impossible for its declared unit
#: (typically millimetres written in an ``_m`` column): laser trackers measure
#: over tens of metres at most, and arm joints travel far less.
MAX_ABS_LENGTH_MM = 100_000.0

#: Largest measurement file read [bytes] (about 6 million rows of a 6-joint
#: campaign): a bigger file is refused with this limit named, before it is
#: read, so memory stays bounded.  Files are parsed by numpy's C reader into
#: one float array (about 100 bytes per row in all; a 10^6-row file takes
#: about 0.2 GB and a few seconds).
MAX_FILE_BYTES = 1_000_000_000

#: Most rows listed in one warning or error message.
_MAX_LISTED = 10

_Q_RE = re.compile(r"^q(\d+)_([a-z]+)$")
_P_RE = re.compile(r"^([xyz])(_true)?_([a-z]+)$")


class DatasetError(InputError):
    """A dataset is inconsistent or a measurement file is malformed."""


class DatasetWarning(UserWarning):
    """Suspicious but legal dataset content (joint-limit violations, unit hints)."""


@dataclass(frozen=True, eq=False)
class Dataset:
    """Joint configurations and measured SMR positions.

    Parameters
    ----------
    joints : array_like, shape (M, n)
        Joint values [rad for revolute, mm for prismatic joints].
    positions : array_like, shape (M, 3)
        Measured SMR positions in the tracker (world) frame [mm].
    robot : str
        Name of the robot the campaign was measured on (or simulated for).
    true_positions : array_like, shape (M, 3), optional
        Noise-free SMR positions of the true arm [mm] (simulations only).
    truth : dict, optional
        True values for simulations, e.g. ``{"deviations": {name: value}}``.
    metadata : dict, optional
        Units, tracker, noise model, seed, ... (JSON-serialisable).
    source : str, optional
        Where the data came from (file path), used in error messages.
    joint_types : str or sequence of {"R", "P"}, optional
        Type of each joint (decides the unit of its file column); all
        revolute when omitted.
    position_std : array_like, shape (M, 3), optional
        Per-point standard deviations of the measured positions [mm].
    orientations : array_like, shape (M, 3), optional
        Measured tool (probe) orientation in the tracker frame, roll, pitch,
        yaw with ``R = Rz(yaw) Ry(pitch) Rx(roll)`` [rad] (full-pose data).
    orientation_std : array_like, shape (M, 3), optional
        Per-point standard deviations of the orientation, small rotations
        about the tracker axes [rad]; only with ``orientations``.
    temperature : array_like, shape (M,), optional
        Temperature at each measurement [°C].
    """

    joints: np.ndarray
    positions: np.ndarray
    robot: str = ""
    true_positions: np.ndarray | None = None
    truth: dict | None = None
    metadata: dict = field(default_factory=dict)
    source: str = ""
    joint_types: tuple[str, ...] | None = None
    position_std: np.ndarray | None = None
    orientations: np.ndarray | None = None
    orientation_std: np.ndarray | None = None
    temperature: np.ndarray | None = None

    def __post_init__(self) -> None:
        where = f"dataset {self.source!r}: " if self.source else "dataset: "
        joints = np.array(self.joints, dtype=float)
        positions = np.array(self.positions, dtype=float)
        if joints.ndim != 2:
            raise DatasetError(f"{where}joints must have shape (M, n), got {joints.shape}")
        if positions.shape != (joints.shape[0], 3):
            raise DatasetError(
                f"{where}positions must have shape ({joints.shape[0]}, 3) to match the joints, "
                f"got {positions.shape}"
            )
        object.__setattr__(self, "joints", joints)
        object.__setattr__(self, "positions", positions)
        if self.true_positions is not None:
            true_positions = np.array(self.true_positions, dtype=float)
            if true_positions.shape != positions.shape:
                raise DatasetError(
                    f"{where}true_positions must have shape {positions.shape}, got {true_positions.shape}"
                )
            object.__setattr__(self, "true_positions", true_positions)
        object.__setattr__(self, "metadata", dict(self.metadata))
        types = ("R",) * joints.shape[1] if self.joint_types is None else tuple(self.joint_types)
        if len(types) != joints.shape[1] or any(t not in ("R", "P") for t in types):
            raise DatasetError(
                f"{where}joint_types must be {joints.shape[1]} entries of 'R' or 'P', got {self.joint_types!r}"
            )
        object.__setattr__(self, "joint_types", types)
        _check_pose_extras(self, where)

    def __len__(self) -> int:
        return self.joints.shape[0]

    @property
    def n_poses(self) -> int:
        """Number of measured configurations M."""
        return self.joints.shape[0]

    @property
    def n_joints(self) -> int:
        """Number of joints n."""
        return self.joints.shape[1]

    def subset(self, indices) -> "Dataset":
        """Return the dataset restricted to ``indices`` (array of ints or a boolean mask)."""
        indices = np.asarray(indices)
        true_positions = None if self.true_positions is None else self.true_positions[indices]
        return dataclasses.replace(
            self,
            joints=self.joints[indices],
            positions=self.positions[indices],
            true_positions=true_positions,
            **_subset_pose_extras(self, indices),
        )

    def replace(self, **changes) -> "Dataset":
        """Return a copy with some fields replaced."""
        return dataclasses.replace(self, **changes)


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
    _check_unit(angle_unit, ANGLE_TO_RAD, "angle_unit")
    _check_unit(length_unit, LENGTH_TO_MM, "length_unit")
    names = [f"q{k + 1}_{angle_unit if t == 'R' else length_unit}" for k, t in enumerate(joint_types)]
    names += [f"{axis}_{length_unit}" for axis in "xyz"]
    if true_positions:
        names += [f"{axis}_true_{length_unit}" for axis in "xyz"]
    return names


def _check_unit(unit, table, name):
    if unit not in table:
        raise ValueError(f"{name} must be one of {', '.join(sorted(table))}, got {unit!r}")


def format_csv(dataset: Dataset, *, angle_unit: str = "deg", length_unit: str = "mm") -> str:
    """The CSV text :func:`write_dataset` writes (header and rows, ``\\n`` line ends)."""
    header = column_names(dataset.joint_types, angle_unit=angle_unit, length_unit=length_unit,
                          true_positions=dataset.true_positions is not None)
    to_mm = LENGTH_TO_MM[length_unit]
    joint_factor = joint_factors(dataset.joint_types, angle_unit, length_unit)
    blocks = [dataset.joints, dataset.positions]
    factors = [joint_factor, np.full(3, to_mm)]
    if dataset.true_positions is not None:
        blocks.append(dataset.true_positions)
        factors.append(np.full(3, to_mm))
    # Divide only where the factor is not 1, so rad/mm values are written untouched.
    values = np.hstack([b if np.all(f == 1.0) else b / f for b, f in zip(blocks, factors)])
    header, values = _append_pose_extras(dataset, header, values, angle_unit, length_unit)
    return format_table(header, values.tolist())


def write_dataset(dataset: Dataset, path, *, angle_unit: str = "deg", length_unit: str = "mm") -> Path:
    """Write ``dataset`` as a CSV file and its JSON sidecar, atomically.

    Parameters
    ----------
    dataset : Dataset
    path : str or os.PathLike
        CSV file to write; its sidecar is :func:`sidecar_path` ``(path)``.
    angle_unit : {"deg", "rad"}
        Unit of the revolute joint columns.  ``"rad"`` round-trips bit-exactly.
    length_unit : {"mm", "m"}
        Unit of prismatic joint and position columns.  ``"mm"`` round-trips
        bit-exactly.

    Returns
    -------
    pathlib.Path
        The CSV file written.

    Notes
    -----
    Each file is written to a temporary file in the target directory and
    renamed over the target, so a reader never sees a half-written file.  The
    sidecar is written after the CSV and records the CSV's SHA-256, so a crash
    between the two renames is detected on reading (as a warning).
    """
    if not isinstance(dataset, Dataset):
        raise TypeError(f"dataset must be a kincal Dataset, got {type(dataset).__name__}")
    path = Path(path)
    text = format_csv(dataset, angle_unit=angle_unit, length_unit=length_unit)
    data = text.encode("utf-8")
    sidecar = {
        "schema": SCHEMA,
        "csv": path.name,
        "csv_sha256": hashlib.sha256(data).hexdigest(),
        "robot": dataset.robot,
        "joint_types": "".join(dataset.joint_types),
        "units": {"angle": angle_unit, "length": length_unit},
        "truth": dataset.truth,
        "metadata": dataset.metadata,
    }
    # Serialise before touching the disk so a non-JSON value fails cleanly.
    try:
        meta = json.dumps(to_jsonable(sidecar, nonfinite="keep"), indent=2, sort_keys=False, allow_nan=False)
    except (TypeError, ValueError) as exc:
        raise DatasetError(f"cannot write {path}: truth/metadata are not JSON-serialisable ({exc})") from None
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write(path, data)
    atomic_write(sidecar_path(path), meta + "\n")
    return path


# ---------------------------------------------------------------------------
# Reading
# ---------------------------------------------------------------------------


def _row_ref(row: int) -> str:
    return f"data row {row} (file line {row + 1})"


def _rows_list(rows) -> str:
    rows = [int(r) for r in rows]
    text = ", ".join(str(r) for r in rows[:_MAX_LISTED])
    if len(rows) > _MAX_LISTED:
        text += f", … ({len(rows)} rows in all)"
    return text


def _suggest(name: str, known: list[str]) -> str:
    match = difflib.get_close_matches(name.lower(), known, n=1, cutoff=0.6)
    return f" (did you mean {match[0]!r}?)" if match else ""


def _parse_header(header: list[str], where: str, robot):
    """Map column names to (kind, index, unit); validate names, duplicates and units."""
    names = [h.strip() for h in header]
    seen: dict[str, int] = {}
    for k, name in enumerate(names):
        if name in seen:
            raise DatasetError(f"{where}: duplicate column {name!r} (columns {seen[name] + 1} and {k + 1})")
        seen[name] = k
    joints: dict[int, tuple[int, str]] = {}
    positions: dict[str, tuple[int, str]] = {}
    true_positions: dict[str, tuple[int, str]] = {}
    units_known = sorted(ANGLE_TO_RAD) + sorted(LENGTH_TO_MM)
    n_hint = robot.n_joints if robot is not None else 6
    examples = column_names("R" * n_hint, angle_unit="deg") + column_names("R" * n_hint, angle_unit="rad")
    for k, name in enumerate(names):
        if not name:
            raise DatasetError(f"{where}: column {k + 1} has an empty name")
        if _EXTRA_RE.match(name):
            continue  # optional full-pose columns: read by _read_pose_extras
        m = _Q_RE.match(name)
        if m:
            number, unit = int(m.group(1)), m.group(2)
            if unit not in units_known:
                raise DatasetError(
                    f"{where}: column {name!r} has unknown unit {unit!r} "
                    f"(joint columns end in _deg or _rad for revolute, _mm or _m for prismatic joints)"
                )
            if number < 1:
                raise DatasetError(f"{where}: column {name!r}: joints are numbered from 1")
            if number in joints:
                other = names[joints[number][0]]
                raise DatasetError(f"{where}: joint {number} appears twice, as {other!r} and {name!r}")
            joints[number] = (k, unit)
            continue
        m = _P_RE.match(name)
        if m:
            axis, true, unit = m.group(1), m.group(2), m.group(3)
            if unit not in LENGTH_TO_MM:
                raise DatasetError(
                    f"{where}: column {name!r} has unknown length unit {unit!r} (use _mm or _m)"
                )
            target = true_positions if true else positions
            if axis in target:
                other = names[target[axis][0]]
                raise DatasetError(f"{where}: axis {axis} appears twice, as {other!r} and {name!r}")
            target[axis] = (k, unit)
            continue
        raise DatasetError(
            f"{where}: unknown column {name!r}{_suggest(name, examples)}; expected q1_<unit>…qN_<unit> "
            "(deg/rad/mm/m), x_<unit>, y_<unit>, z_<unit> (mm/m) and optionally x_true_<unit>…"
        )
    # Completeness.
    if not joints:
        raise DatasetError(f"{where}: no joint columns (expected q1_deg… or q1_rad…)")
    n = max(joints)
    missing = [f"q{j}" for j in range(1, n + 1) if j not in joints]
    if missing:
        raise DatasetError(f"{where}: missing joint column(s) {', '.join(missing)} (joints numbered 1..{n})")
    if robot is not None and n != robot.n_joints:
        raise DatasetError(
            f"{where}: file has {n} joint columns (q1..q{n}) but robot {robot.name!r} has "
            f"{robot.n_joints} joints"
        )
    for label, group, required in (("position", positions, True), ("true position", true_positions, False)):
        if not group and not required:
            continue
        absent = [a for a in "xyz" if a not in group]
        if absent:
            suffix = "_true" if label == "true position" else ""
            raise DatasetError(
                f"{where}: missing {label} column(s) " + ", ".join(f"{a}{suffix}_<unit>" for a in absent)
            )
    # Units: one angle unit, one length unit.
    angle_units: dict[str, str] = {}
    for j in sorted(joints):
        k, u = joints[j]
        if u in ANGLE_TO_RAD:
            angle_units.setdefault(u, names[k])
    length_cols = [(names[k], u) for k, u in joints.values() if u in LENGTH_TO_MM]
    length_cols += [(names[k], u) for k, u in positions.values()]
    length_cols += [(names[k], u) for k, u in true_positions.values()]
    if len(angle_units) > 1:
        cols = " and ".join(f"{c!r}" for c in angle_units.values())
        raise DatasetError(f"{where}: mixed angle units ({cols}); use one angle unit for all revolute joints")
    length_units = {}
    for col, unit in length_cols:
        length_units.setdefault(unit, col)
    if len(length_units) > 1:
        cols = " and ".join(f"{c!r}" for c in length_units.values())
        raise DatasetError(f"{where}: mixed length units ({cols}); use one length unit for the whole file")
    types = tuple("R" if joints[j][1] in ANGLE_TO_RAD else "P" for j in range(1, n + 1))
    if robot is not None:
        for j, (t, want) in enumerate(zip(types, robot.joint_types), start=1):
            if t != want:
                kind = {"R": "revolute (deg/rad)", "P": "prismatic (mm/m)"}
                raise DatasetError(
                    f"{where}: column {names[joints[j][0]]!r} is a {kind[t]} joint but joint {j} of "
                    f"robot {robot.name!r} is {kind[want]}"
                )
    order = [joints[j][0] for j in range(1, n + 1)]
    order += [positions[a][0] for a in "xyz"]
    if true_positions:
        order += [true_positions[a][0] for a in "xyz"]
    angle_unit = next(iter(angle_units), "deg")
    length_unit = next(iter(length_units), "mm")
    return names, order, types, angle_unit, length_unit, bool(true_positions)


def _to_float_array(rows: list[list[str]], names: list[str], where: str) -> np.ndarray:
    """Convert string cells to floats (the strict syntax of :mod:`kincal.io.numbers`), naming the first bad cell."""
    for r, row in enumerate(rows, start=1):
        c = first_non_number(row)
        if c is not None:
            shown = row[c] if row[c] else "<empty>"
            raise DatasetError(f"{where}: {_row_ref(r)}, column {names[c]!r}: {shown!r} is not a number "
                               "(digits 0-9, a decimal point, an optional exponent)")
    return np.array(rows, dtype=float)


def _read_file_bytes(path: Path, what: str) -> bytes:
    """The bytes of a regular file, read once (:func:`kincal.io.files.read_input`, limit :data:`MAX_FILE_BYTES`)."""
    try:
        return read_input(path, what, limit=MAX_FILE_BYTES, limit_name="kincal.formats.dataset.MAX_FILE_BYTES")
    except InputFileError as exc:
        raise DatasetError(str(exc)) from None


class _LazyRows:
    """String cells of data rows, split from the text only when an error message needs one."""

    def __init__(self, text: str, where: str):
        self._text = text
        self._where = where
        self._lines = None

    def __getitem__(self, r: int) -> list[str]:
        if self._lines is None:
            self._lines = [line for line in self._text.splitlines() if line.strip()][1:]
        return [f.strip() for f in next(csv_rows([self._lines[r]], self._where, first_line=_header_line(self._text) + r + 1,
                                                 skipinitialspace=True))]


def _fast_values(text: str, width: int) -> np.ndarray | None:
    """All data rows as floats (M, width) by numpy's C reader, or None to take the checking path.

    Only a file without blank lines inside or quotes, whose rows all have ``width``
    numeric fields, is accepted here (:func:`numpy.loadtxt` reads every value to
    the same double as ``float``, streaming the file in chunks); anything else
    goes to the row-by-row reader, which names the culprit.
    """
    if '"' in text or "\r" in text and text.count("\r") != text.count("\r\n"):
        return None
    end = len(text.rstrip())
    if _blank_line_before(text, end):
        return None
    skip = _header_line(text)
    n_rows = text.count("\n", 0, end) + 1 - skip
    if n_rows <= 0:
        return None
    try:
        # The text already read, never the file again (it may have changed since).
        values = np.loadtxt(_lines(text), delimiter=",", skiprows=skip, ndmin=2, dtype=float, comments=None)
    except (ValueError, UnicodeDecodeError):
        return None
    if values.shape != (n_rows, width):
        return None
    return values


def _lines(text: str, chunk: int = 1 << 20):
    """The lines of ``text`` (``\n`` or ``\r\n`` ends), split a chunk at a time so memory stays bounded."""
    start, n = 0, len(text)
    while start < n:
        end = text.find("\n", min(start + chunk, n))
        end = n if end < 0 else end + 1
        yield from text[start:end].replace("\r\n", "\n").split("\n")[: -1 if text[end - 1] == "\n" else None]
        start = end


_BLANK_LINE = re.compile(r"\n[ \t\r]*\n")


def _blank_line_before(text: str, end: int) -> bool:
    """Whether a blank (or whitespace-only) line occurs before position ``end`` after the header."""
    return _BLANK_LINE.search(text, _header_end(text), end) is not None


def _header_end(text: str) -> int:
    """Index just after the header line (blank lines before it allowed)."""
    position = 0
    while True:
        newline = text.find("\n", position)
        if newline < 0:
            return len(text)
        if text[position:newline].strip():
            return newline
        position = newline + 1


def _row_keys(values: np.ndarray) -> np.ndarray:
    """One opaque key per row (M,) so that equal rows have equal keys."""
    rows = np.ascontiguousarray(values + 0.0)  # + 0.0 turns -0.0 into 0.0
    return rows.view(np.dtype((np.void, rows.dtype.itemsize * rows.shape[1]))).ravel()


def _header_line(text: str) -> int:
    """Number of lines up to and including the header (blank lines before it allowed)."""
    return text.count("\n", 0, _header_end(text)) + 1


def _slow_rows(reader, width: int, where: str) -> list[list[str]]:
    """Data rows as string cells, checking blank lines and field counts (names the row)."""
    rows: list[list[str]] = []
    for fields in reader:
        if not fields or (len(fields) == 1 and not fields[0].strip()):
            rows.append(None)  # type: ignore[arg-type]  # blank line: allowed only at the end
            continue
        rows.append([f.strip() for f in fields])
    while rows and rows[-1] is None:
        rows.pop()
    for r, row in enumerate(rows, start=1):
        if row is None:
            raise DatasetError(f"{where}: {_row_ref(r)} is blank (blank lines are allowed only at the end)")
        if len(row) != width:
            raise DatasetError(
                f"{where}: {_row_ref(r)} has {len(row)} fields but the header has {width} columns"
            )
    if not rows:
        raise DatasetError(f"{where}: no data rows after the header")
    return rows


def read_dataset(path, robot=None, *, n_parameters: int | None = None) -> Dataset:
    """Read and validate a dataset CSV (and its sidecar, if present).

    Parameters
    ----------
    path : str or os.PathLike
        CSV file in the format of this module's docstring.
    robot : Robot or str, optional
        If given, the joint count and types must match it, joint values are
        checked against its limits (warning) and its name is used when there
        is no sidecar.
    n_parameters : int, optional
        Number of parameters the dataset must be able to identify; the file
        needs at least ``ceil(n_parameters / 3)`` distinct configurations
        (3 equations each, as in the memoir's "24 parameters, at least 8
        measurements").  Defaults to the robot's ``4 n`` DH parameters (or
        ``4 n`` for the n joints of the file).  Pass 0 to skip the check
        (e.g. for a small validation set).

    Returns
    -------
    Dataset
        Joint values in rad/mm, positions in mm, ``source`` the path.

    Raises
    ------
    DatasetError
        On any malformed content; the message names the file, the data row
        (numbered from 1; data row r is file line r + 1) and the column.
    FileNotFoundError
        If the file does not exist.

    Warns
    -----
    DatasetWarning
        Joint values outside the robot's limits (rows listed), degree columns
        whose values are all within ±2π, a sidecar that does not match the
        CSV.
    """
    path = Path(path)
    where = str(path)
    robot = load_robot(robot) if robot is not None else None
    raw = _read_file_bytes(path, "dataset file")
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise DatasetError(f"{where}: not a UTF-8 text file ({exc})") from None
    csv_sha256 = hashlib.sha256(raw).hexdigest()
    del raw
    if not text.strip():
        raise DatasetError(f"{where}: empty file (expected a header line such as q1_deg,...,x_mm,y_mm,z_mm)")
    if text.count("\r") != text.count("\r\n"):
        raise DatasetError(f"{where}: lines end with a bare carriage return (\\r, old Mac line ends); save the file "
                           "with \\n or \\r\\n line ends")
    # The header alone is read by csv here: a StringIO of the whole text would hold
    # it a second time at 4 bytes per character.
    header = next(csv_rows([text[:_header_end(text)].strip("\r\n")], where, skipinitialspace=True), [])
    header = header if any(h.strip() for h in header) else []
    if not header:
        raise DatasetError(f"{where}: empty file (expected a header line such as q1_deg,...,x_mm,y_mm,z_mm)")
    names, order, types, angle_unit, length_unit, has_true = _parse_header(header, where, robot)
    width = len(names)
    values = _fast_values(text, width)
    if values is not None:
        rows = _LazyRows(text, where)
    else:
        reader = csv_rows(text[_header_end(text):], where, first_line=_header_line(text), skipinitialspace=True)
        next(reader, None)  # the rest of the header line (its line end)
        rows = _slow_rows(reader, width, where)
        values = _to_float_array(rows, names, where)
    bad = ~np.isfinite(values)
    if bad.any():
        r, c = np.argwhere(bad)[0]
        raise DatasetError(
            f"{where}: {_row_ref(r + 1)}, column {names[c]!r}: {rows[r][c]!r} is not a finite number"
        )
    extras = _read_pose_extras(names, values, rows, where)
    values = values[:, order]
    ordered = [names[k] for k in order]
    n = len(types)
    # Impossible values for the declared unit.
    to_rad, to_mm = ANGLE_TO_RAD[angle_unit], LENGTH_TO_MM[length_unit]
    factors = np.concatenate([joint_factors(types, angle_unit, length_unit), np.full(values.shape[1] - n, to_mm)])
    max_angle = np.full(n, MAX_ABS_ANGLE_TURNS * 2 * math.pi)
    max_length = np.full(n, MAX_ABS_LENGTH_MM)
    if robot is not None:
        reach = np.abs(robot.joint_limits).max(axis=1)
        max_angle = np.maximum(max_angle, reach)
        max_length = np.maximum(max_length, reach)
    bounds = np.concatenate([
        np.where(np.array(types) == "R", max_angle, max_length),
        np.full(values.shape[1] - n, MAX_ABS_LENGTH_MM),
    ])
    library = values if np.all(factors == 1.0) else values * factors
    too_big = np.abs(library) > bounds
    if too_big.any():
        r, c = np.argwhere(too_big)[0]
        unit = ordered[c].rsplit("_", 1)[1]
        if c < n and types[c] == "R":
            limit = f"{bounds[c] / to_rad:g} {unit} ({bounds[c] / (2 * math.pi):g} turns)"
            hint = "degrees written in a _rad column?" if unit == "rad" else "check the values"
        else:
            limit = f"{bounds[c] / to_mm:g} {unit}"
            hint = "millimetres written in an _m column?" if unit == "m" else "check the values"
        raise DatasetError(
            f"{where}: {_row_ref(r + 1)}, column {ordered[c]!r}: {rows[r][order[c]]} is impossible "
            f"for the declared unit (|value| > {limit}; {hint})"
        )
    joints = library[:, :n]
    positions = library[:, n : n + 3]
    true_positions = library[:, n + 3 : n + 6] if has_true else None
    # Duplicate rows: the same configuration with the same measurement twice.
    # Rows compared as raw bytes (one sort of M items; ``np.unique(axis=0)`` is many times slower).
    # -0.0 and 0.0 differ as bytes: normalise them first.
    _, inverse, counts = np.unique(_row_keys(values), return_inverse=True, return_counts=True)
    if np.any(counts > 1):
        group = int(np.argmax(counts > 1))
        dup_rows = np.flatnonzero(inverse.reshape(-1) == group) + 1
        raise DatasetError(
            f"{where}: duplicate rows: data rows {_rows_list(dup_rows)} are identical "
            "(a repeated measurement of one configuration must differ in its measured position)"
        )
    # Enough distinct configurations to identify the parameters.
    if n_parameters is None:
        n_parameters = robot.n_parameters if robot is not None else 4 * n
    distinct = np.unique(_row_keys(values[:, :n])).shape[0]
    needed = math.ceil(n_parameters / 3)
    if distinct < needed:
        raise DatasetError(
            f"{where}: {distinct} distinct configuration(s) but identifying {n_parameters} parameters "
            f"needs at least {needed} (3 equations per configuration)"
        )
    # Warnings: joint limits and degree columns that look like radians.
    if robot is not None:
        outside = ~robot.within_limits(joints)
        if outside.any():
            rows_out = np.flatnonzero(outside) + 1
            low, high = robot.joint_limits[:, 0], robot.joint_limits[:, 1]
            cols = sorted({ordered[c] for c in np.flatnonzero(((joints < low) | (joints > high)).any(axis=0))})
            warnings.warn(
                f"{where}: data rows {_rows_list(rows_out)} have joint values outside the limits of "
                f"robot {robot.name!r} (columns {', '.join(cols)})",
                DatasetWarning, stacklevel=2,
            )
    revolute = np.array(types) == "R"
    if angle_unit == "deg" and revolute.any() and len(values) >= needed:
        if np.all(np.abs(values[:, :n][:, revolute]) <= 2 * math.pi):
            warnings.warn(
                f"{where}: every revolute joint value is within ±6.3 deg; are the _deg columns "
                "really radians?",
                DatasetWarning, stacklevel=2,
            )
    # Sidecar.
    robot_name = robot.name if robot is not None else ""
    truth, metadata = None, {}
    meta_path = sidecar_path(path)
    if meta_path.exists() or meta_path.is_symlink():
        try:
            meta = read_json(meta_path, "dataset sidecar")
        except InputFileError as exc:
            raise DatasetError(str(exc)) from None
        if not isinstance(meta, dict) or meta.get("schema") != SCHEMA:
            raise DatasetError(
                f"{meta_path}: not a {SCHEMA} sidecar (schema {meta.get('schema') if isinstance(meta, dict) else None!r})"
            )
        if meta.get("csv_sha256") not in (None, csv_sha256):
            warnings.warn(
                f"{meta_path}: describes a different version of {path.name} (the CSV was edited or "
                "replaced after it was written); its truth and metadata may not match the rows",
                DatasetWarning, stacklevel=2,
            )
        for key, kinds, label in (("robot", (str,), "a string"), ("joint_types", (str,), "a string such as \"RRRRRR\""),
                                  ("csv_sha256", (str,), "a string"), ("truth", (dict,), "an object"),
                                  ("metadata", (dict,), "an object")):
            if meta.get(key) is not None and not isinstance(meta[key], kinds):
                raise DatasetError(f"{meta_path}: key {key!r} must be {label}, got {type(meta[key]).__name__} "
                                   f"{meta[key]!r:.60}")
        sidecar_types = meta.get("joint_types")
        if sidecar_types is not None and tuple(sidecar_types) != types:
            raise DatasetError(
                f"{meta_path}: joint_types {sidecar_types!r} do not match the CSV columns ({''.join(types)})"
            )
        # The sidecar says which arm was measured: keep it (a caller decides whether a
        # different robot is acceptable; kincal calibrate refuses it).
        robot_name = str(meta.get("robot") or robot_name)
        if robot is not None and meta.get("robot") not in (None, "", robot.name):
            warnings.warn(
                f"{meta_path}: dataset was written for robot {meta.get('robot')!r}, read with {robot.name!r}",
                DatasetWarning, stacklevel=2,
            )
        truth = meta.get("truth")
        metadata = meta.get("metadata") or {}
    return Dataset(
        joints=joints,
        positions=positions,
        robot=robot_name,
        true_positions=true_positions,
        truth=truth,
        metadata=metadata,
        source=where,
        joint_types=types,
        **extras,
    )


# ---------------------------------------------------------------------------
# Optional full-pose columns: per-point std, orientation, temperature
# ---------------------------------------------------------------------------

_EXTRA_RE = re.compile(r"^(s[xyz]|s?r[xyz])_([a-z]+)$|^temperature_degc$")

#: Optional column groups: attribute, column prefixes, kind of unit.
_EXTRA_GROUPS = (
    ("position_std", ("sx", "sy", "sz"), "length"),
    ("orientations", ("rx", "ry", "rz"), "angle"),
    ("orientation_std", ("srx", "sry", "srz"), "angle"),
)


def _check_pose_extras(dataset: "Dataset", where: str) -> None:
    """Validate and store the optional full-pose arrays of a Dataset (shapes, signs)."""
    m = dataset.joints.shape[0]
    for attr, shape in (("position_std", (m, 3)), ("orientations", (m, 3)), ("orientation_std", (m, 3)),
                        ("temperature", (m,))):
        value = getattr(dataset, attr)
        if value is None:
            continue
        array = np.array(value, dtype=float)
        if array.shape != shape:
            raise DatasetError(f"{where}{attr} must have shape {shape}, got {array.shape}")
        if not np.all(np.isfinite(array)):
            raise DatasetError(f"{where}{attr} has non-finite values")
        if attr.endswith("_std") and np.any(array <= 0):
            raise DatasetError(f"{where}{attr} must be positive (row {int(np.argmax((array <= 0).any(-1))) + 1})")
        object.__setattr__(dataset, attr, array)
    if dataset.orientation_std is not None and dataset.orientations is None:
        raise DatasetError(f"{where}orientation_std given without orientations")


def _subset_pose_extras(dataset: "Dataset", indices) -> dict:
    """The optional per-pose arrays restricted to ``indices`` (for :meth:`Dataset.subset`)."""
    return {attr: None if getattr(dataset, attr) is None else getattr(dataset, attr)[indices]
            for attr in ("position_std", "orientations", "orientation_std", "temperature")}


def _read_pose_extras(names: list[str], values: np.ndarray, rows: list[list[str]], where: str) -> dict:
    """Read the optional full-pose columns of a dataset CSV into library units.

    Parameters
    ----------
    names : list of str
        Header, in file order.
    values : ndarray, shape (M, n_columns)
        Every cell as a float (already checked finite), file column order.
    rows : list of list of str
        The cells as text (for messages).
    where : str
        File name for messages.

    Returns
    -------
    dict
        Keyword arguments of :class:`Dataset`: ``position_std``, ``orientations``,
        ``orientation_std`` (mm, rad) and ``temperature`` (°C), those present.
    """
    found = {}
    for k, name in enumerate(names):
        if _EXTRA_RE.match(name):
            found[name.rsplit("_", 1)[0] if name != "temperature_degc" else "temperature"] = (k, name)
    out: dict = {}
    for attr, prefixes, kind in _EXTRA_GROUPS:
        present = [p for p in prefixes if p in found]
        if not present:
            continue
        missing = [f"{p}_<unit>" for p in prefixes if p not in found]
        if missing:
            raise DatasetError(f"{where}: column(s) {', '.join(found[p][1] for p in present)} need "
                               f"{', '.join(missing)} too (the group {'/'.join(prefixes)} comes complete)")
        table = LENGTH_TO_MM if kind == "length" else ANGLE_TO_RAD
        units = {}
        for p in prefixes:
            k, name = found[p]
            unit = name.rsplit("_", 1)[1]
            if unit not in table:
                raise DatasetError(f"{where}: column {name!r} has unknown {kind} unit {unit!r} "
                                   f"(use {' or '.join('_' + u for u in sorted(table))})")
            units.setdefault(unit, name)
        if len(units) > 1:
            raise DatasetError(f"{where}: mixed units in {' and '.join(repr(c) for c in units.values())}; "
                               "use one unit per column group")
        unit = next(iter(units))
        cols = [found[p][0] for p in prefixes]
        block = values[:, cols] * table[unit] if table[unit] != 1.0 else values[:, cols].copy()
        bound = MAX_ABS_LENGTH_MM if kind == "length" else MAX_ABS_ANGLE_TURNS * 2 * math.pi
        bad = (np.abs(block) > bound) | ((block <= 0) if attr.endswith("_std") else False)
        if np.any(bad):
            r, c = np.argwhere(bad)[0]
            why = ("a standard deviation must be positive" if attr.endswith("_std") and block[r, c] <= 0
                   else "impossible for the declared unit")
            raise DatasetError(f"{where}: {_row_ref(r + 1)}, column {names[cols[c]]!r}: "
                               f"{rows[r][cols[c]]} is {why}")
        out[attr] = block
    if "orientation_std" in out and "orientations" not in out:
        raise DatasetError(f"{where}: orientation standard deviations (srx_…) without orientation columns (rx_…)")
    if "temperature" in found:
        k, name = found["temperature"]
        out["temperature"] = values[:, k].copy()
    return out


def _append_pose_extras(dataset: "Dataset", header: list[str], values: np.ndarray, angle_unit: str,
                        length_unit: str) -> tuple[list[str], np.ndarray]:
    """Header and values with the optional full-pose columns appended (file units)."""
    blocks = [values]
    header = list(header)
    for attr, prefixes, kind in _EXTRA_GROUPS:
        block = getattr(dataset, attr)
        if block is None:
            continue
        unit = length_unit if kind == "length" else angle_unit
        factor = (LENGTH_TO_MM if kind == "length" else ANGLE_TO_RAD)[unit]
        header += [f"{p}_{unit}" for p in prefixes]
        blocks.append(block if factor == 1.0 else block / factor)
    if dataset.temperature is not None:
        header.append("temperature_degc")
        blocks.append(dataset.temperature[:, None])
    return header, (np.hstack(blocks) if len(blocks) > 1 else values)
