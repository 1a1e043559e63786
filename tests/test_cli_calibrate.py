import csv
import json
from pathlib import Path

import numpy as np
import pytest

from kincal.cli import main
from kincal.formats.dataset import write_dataset

CAMPAIGN = Path(__file__).resolve().parents[1] / "data" / "campaigns" / "rs10n-memoir"


@pytest.fixture(scope="module")
def small(tmp_path_factory):
    """First 30 identification and validation rows of the canonical campaign."""
    from kincal.formats.dataset import read_dataset

    folder = tmp_path_factory.mktemp("campaign")
    ident = read_dataset(CAMPAIGN / "identification.csv", "rs10n")
    valid = read_dataset(CAMPAIGN / "validation.csv", "rs10n")
    write_dataset(ident.subset(np.arange(30)), folder / "identification.csv")
    write_dataset(valid.subset(np.arange(30)), folder / "validation.csv")
    return folder


def test_calibrate_writes_result_and_deviations(small, tmp_path, capsys):
    """The memoir's case: measurements in the base frame, DH deviations only."""
    out = tmp_path / "run"
    code = main(["calibrate", "rs10n", str(small / "identification.csv"), "--method", "lm", "--identify", "dh",
                 "--validate", str(small / "validation.csv"), "--out", str(out), "--no-figures", "--quiet"])
    assert code == 0
    assert capsys.readouterr().err == ""  # --quiet: no progress lines
    result = json.loads((out / "result.json").read_text())
    assert result["method"] == "lm" and result["groups"] == ["dh"]
    assert result["kinematics_kernel"] == "numba"  # the default kernel (compiled), recorded
    assert set(result["deviations"]) >= {"alpha0", "d2", "theta6"}
    val = result["position_errors_mm"]["validation"]["calibrated"]["measured"]
    before = result["position_errors_mm"]["validation"]["nominal"]["measured"]
    assert val["rms"] < before["rms"] / 100
    assert {"mean", "rms", "max"} <= set(before)
    # the parallel axes 2 and 3: d3 is merged into d2, so the identified set has full rank
    (fixed,) = result["selection"]["fixed"]
    assert fixed["name"] == "d3" and fixed["combination"] == "d2 - d3" and fixed["partners"] == ["d2"]
    assert result["diagnostics"]["identifiability"]["unidentifiable_directions"] == []
    rows = list(csv.DictReader((out / "deviations.csv").open()))
    assert len(rows) == 24 and rows[0]["name"] == "alpha0"
    assert rows[13]["name"] == "d2"
    assert float(rows[13]["estimate"]) == pytest.approx(result["deviations"]["d2"]["estimate"])
    assert rows[14]["status"] == "merged" and rows[14]["std"] == "" and rows[14]["merged_into"] == "d2"
    # refuses an existing folder, replaces it with --force
    assert main(["calibrate", "rs10n", str(small / "identification.csv"), "--method", "lse", "--out", str(out)]) == 2
    assert json.loads((out / "result.json").read_text())["method"] == "lm"
    assert main(["calibrate", "rs10n", str(small / "identification.csv"), "--method", "lse", "--identify", "dh",
                 "--out", str(out), "--force", "--mask", "d2,a1,theta3", "--no-figures"]) == 0
    result = json.loads((out / "result.json").read_text())
    assert result["method"] == "lse" and result["mask"] == ["a1", "d2", "theta3"]
    assert {f["kind"] for f in result["selection"]["fixed"]} == {"excluded"}


def test_bad_input_fails_cleanly_before_writing(small, tmp_path, capsys):
    out = tmp_path / "never"
    ident = str(small / "identification.csv")
    assert main(["calibrate", "rs10n", ident, "--method", "ekff", "--out", str(out)]) == 2
    assert "unknown method 'ekff'" in capsys.readouterr().err
    assert main(["calibrate", "rs10n", ident, "--method", "ekf", "-o", "alpha=1", "--out", str(out)]) == 2
    assert "has no option" in capsys.readouterr().err
    assert main(["calibrate", "rs10n", ident, "--method", "ekf", "-o", "measurement_std=-1", "--out", str(out)]) == 2
    assert main(["calibrate", "rs10n", ident, "--method", "ekf", "--mask", "d9", "--out", str(out)]) == 2
    assert "no parameter 'd9'" in capsys.readouterr().err
    assert main(["calibrate", "rs10n", str(small / "missing.csv"), "--method", "ekf", "--out", str(out)]) == 2
    assert not out.exists()
    assert not any(p.name.startswith(".never") for p in tmp_path.iterdir())


def test_result_records_the_numpy_reference_when_it_ran(small, tmp_path, monkeypatch):
    from kincal.model.kinematics import use_kernel

    with use_kernel("numpy"):
        code = main(["calibrate", "rs10n", str(small / "identification.csv"), "--method", "ekf", "--identify", "dh",
                     "--out", str(tmp_path / "reference"), "--no-figures", "--quiet"])
    assert code == 0
    assert json.loads((tmp_path / "reference" / "result.json").read_text())["kinematics_kernel"] == "numpy"
