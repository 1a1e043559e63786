"""kincal import: instrument files into datasets; round trips and named errors on malformed files."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

from kincal.cli import main
from kincal.formats.dataset import read_dataset, write_dataset
from kincal.model.dataset import Dataset, DatasetError
from kincal.formats.importing import ImportFileError, ImportMapping, euler_to_rpy, import_measurements, read_mapping
from kincal.model.orientation import rpy_to_matrix

ROOT = Path(__file__).resolve().parents[1]
UR10 = ROOT / "data" / "real" / "ur10-landgraf2021"
MAPPING = UR10 / "mapping.toml"
SERIES_D = UR10 / "source" / "Series_D" / "measurements_iso_cubes.csv"

HEADER = "j1;j2;j3;j4;j5;j6;px;py;pz;sx;sy;sz;temp"


def tracker_file(tmp_path, rows=12, *, edit=None, header=HEADER, name="export.csv", seed=0, position_scale=1.0):
    """A small ';'/decimal-comma file like a tracker's export; ``edit(lines)`` mangles it."""
    rng = np.random.default_rng(seed)
    lines = [header]
    for _ in range(rows):
        q = rng.uniform(-3, 3, 6)
        p = rng.uniform(-2000, 2000, 3) * position_scale
        s = rng.uniform(0.001, 0.05, 3)
        lines.append(";".join(repr(float(v)).replace(".", ",") for v in [*q, *p, *s, 21.5]))
    if edit is not None:
        lines = edit(lines)
    path = tmp_path / name
    path.write_text("\n".join(lines) + "\n")
    return path


def small_mapping(**changes):
    base = dict(joint_columns=[f"j{k}" for k in range(1, 7)], joint_unit="rad", position_columns=["px", "py", "pz"],
                position_unit="mm", position_std_columns=["sx", "sy", "sz"], temperature_column="temp",
                delimiter=";", decimal=",")
    base.update(changes)
    return ImportMapping(**base)


# ------------------------------------------------------------------ round trips


def test_import_reads_decimal_comma_and_units(tmp_path):
    path = tracker_file(tmp_path, position_scale=1e-3)
    data = import_measurements(path, small_mapping(position_unit="m", joint_unit="deg"), robot="ur10")
    raw = np.array([[float(c.replace(",", ".")) for c in line.split(";")]
                    for line in path.read_text().splitlines()[1:]])
    np.testing.assert_allclose(data.joints, np.radians(raw[:, :6]), rtol=1e-15)
    np.testing.assert_allclose(data.positions, raw[:, 6:9] * 1000.0, rtol=1e-15)
    np.testing.assert_allclose(data.position_std, raw[:, 9:12] * 1000.0, rtol=1e-15)
    np.testing.assert_array_equal(data.temperature, raw[:, 12])
    assert data.metadata["import"]["ignored_columns"] == []


def test_dataset_with_full_pose_columns_round_trips_bit_exactly(tmp_path):
    rng = np.random.default_rng(3)
    m = 20
    data = Dataset(joints=rng.uniform(-3, 3, (m, 6)), positions=rng.normal(0, 1000, (m, 3)), robot="x",
                   position_std=rng.uniform(0.001, 0.1, (m, 3)), orientations=rng.uniform(-3, 3, (m, 3)),
                   orientation_std=rng.uniform(1e-5, 1e-3, (m, 3)), temperature=rng.uniform(20, 23, m))
    path = write_dataset(data, tmp_path / "d.csv", angle_unit="rad", length_unit="mm")
    back = read_dataset(path, n_parameters=0)
    for attr in ("joints", "positions", "position_std", "orientations", "orientation_std", "temperature"):
        np.testing.assert_array_equal(getattr(back, attr), getattr(data, attr), err_msg=attr)
    sub = back.subset([2, 5])
    np.testing.assert_array_equal(sub.orientations, data.orientations[[2, 5]])
    in_deg = read_dataset(write_dataset(data, tmp_path / "e.csv", angle_unit="deg", length_unit="m"), n_parameters=0)
    np.testing.assert_allclose(in_deg.orientations, data.orientations, rtol=1e-14)
    np.testing.assert_allclose(in_deg.position_std, data.position_std, rtol=1e-14)


def test_euler_conversion_keeps_the_rotation():
    rng = np.random.default_rng(1)
    angles = rng.uniform(-1.5, 1.5, (50, 3))
    from scipy.spatial.transform import Rotation

    for convention in ("XYZ", "zyx", "ZYZ"):
        np.testing.assert_allclose(rpy_to_matrix(euler_to_rpy(angles, convention)),
                                   Rotation.from_euler(convention, angles).as_matrix(), atol=1e-13)
    np.testing.assert_array_equal(euler_to_rpy(angles, "xyz"), angles)


