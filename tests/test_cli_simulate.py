"""``kincal simulate`` (kincal.cli.simulate)."""

from __future__ import annotations

import json

import numpy as np

from kincal.cli import main
from kincal.formats.dataset import read_dataset

ARGS = ["simulate", "rs10n", "--n-identification", "12", "--n-validation", "9", "--seed", "8"]


def test_writes_the_campaign_folder(tmp_path, capsys):
    out = tmp_path / "camp"
    assert main(ARGS + ["--out", str(out)]) == 0
    assert sorted(p.name for p in out.iterdir()) == [".kincal-output.json",
        "campaign.json", "identification.csv", "identification.meta.json", "validation.csv", "validation.meta.json"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["camp"]  # no temporary folder left
    ident = read_dataset(out / "identification.csv", "rs10n")
    valid = read_dataset(out / "validation.csv", "rs10n", n_parameters=0)
    assert (ident.n_poses, valid.n_poses) == (12, 9)
    campaign = json.loads((out / "campaign.json").read_text())
    assert campaign["settings"]["seed"] == 8 and campaign["truth"]["preset"] == "memoir"
    assert "12 identification + 9 validation" in capsys.readouterr().out


def test_refuses_an_existing_folder(tmp_path, capsys):
    out = tmp_path / "camp"
    out.mkdir()
    (out / "keep.txt").write_text("mine")
    assert main(ARGS + ["--out", str(out)]) == 2
    assert "already exists (use --force" in capsys.readouterr().err
    assert sorted(p.name for p in out.iterdir()) == ["keep.txt"]


def test_force_replaces_the_folder(tmp_path):
    out = tmp_path / "camp"
    assert main(ARGS + ["--out", str(out)]) == 0
    first = read_dataset(out / "identification.csv")
    (out / "stale.txt").write_text("old")
    assert main(ARGS[:-1] + ["9", "--out", str(out), "--force"]) == 0
    assert not (out / "stale.txt").exists()
    second = read_dataset(out / "identification.csv")
    assert not np.array_equal(first.joints, second.joints)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["camp"]


def test_bad_noise_spec_is_a_usage_error(tmp_path, capsys):
    out = tmp_path / "camp"
    assert main(ARGS + ["--noise", "student-t:0.01", "--out", str(out)]) == 2
    assert "--noise: noise spec 'student-t:0.01': student-t takes SCALE:NU" in capsys.readouterr().err
    assert not out.exists()


def test_unknown_robot_is_a_usage_error(tmp_path, capsys):
    assert main(["simulate", "rs99", "--seed", "1", "--out", str(tmp_path / "c")]) == 2
    assert "unknown robot 'rs99'" in capsys.readouterr().err


def test_rad_output_reads_back_exactly(tmp_path):
    from kincal.simulation import simulate_campaign

    out = tmp_path / "camp"
    assert main(ARGS + ["--angle-unit", "rad", "--out", str(out)]) == 0
    ident, _ = simulate_campaign("rs10n", n_identification=12, n_validation=9, rng=8)
    back = read_dataset(out / "identification.csv", "rs10n")
    assert np.array_equal(back.joints, ident.joints) and np.array_equal(back.positions, ident.positions)


def test_help_documents_every_noise_spec(capsys):
    assert main(["simulate", "--help"]) == 0
    text = capsys.readouterr().out
    for spec in ("gaussian:SIGMA", "student-t:SCALE:NU", "outliers:SIGMA:F:SOUT", "laplace:SIGMA",
                 "tracker:A:B", "--force", "--coverage"):
        assert spec in text
