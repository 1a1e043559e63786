"""Dataset container and CSV/JSON file format (kincal.formats.dataset)."""

from __future__ import annotations

import json
import math
import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from kincal.formats.dataset import DatasetWarning, read_dataset, sidecar_path, write_dataset
from kincal.model.dataset import Dataset, DatasetError
from kincal.formats.robots import rs10n

HEADER = "q1_deg,q2_deg,q3_deg,q4_deg,q5_deg,q6_deg,x_mm,y_mm,z_mm"


def random_dataset(rng, m=20, *, truth=True) -> Dataset:
    robot = rs10n()
    low, high = robot.joint_limits.T
    q = rng.uniform(low, high, size=(m, 6))
    true = rng.normal(scale=600.0, size=(m, 3))
    measured = true + rng.normal(scale=0.01, size=(m, 3))
    return Dataset(
        q, measured, robot=robot.name,
        true_positions=true if truth else None,
        truth={"deviations": {"a0": 0.1, "theta6": -1e-3}} if truth else None,
        metadata={"seed": 7, "noise": {"model": "gaussian", "sigma_mm": 0.01}},
    )


def good_rows(m=10, seed=0) -> list[str]:
    rng = np.random.default_rng(seed)
    q = rng.uniform(-90, 90, size=(m, 6))
    p = rng.uniform(-1000, 1000, size=(m, 3))
    return [",".join(repr(v) for v in row) for row in np.hstack([q, p]).tolist()]


def write_text(tmp_path, text, name="data.csv"):
    path = tmp_path / name
    path.write_text(text)
    return path


def csv_text(header=HEADER, rows=None):
    rows = good_rows() if rows is None else rows
    return header + "\n" + "\n".join(rows) + "\n"


# --------------------------------------------------------------- round trip


def test_round_trip_rad_mm_is_bit_exact(tmp_path):
    rng = np.random.default_rng(1)
    data = random_dataset(rng)
    path = write_dataset(data, tmp_path / "d.csv", angle_unit="rad", length_unit="mm")
    back = read_dataset(path, rs10n())
    assert np.array_equal(back.joints, data.joints)
    assert np.array_equal(back.positions, data.positions)
    assert np.array_equal(back.true_positions, data.true_positions)
    assert back.truth == data.truth
    assert back.metadata == data.metadata
    assert back.robot == data.robot
    assert back.source == str(path)


@settings(max_examples=30, deadline=None)
@given(st.lists(st.floats(min_value=-12.0, max_value=12.0, allow_subnormal=True), min_size=9 * 8, max_size=9 * 8))
def test_round_trip_rad_mm_bit_exact_any_doubles(tmp_path_factory, values):
    """Any finite double (subnormals, -0.0, 17-digit values) survives rad/mm exactly."""
    a = np.array(values).reshape(8, 9)
    a[:, 6:] *= 5e3
    a[:, 0] = np.linspace(-3.0, 3.0, 8) + a[:, 0] * 1e-3  # distinct configurations
    data = Dataset(a[:, :6], a[:, 6:])
    path = write_dataset(data, tmp_path_factory.mktemp("h") / "d.csv", angle_unit="rad", length_unit="mm")
    back = read_dataset(path)
    assert np.array_equal(back.joints.view(np.int64), data.joints.view(np.int64))  # also keeps -0.0
    assert np.array_equal(back.positions.view(np.int64), data.positions.view(np.int64))


def test_round_trip_deg_m_within_float_rounding(tmp_path):
    rng = np.random.default_rng(2)
    data = random_dataset(rng)
    path = write_dataset(data, tmp_path / "d.csv", angle_unit="deg", length_unit="m")
    back = read_dataset(path, rs10n())
    # One division on writing, one multiplication on reading, each correctly
    # rounded: a relative error of at most ~2 ulp (4 eps to be safe).
    eps = np.finfo(float).eps
    assert np.all(np.abs(back.joints - data.joints) <= 4 * eps * np.abs(data.joints))
    assert np.all(np.abs(back.positions - data.positions) <= 4 * eps * np.abs(data.positions))
    assert np.all(np.abs(back.true_positions - data.true_positions) <= 4 * eps * np.abs(data.true_positions))