def test_cli_import_from_another_folder_with_relative_paths(tmp_path, monkeypatch, capsys):
    work = tmp_path / "work"
    work.mkdir()
    shutil.copy(SERIES_D, work / "cubes.csv")
    shutil.copy(MAPPING, work / "map.toml")
    monkeypatch.chdir(work)
    assert main(["import", "ur10", "cubes.csv", "--mapping", "map.toml", "--out", "out"]) == 0
    data = read_dataset("out/cubes.csv", "ur10")
    assert data.n_poses == 632 and data.orientations is not None and data.orientation_std is not None
    assert (work / "out" / "cubes.meta.json").exists()
    # The same again: refused without --force, nothing changed.
    before = (work / "out" / "cubes.csv").read_bytes()
    assert main(["import", "ur10", "cubes.csv", "--mapping", "map.toml", "--out", "out"]) == 2
    assert "already exists" in capsys.readouterr().err
    assert (work / "out" / "cubes.csv").read_bytes() == before
    # Never into a folder that holds the input.
    assert main(["import", "ur10", "out/cubes.csv", "--mapping", "map.toml", "--out", "out", "--force"]) == 2
    assert "contains the input" in capsys.readouterr().err
    assert (work / "out" / "cubes.csv").read_bytes() == before


def test_cli_import_with_options_only(tmp_path, monkeypatch):
    path = tracker_file(tmp_path)
    monkeypatch.chdir(tmp_path)
    args = ["import", "ur10", path.name, "--delimiter", ";", "--decimal", ",", "--joints", "j1,j2,j3,j4,j5,j6",
            "--joint-unit", "rad", "--position", "px,py,pz", "--position-std", "sx,sy,sz", "--out", "o"]
    assert main(args) == 0
    data = read_dataset("o/export.csv", "ur10", n_parameters=0)
    assert data.position_std is not None and data.orientations is None
    assert data.metadata["import"]["ignored_columns"] == ["temp"]


def test_cli_import_without_mapping_needs_the_columns(tmp_path, capsys):
    path = tracker_file(tmp_path)
    assert main(["import", "ur10", str(path), "--out", str(tmp_path / "o")]) == 2
    assert "--joints" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


# ------------------------------------------------------------- malformed files


def _swap(index, old, new):
    def edit(lines):
        lines[index] = lines[index].replace(old, new, 1)
        return lines
    return edit


@pytest.mark.parametrize("edit, needles", [
    (_swap(3, ";", ";abc;"), ["data row 3 (file line 4)", "has 14 fields"]),
    (lambda lines: lines[:4] + [""] + lines[4:], ["data row 4", "blank"]),
    (_swap(0, "py", "pY"), ["'py'", "not in the header", "did you mean 'pY'"]),
    (_swap(0, "j1", "j2"), ["column 'j2' appears twice (columns 1 and 2)"]),
    (lambda lines: [lines[0]] + [lines[1].replace(",", ".", 1)] + lines[2:], ["data row 1", "column 'j1'",
                                                                             "decimal point"]),
    (lambda lines: lines[:2] + [";".join(["x"] + lines[2].split(";")[1:])] + lines[3:],
     ["data row 2 (file line 3)", "column 'j1'", "'x' is not a number"]),
    (lambda lines: lines[:5] + [";".join(lines[5].split(";")[:9] + ["0"] + lines[5].split(";")[10:])] + lines[6:],
     ["data row 5", "column 'sx'", "must be positive"]),
    (lambda lines: lines[:2] + [";".join(lines[2].split(";")[:6] + ["nan"] + lines[2].split(";")[7:])] + lines[3:],
     ["data row 2", "column 'px'", "not a finite number"]),
])
def test_malformed_file_is_rejected_with_a_named_error(tmp_path, edit, needles):
    path = tracker_file(tmp_path, edit=edit)
    with pytest.raises(ImportFileError) as info:
        import_measurements(path, small_mapping())
    message = str(info.value)
    assert str(path) in message
    for needle in needles:
        assert needle in message, message


