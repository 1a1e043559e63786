"""Bad inputs get a named error, exit 2, no traceback, inputs untouched, no output.

Each case runs the command line as a user would (``kincal.cli.main``, from a
scratch folder with relative paths) and checks: the exit code, that the message
names the culprit (file, option, value), that no traceback is printed, that
every input file is byte-identical afterwards (hashed) and that no output
folder, not even a partial one, is left.  Issue 15 items 8, 9, 10, 13, 16, 17.
"""

from __future__ import annotations

import hashlib
import json
import os
import warnings
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import kincal.formats.dataset as dataset_module
from kincal.cli import main
from kincal.formats.dataset import read_dataset, write_dataset
from kincal.model.dataset import Dataset, DatasetError

from _scratch import EXAMPLES, work  # noqa: F401  (work: the fixture)


def _hashes(folder: Path) -> dict:
    out = {}
    for path in sorted(folder.rglob("*")):
        if path.is_symlink():
            out[str(path)] = "link:" + os.readlink(path)
        elif path.is_file():
            out[str(path)] = hashlib.sha256(path.read_bytes()).hexdigest()
    return out


def run_bad(capsys, work: Path, argv, *, names, code=2, out="out"):
    """Run ``kincal argv``; assert the exit code, the culprit named, no traceback, inputs intact, no output."""
    before = _hashes(work)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        rc = main(argv)
    captured = capsys.readouterr()
    text = captured.out + captured.err
    assert rc == code, text
    for name in names:
        assert name in text, f"{name!r} not named in: {text}"
    assert "Traceback" not in text
    assert _hashes(work) == before, "an input was modified"
    if out:
        assert not (work / out).exists()
        assert not [p for p in work.iterdir() if p.name.startswith(f".{out}")], "partial output left"
    return text


CALIBRATE = ["calibrate", "ur5.toml", "identification.csv", "--out", "out", "-q", "--no-figures"]


# --- measurement files ------------------------------------------------------------------------


def test_csv_that_is_a_directory(capsys, work):
    (work / "folder.csv").mkdir()
    run_bad(capsys, work, ["calibrate", "ur5.toml", "folder.csv", "--out", "out", "-q"], names=["folder.csv", "directory"])


def test_csv_that_is_a_symlink_loop(capsys, work):
    os.symlink("loop-b.csv", work / "loop-a.csv")
    os.symlink("loop-a.csv", work / "loop-b.csv")
    run_bad(capsys, work, ["calibrate", "ur5.toml", "loop-a.csv", "--out", "out", "-q"], names=["loop-a.csv"])


@pytest.mark.skipif(os.geteuid() == 0, reason="root reads files whatever their mode")
def test_unreadable_csv(capsys, work):
    os.chmod(work / "identification.csv", 0)
    try:
        run_bad(capsys, work, CALIBRATE, names=["identification.csv", "cannot read"])
    finally:
        os.chmod(work / "identification.csv", 0o644)


def test_sidecar_that_is_a_directory(capsys, work):
    os.remove(work / "identification.meta.json")
    (work / "identification.meta.json").mkdir()
    run_bad(capsys, work, CALIBRATE, names=["identification.meta.json", "directory"])


@pytest.mark.parametrize("key, value", [("robot", 5), ("metadata", [1, 2]), ("joint_types", 6), ("truth", "x")])
def test_sidecar_with_wrong_types(capsys, work, key, value):
    meta = json.loads((work / "identification.meta.json").read_text())
    meta[key] = value
    (work / "identification.meta.json").write_text(json.dumps(meta))
    run_bad(capsys, work, CALIBRATE, names=["identification.meta.json", repr(key)])


def test_sidecar_naming_another_robot_is_refused(capsys, work):
    meta = json.loads((work / "identification.meta.json").read_text())
    meta["robot"] = "Kawasaki RS10N"
    (work / "identification.meta.json").write_text(json.dumps(meta))
    run_bad(capsys, work, CALIBRATE, names=["identification.csv", "Kawasaki RS10N", "Universal Robots UR5"])
    # the library keeps the sidecar's name instead of overwriting it with the robot passed in
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        assert read_dataset(work / "identification.csv", "ur5").robot == "Kawasaki RS10N"


def test_file_above_the_size_limit_is_refused_before_reading(capsys, work, monkeypatch):
    monkeypatch.setattr(dataset_module, "MAX_FILE_BYTES", 1000)
    run_bad(capsys, work, CALIBRATE, names=["identification.csv", "MAX_FILE_BYTES"])


def test_large_file_is_read_by_the_fast_path_exactly(tmp_path):
    """10^5 rows: the C reader gives the same doubles as ``float`` on every cell."""
    rng = np.random.default_rng(5)
    M = 100_000
    joints = rng.uniform(-3, 3, (M, 6))
    positions = rng.uniform(-2000, 2000, (M, 3)) * 10.0 ** rng.integers(-3, 2, (M, 1))
    path = write_dataset(Dataset(joints, positions, robot="x"), tmp_path / "big.csv", angle_unit="rad")
    data = read_dataset(path, n_parameters=0)
    assert np.array_equal(data.joints, joints) and np.array_equal(data.positions, positions)


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(row=st.integers(1, 40), column=st.integers(0, 8),
       cell=st.sampled_from(["abc", "", "1,5", "nan", "inf", "1e400", "--1", "0x10"]))