def test_write_names_columns_with_units_and_prismatic_joints(tmp_path):
    data = Dataset(np.arange(24.0).reshape(8, 3) / 10, np.ones((8, 3)) * np.arange(8)[:, None],
                   joint_types="RPR")
    path = write_dataset(data, tmp_path / "d.csv", angle_unit="rad", length_unit="m")
    assert path.read_text().splitlines()[0] == "q1_rad,q2_m,q3_rad,x_m,y_m,z_m"
    back = read_dataset(path, n_parameters=0)
    assert back.joint_types == ("R", "P", "R")
    assert np.allclose(back.joints, data.joints, rtol=1e-15, atol=0)


def test_write_is_atomic_and_leaves_no_temporary_files(tmp_path):
    data = random_dataset(np.random.default_rng(3))
    write_dataset(data, tmp_path / "d.csv")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["d.csv", "d.meta.json"]
    bad = data.replace(metadata={"x": object()})
    with pytest.raises(DatasetError, match="JSON"):
        write_dataset(bad, tmp_path / "e.csv")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["d.csv", "d.meta.json"]


def test_column_order_is_free(tmp_path):
    rows = good_rows()
    cols = HEADER.split(",")
    perm = [8, 0, 7, 1, 6, 2, 3, 4, 5]
    text = ",".join(cols[k] for k in perm) + "\n" + "\n".join(
        ",".join(r.split(",")[k] for k in perm) for r in rows) + "\n"
    a = read_dataset(write_text(tmp_path, csv_text(), "a.csv"))
    b = read_dataset(write_text(tmp_path, text, "b.csv"))
    assert np.array_equal(a.joints, b.joints) and np.array_equal(a.positions, b.positions)


def test_edited_csv_warns_that_sidecar_is_stale(tmp_path):
    data = random_dataset(np.random.default_rng(4))
    path = write_dataset(data, tmp_path / "d.csv")
    path.write_text("\n".join(path.read_text().splitlines()[:-1]) + "\n")
    with pytest.warns(DatasetWarning, match="different version"):
        back = read_dataset(path)
    assert back.truth == data.truth


# ------------------------------------------------------- bad files, one each


def test_missing_file(tmp_path):
    with pytest.raises(FileNotFoundError, match="does not exist"):
        read_dataset(tmp_path / "nope.csv")


def test_empty_file(tmp_path):
    with pytest.raises(DatasetError, match=r"data\.csv: empty file"):
        read_dataset(write_text(tmp_path, ""))


def test_header_only(tmp_path):
    with pytest.raises(DatasetError, match="no data rows"):
        read_dataset(write_text(tmp_path, HEADER + "\n"))


def test_missing_joint_column(tmp_path):
    header = HEADER.replace("q3_deg,", "")
    rows = [",".join(r.split(",")[:2] + r.split(",")[3:]) for r in good_rows()]
    with pytest.raises(DatasetError, match=r"missing joint column\(s\) q3"):
        read_dataset(write_text(tmp_path, csv_text(header, rows)))


def test_missing_position_column(tmp_path):
    header = HEADER.replace(",z_mm", "")
    rows = [r.rsplit(",", 1)[0] for r in good_rows()]
    with pytest.raises(DatasetError, match=r"missing position column\(s\) z_<unit>"):
        read_dataset(write_text(tmp_path, csv_text(header, rows)))


def test_partial_true_positions(tmp_path):
    header = HEADER + ",x_true_mm"
    rows = [r + ",1.0" for r in good_rows()]
    with pytest.raises(DatasetError, match=r"missing true position column\(s\) y_true_<unit>, z_true_<unit>"):
        read_dataset(write_text(tmp_path, csv_text(header, rows)))