def test_wrong_unit_and_wrong_delimiter_are_named(tmp_path):
    path = tracker_file(tmp_path)
    with pytest.raises(ImportFileError, match=r"data row 1 \(file line 2\), column 'px'.*impossible in the declared unit 'm'"):
        import_measurements(_positions_in_m(tmp_path), small_mapping(position_unit="m"))
    with pytest.raises(ImportFileError, match=r"column 'j1'.*impossible in the declared unit 'rad'"):
        import_measurements(_degrees_as_rad(tmp_path), small_mapping())
    with pytest.raises(ImportFileError, match="no ',' delimiter"):
        import_measurements(path, small_mapping(delimiter=",", decimal="."))


def _positions_in_m(tmp_path):
    """A file whose positions are mm values while the mapping says m: > 100 m is impossible."""
    def edit(lines):
        out = [lines[0]]
        for line in lines[1:]:
            cells = line.split(";")
            cells[6] = "123456,7"
            out.append(";".join(cells))
        return out
    return tracker_file(tmp_path, edit=edit, name="mm_as_m.csv")


def _degrees_as_rad(tmp_path):
    """Joint values in degrees under a mapping that says rad: beyond 2 turns is impossible."""
    def edit(lines):
        cells = lines[1].split(";")
        cells[0] = "725,0"
        return [lines[0], ";".join(cells)] + lines[2:]
    return tracker_file(tmp_path, edit=edit, name="deg_as_rad.csv")


def test_cli_malformed_input_exits_2_and_writes_nothing(tmp_path, capsys):
    path = tracker_file(tmp_path, edit=_swap(3, ";", ";abc;"))
    good = tracker_file(tmp_path, name="good.csv", seed=2)
    out = tmp_path / "out"
    args = ["import", "ur10", str(good), str(path), "--delimiter", ";", "--decimal", ",", "--joints", "j1,j2,j3,j4,j5,j6",
            "--joint-unit", "rad", "--position", "px,py,pz", "--out", str(out)]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert "data row 3" in err and str(path) in err
    assert not out.exists() and not list(tmp_path.glob(".out.partial.*"))


def test_joint_count_must_match_the_robot(tmp_path):
    path = tracker_file(tmp_path)
    mapping = small_mapping(joint_columns=["j1", "j2", "j3", "j4", "j5"])
    with pytest.raises(ImportFileError, match="maps 5 columns but robot 'Universal Robots UR10' has 6"):
        import_measurements(path, mapping, robot="ur10")


def test_std_optional_reads_a_file_without_std_but_not_a_partial_one(tmp_path):
    no_std = tracker_file(tmp_path, header="j1;j2;j3;j4;j5;j6;px;py;pz;a;b;c;temp", name="nostd.csv")
    mapping = small_mapping(std_optional=True)
    assert import_measurements(no_std, mapping).position_std is None
    partial = tracker_file(tmp_path, header="j1;j2;j3;j4;j5;j6;px;py;pz;sx;b;c;temp", name="partial.csv")
    with pytest.raises(ImportFileError, match="'sy'.*not in the header"):
        import_measurements(partial, mapping)
    with pytest.raises(ImportFileError, match="'sx'.*not in the header"):
        import_measurements(no_std, small_mapping())


# ------------------------------------------------------------------- mappings


@pytest.mark.parametrize("text, needle", [
    ('schema = "other"\n', "schema must be 'kincal-import/1'"),
    ('schema = "kincal-import/1"\ncolour = 1\n', "unknown key(s) colour"),
    ('schema = "kincal-import/1"\n[joints]\ncolumns = ["a"]\nunit = "rad"\n', "missing [position] columns"),
    ('schema = "kincal-import/1"\n[joints]\ncolumns = ["a"]\nunit = "grad"\n[position]\ncolumns = ["x","y","z"]\n',
     "[joints] unit must be one of"),
    ('schema = "kincal-import/1"\n[joints]\ncolumns = ["a"]\nunit = "rad"\n[position]\ncolumns = ["x","y"]\n',
     "[position] columns must name 3 columns"),
    ('schema = "kincal-import/1"\n[joints]\ncolumns = ["a"]\nunit = "rad"\n[position]\ncolumns = ["x","y","z"]\n'
     '[orientation]\ncolumns = ["x","b","c"]\n', "mapped twice"),
    ('schema = "kincal-import/1"\n[joints]\ncolumns = ["a"]\nunit = "rad"\n[position]\ncolumns = ["x","y","z"]\n'
     '[orientation]\ncolumns = ["p","b","c"]\nconvention = "XYx"\n', "not an Euler axis sequence"),
    ('schema = "kincal-import/1"\n[joints]\ncolumns = ["a"]\nunit = "rad"\n[position]\ncolumns = ["x","y","z"]\n'
     'unti = "mm"\n', "[position] has unknown key(s) unti"),
    ('schema = "kincal-import/1"\ndecimal = ","\ndelimiter = ","\n[joints]\ncolumns = ["a"]\nunit = "rad"\n'
     '[position]\ncolumns = ["x","y","z"]\n', "also the delimiter"),
    ("schema = [", "not a valid TOML file"),
])
def test_malformed_mapping_is_rejected_naming_file_and_key(tmp_path, text, needle):
    path = tmp_path / "m.toml"
    path.write_text(text)
    with pytest.raises(ImportFileError) as info:
        read_mapping(path)
    assert str(path) in str(info.value) and needle in str(info.value), str(info.value)