def test_a_bad_cell_is_named_by_row_and_column(tmp_path, row, column, cell):
    lines = (EXAMPLES / "ur5-tracker" / "identification.csv").read_text().splitlines()
    header = lines[0].split(",")
    fields = lines[row].split(",")
    fields[column] = cell
    lines[row] = ",".join(fields)
    path = tmp_path / "bad.csv"
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(DatasetError) as info:
        read_dataset(path, n_parameters=0)
    message = str(info.value)
    assert "bad.csv" in message
    if cell == "1,5":  # an extra field: the row is named
        assert f"data row {row}" in message
    else:
        assert f"data row {row}" in message and repr(header[column]) in message


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(values=st.lists(st.floats(-1e4, 1e4, allow_nan=False), min_size=18, max_size=18))
def test_fast_and_checking_readers_agree(tmp_path, values):
    """A file the fast path accepts reads as the row-by-row reader reads it (quotes force the latter)."""
    array = np.array(values).reshape(2, 9)
    text = "q1_rad,q2_rad,q3_rad,q4_rad,q5_rad,q6_rad,x_mm,y_mm,z_mm\n" + "\n".join(
        ",".join(repr(float(v)) for v in row) for row in array) + "\n"
    plain, quoted = tmp_path / "plain.csv", tmp_path / "quoted.csv"
    plain.write_text(text)
    quoted.write_text(text.replace(f"{repr(float(array[0, 0]))},", f'"{repr(float(array[0, 0]))}",', 1))
    outcomes = []
    for path in (plain, quoted):
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                data = read_dataset(path, n_parameters=0)
            outcomes.append(np.hstack([data.joints, data.positions]).tolist())
        except DatasetError as exc:
            outcomes.append(str(exc).replace(str(path), "FILE"))
    assert outcomes[0] == outcomes[1]


# --- robot files and options ------------------------------------------------------------------


def test_binary_robot_file_is_named(capsys, work):
    (work / "binary.toml").write_bytes(bytes(range(256)) * 4)
    run_bad(capsys, work, ["fk", "binary.toml", "--joints", "0,0,0,0,0,0"], names=["binary.toml", "UTF-8"], out=None)
    run_bad(capsys, work, ["calibrate", "binary.toml", "identification.csv", "--out", "out", "-q"], names=["binary.toml"])


def test_option_value_that_is_not_a_number_is_named(capsys, work):
    run_bad(capsys, work, CALIBRATE + ["-o", "measurement_std=abc"], names=["measurement_std", "'abc'"])
    run_bad(capsys, work, CALIBRATE + ["--method", "pf-memoir", "-o", "n_particles=many"], names=["n_particles", "'many'"])


@pytest.mark.parametrize("method, typo, suggestion", [
    ("lm", "measurment_std", "measurement_std"),
    ("pf-memoir", "n_particle", "n_particles"),
    ("ekf-memoir", "measurement_sd", "measurement_std"),
])
def test_unknown_option_gets_a_suggestion(capsys, work, method, typo, suggestion):
    text = run_bad(capsys, work, CALIBRATE + ["--method", method, "-o", f"{typo}=1"], names=[typo, "did you mean"])
    assert repr(suggestion) in text


@pytest.mark.parametrize("value", ["1,2", "a,b,c", "1,2,inf"])
def test_bad_smr_is_named(capsys, work, value):
    run_bad(capsys, work, CALIBRATE + ["--smr", value], names=["--smr", value])


@pytest.mark.parametrize("value", ["-1", "0,0", "[1, 2]", "0"])
def test_bad_measurement_std_is_named(capsys, work, value):
    run_bad(capsys, work, CALIBRATE + ["-o", f"measurement_std={value}"], names=["measurement_std"])


def test_calibrate_negative_seed_is_named(capsys, work):
    run_bad(capsys, work, CALIBRATE + ["--seed", "-1"], names=["--seed", "-1"])


def test_fk_empty_joint_field(capsys, work):
    run_bad(capsys, work, ["fk", "rs10n", "--joints", "0,,0,0,0,0,0"], names=["--joints", "value 2", "empty"], out=None)


def test_fk_negative_precision(capsys, work):
    assert main(["fk", "rs10n", "--joints", "0,0,0,0,0,0", "--precision", "-3"]) == 2
    err = capsys.readouterr().err
    assert "--precision" in err and "-3" in err and "Traceback" not in err


def test_fk_warns_for_joints_outside_their_limits(capsys):
    assert main(["fk", "rs10n", "--joints", "0,0,0,0,0,9", "--angle-unit", "rad"]) == 0
    err = capsys.readouterr().err
    assert "joint(s) 6 outside the limits" in err


# --- simulate ---------------------------------------------------------------------------------


@pytest.mark.parametrize("spec", ["student-t:0.01:1e-300", "gaussian:1e6"])
def test_simulate_refuses_noise_that_makes_an_unreadable_file(capsys, work, spec):
    run_bad(capsys, work, ["simulate", "rs10n", "--noise", spec, "--seed", "1", "--out", "out"],
            names=[spec.split(":")[0], "noise spec"])