def test_extra_column(tmp_path):
    header = HEADER + ",temperature_c"
    rows = [r + ",20.0" for r in good_rows()]
    with pytest.raises(DatasetError, match=r"data\.csv: unknown column 'temperature_c'"):
        read_dataset(write_text(tmp_path, csv_text(header, rows)))


def test_extra_column_suggests_the_right_name(tmp_path):
    header = HEADER.replace("q1_deg", "Q1_deg")
    with pytest.raises(DatasetError, match=r"unknown column 'Q1_deg' \(did you mean 'q1_deg'\?\)"):
        read_dataset(write_text(tmp_path, csv_text(header)))


def test_duplicate_column(tmp_path):
    header = HEADER.replace("q2_deg", "q1_deg")
    with pytest.raises(DatasetError, match=r"duplicate column 'q1_deg' \(columns 1 and 2\)"):
        read_dataset(write_text(tmp_path, csv_text(header)))


def test_joint_given_twice_in_two_units(tmp_path):
    header = HEADER.replace("q2_deg", "q1_rad")
    with pytest.raises(DatasetError, match=r"joint 1 appears twice, as 'q1_deg' and 'q1_rad'"):
        read_dataset(write_text(tmp_path, csv_text(header)))


def test_unknown_unit(tmp_path):
    header = HEADER.replace("q4_deg", "q4_grad")
    with pytest.raises(DatasetError, match=r"column 'q4_grad' has unknown unit 'grad'"):
        read_dataset(write_text(tmp_path, csv_text(header)))


def test_mixed_angle_units(tmp_path):
    header = HEADER.replace("q5_deg", "q5_rad")
    with pytest.raises(DatasetError, match=r"mixed angle units \('q1_deg' and 'q5_rad'\)"):
        read_dataset(write_text(tmp_path, csv_text(header)))


def test_mixed_length_units(tmp_path):
    header = HEADER.replace("y_mm", "y_m")
    with pytest.raises(DatasetError, match=r"mixed length units \('x_mm' and 'y_m'\)"):
        read_dataset(write_text(tmp_path, csv_text(header)))


def test_wrong_field_count(tmp_path):
    rows = good_rows()
    rows[3] = rows[3] + ",1.0"
    with pytest.raises(DatasetError, match=r"data row 4 \(file line 5\) has 10 fields but the header has 9"):
        read_dataset(write_text(tmp_path, csv_text(rows=rows)))


def test_blank_line_inside(tmp_path):
    rows = good_rows()
    rows.insert(2, "")
    with pytest.raises(DatasetError, match=r"data row 3 \(file line 4\) is blank"):
        read_dataset(write_text(tmp_path, csv_text(rows=rows)))


def test_trailing_blank_lines_are_fine(tmp_path):
    data = read_dataset(write_text(tmp_path, csv_text() + "\n\n"))
    assert data.n_poses == 10


def test_non_numeric_value(tmp_path):
    rows = good_rows()
    cells = rows[4].split(",")
    cells[7] = "12,5".replace(",", ";")
    rows[4] = ",".join(cells)
    with pytest.raises(DatasetError, match=r"data row 5 \(file line 6\), column 'y_mm': '12;5' is not a number"):
        read_dataset(write_text(tmp_path, csv_text(rows=rows)))


@pytest.mark.parametrize("cell", ["17_97.06", "\u0661\u0662", "\uff11\uff12", "0x10", "1e"])
def test_numbers_outside_the_strict_syntax_are_refused(tmp_path, cell):
    """Python's float reads the first three (digit grouping, Arabic-Indic and full-width digits); a file may not."""
    rows = good_rows()
    cells = rows[2].split(",")
    cells[1] = cell
    rows[2] = ",".join(cells)
    with pytest.raises(DatasetError, match=r"data row 3 \(file line 4\), column 'q2_deg': .* is not a number"):
        read_dataset(write_text(tmp_path, csv_text(rows=rows)))