def test_shipped_ur10_mapping_reads():
    mapping = read_mapping(MAPPING)
    assert mapping.orientation_convention == "XYZ" and mapping.decimal == "," and mapping.delimiter == ";"
    assert mapping.robot == "ur10" and mapping.std_optional


# --------------------------------------------------------- dataset validation


def test_dataset_rejects_incomplete_or_mixed_full_pose_groups(tmp_path):
    path = tmp_path / "d.csv"
    rows = "\n".join(",".join(["0.1"] * 6 + [str(k), "2", "3", "0.1", "0.2"]) for k in range(10))
    path.write_text("q1_rad,q2_rad,q3_rad,q4_rad,q5_rad,q6_rad,x_mm,y_mm,z_mm,rx_deg,ry_deg\n" + rows + "\n")
    with pytest.raises(DatasetError, match=r"need rz_<unit> too"):
        read_dataset(path, n_parameters=0)
    rows = "\n".join(",".join(["0.1"] * 6 + [str(k), "2", "3", "0.1", "0.2", "0.3"]) for k in range(10))
    path.write_text("q1_rad,q2_rad,q3_rad,q4_rad,q5_rad,q6_rad,x_mm,y_mm,z_mm,rx_deg,ry_rad,rz_deg\n" + rows + "\n")
    with pytest.raises(DatasetError, match="mixed units"):
        read_dataset(path, n_parameters=0)
    path.write_text("q1_rad,q2_rad,q3_rad,q4_rad,q5_rad,q6_rad,x_mm,y_mm,z_mm,sx_mm,sy_mm,sz_mm\n"
                    + "\n".join(",".join(["0.1"] * 6 + [str(k), "2", "3", "0.1", "-0.2", "0.3"]) for k in range(10))
                    + "\n")
    with pytest.raises(DatasetError, match=r"data row 1 \(file line 2\), column 'sy_mm'.*must be positive"):
        read_dataset(path, n_parameters=0)


def _cell(line: str, k: int, edit) -> str:
    """``line`` (';'-separated) with field ``k`` (measurement_x in the UR10 files) passed through ``edit``."""
    cells = line.split(";")
    cells[k] = edit(cells[k])
    return ";".join(cells)


@pytest.mark.parametrize("mangle, needle", [
    (lambda lines: lines[:7] + [lines[7].replace(";", ";x", 15)[: len(lines[7])]] + lines[8:], "data row 7 (file line 8)"),
    (lambda lines: [lines[0].replace("measurement_y;", "measurement_Y;", 1)] + lines[1:],
     "'measurement_y' (did you mean 'measurement_Y'?) not in the header"),
    (lambda lines: [lines[0]] + [line.replace(",", ".") for line in lines[1:]], "decimal point"),
    (lambda lines: lines[:3] + [_cell(lines[3], 8, lambda c: c.replace(",", ".") + "e0")] + lines[4:], "decimal point"),
    (lambda lines: lines[:5] + [_cell(lines[5], 8, lambda c: "\u0661" + c)] + lines[6:], "is not a number"),
    (lambda lines: lines[:100] + [lines[100].rsplit(";", 1)[0]] + lines[101:], "data row 100 (file line 101) has 25 fields"),
])
def test_a_mangled_ur10_file_is_rejected_with_a_named_error(tmp_path, mangle, needle):
    lines = SERIES_D.read_text().splitlines()
    path = tmp_path / "mangled.csv"
    path.write_text("\n".join(mangle(lines)) + "\n")
    assert main(["import", "ur10", str(path), "--mapping", str(MAPPING), "--out", str(tmp_path / "out")]) == 2
    with pytest.raises(ImportFileError) as info:
        import_measurements(path, read_mapping(MAPPING))
    assert str(path) in str(info.value) and needle in str(info.value), str(info.value)
    assert not (tmp_path / "out").exists()