def test_empty_cell(tmp_path):
    rows = good_rows()
    cells = rows[0].split(",")
    cells[2] = ""
    rows[0] = ",".join(cells)
    with pytest.raises(DatasetError, match=r"data row 1 \(file line 2\), column 'q3_deg': '<empty>' is not a number"):
        read_dataset(write_text(tmp_path, csv_text(rows=rows)))


@pytest.mark.parametrize("token", ["nan", "inf", "-inf", "NaN"])
def test_nan_or_inf(tmp_path, token):
    rows = good_rows()
    cells = rows[6].split(",")
    cells[1] = token
    rows[6] = ",".join(cells)
    with pytest.raises(DatasetError, match=rf"data row 7 \(file line 8\), column 'q2_deg': '{token}' is not a finite number"):
        read_dataset(write_text(tmp_path, csv_text(rows=rows)))


def test_impossible_angle_degrees_in_rad_column(tmp_path):
    header = HEADER.replace("_deg", "_rad")
    with pytest.raises(DatasetError, match=r"data row 1 \(file line 2\), column 'q\d_rad': .* impossible "
                                           r"for the declared unit .*degrees written in a _rad column"):
        read_dataset(write_text(tmp_path, csv_text(header)))


def test_impossible_angle_in_deg_column(tmp_path):
    rows = good_rows()
    cells = rows[2].split(",")
    cells[0] = "725.0"
    rows[2] = ",".join(cells)
    with pytest.raises(DatasetError, match=r"data row 3 \(file line 4\), column 'q1_deg': 725.0 is impossible"):
        read_dataset(write_text(tmp_path, csv_text(rows=rows)))


def test_unusual_but_possible_angle_is_accepted(tmp_path):
    """Two turns is the bound: 700 deg is unusual (beyond RS10N limits: warning) but legal."""
    rows = good_rows()
    cells = rows[2].split(",")
    cells[5] = "700.0"
    rows[2] = ",".join(cells)
    with pytest.warns(DatasetWarning, match=r"data rows 3 have joint values outside the limits .*q6_deg"):
        data = read_dataset(write_text(tmp_path, csv_text(rows=rows)), rs10n())
    assert data.joints[2, 5] == pytest.approx(math.radians(700.0))


def test_impossible_length_mm_in_m_column(tmp_path):
    header = HEADER.replace("_mm", "_m")
    rows = good_rows()
    with pytest.raises(DatasetError, match=r"column '[xyz]_m': .* impossible .*millimetres written in an _m column"):
        read_dataset(write_text(tmp_path, csv_text(header, [r.replace(r.split(",")[6], "850.0", 1) for r in rows])))


def test_duplicate_rows(tmp_path):
    rows = good_rows()
    rows[7] = rows[2]
    with pytest.raises(DatasetError, match=r"duplicate rows: data rows 3, 8 are identical"):
        read_dataset(write_text(tmp_path, csv_text(rows=rows)))


def test_repeated_configuration_with_new_measurement_is_allowed(tmp_path):
    rows = good_rows(m=9)
    cells = rows[0].split(",")
    cells[-1] = repr(float(cells[-1]) + 0.01)
    rows.append(",".join(cells))
    data = read_dataset(write_text(tmp_path, csv_text(rows=rows)))
    assert data.n_poses == 10


def test_too_few_rows_for_the_robot(tmp_path):
    with pytest.raises(DatasetError, match=r"7 distinct configuration\(s\) but identifying 24 parameters needs at least 8"):
        read_dataset(write_text(tmp_path, csv_text(rows=good_rows(m=7))), rs10n())


def test_too_few_rows_counts_distinct_configurations(tmp_path):
    rows = good_rows(m=7)
    cells = rows[0].split(",")
    cells[-1] = repr(float(cells[-1]) + 0.01)
    rows.append(",".join(cells))  # 8 rows, 7 configurations
    with pytest.raises(DatasetError, match=r"7 distinct configuration"):
        read_dataset(write_text(tmp_path, csv_text(rows=rows)))


def test_too_few_rows_with_explicit_parameter_count(tmp_path):
    path = write_text(tmp_path, csv_text(rows=good_rows(m=7)))
    assert read_dataset(path, n_parameters=21).n_poses == 7
    with pytest.raises(DatasetError, match="identifying 22 parameters needs at least 8"):
        read_dataset(path, n_parameters=22)


def test_wrong_joint_count_for_robot(tmp_path):
    header = "q1_deg,q2_deg,q3_deg,q4_deg,q5_deg,x_mm,y_mm,z_mm"
    rows = [",".join(r.split(",")[:5] + r.split(",")[6:]) for r in good_rows()]
    with pytest.raises(DatasetError, match=r"5 joint columns \(q1..q5\) but robot 'Kawasaki RS10N' has 6 joints"):
        read_dataset(write_text(tmp_path, csv_text(header, rows)), rs10n())


def test_wrong_joint_type_for_robot(tmp_path):
    header = HEADER.replace("q3_deg", "q3_mm")
    with pytest.raises(DatasetError, match=r"column 'q3_mm' is a prismatic .* joint 3 of robot 'Kawasaki RS10N' is revolute"):
        read_dataset(write_text(tmp_path, csv_text(header)), rs10n())


def test_joint_limit_violation_warns_naming_rows(tmp_path):
    rows = good_rows()
    for r in (1, 4):
        cells = rows[r].split(",")
        cells[1] = "-120.0"  # joint 2 lower limit is -105 deg
        rows[r] = ",".join(cells)
    with pytest.warns(DatasetWarning, match=r"data rows 2, 5 have joint values outside .*columns q2_deg"):
        read_dataset(write_text(tmp_path, csv_text(rows=rows)), rs10n())


def test_degrees_that_look_like_radians_warn(tmp_path):
    rng = np.random.default_rng(5)
    q = rng.uniform(-3, 3, size=(10, 6))
    p = rng.uniform(-1000, 1000, size=(10, 3))
    rows = [",".join(map(repr, row)) for row in np.hstack([q, p]).tolist()]
    with pytest.warns(DatasetWarning, match="really radians"):
        read_dataset(write_text(tmp_path, csv_text(rows=rows)))


def test_no_warning_on_a_clean_file(tmp_path):
    data = random_dataset(np.random.default_rng(6))
    path = write_dataset(data, tmp_path / "d.csv")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        read_dataset(path, rs10n())


def test_bad_sidecar_json(tmp_path):
    path = write_text(tmp_path, csv_text())
    sidecar_path(path).write_text("{not json")
    with pytest.raises(DatasetError, match=r"data\.meta\.json: not valid JSON"):
        read_dataset(path)


def test_sidecar_with_wrong_schema(tmp_path):
    path = write_text(tmp_path, csv_text())
    sidecar_path(path).write_text(json.dumps({"schema": "something-else"}))
    with pytest.raises(DatasetError, match="not a kincal-dataset/1 sidecar"):
        read_dataset(path)


def test_sidecar_joint_types_mismatch(tmp_path):
    path = write_text(tmp_path, csv_text())
    sidecar_path(path).write_text(json.dumps({"schema": "kincal-dataset/1", "joint_types": "RRPRRR"}))
    with pytest.raises(DatasetError, match="joint_types 'RRPRRR' do not match the CSV columns"):
        read_dataset(path)


def test_dataset_rejects_bad_joint_types():
    with pytest.raises(DatasetError, match="joint_types"):
        Dataset(np.zeros((2, 3)), np.zeros((2, 3)), joint_types="RX")


def test_subset_keeps_joint_types_and_truth():
    data = random_dataset(np.random.default_rng(8))
    sub = data.subset([0, 2])
    assert sub.n_poses == 2 and sub.joint_types == data.joint_types and sub.truth == data.truth
    assert np.array_equal(sub.true_positions, data.true_positions[[0, 2]])
