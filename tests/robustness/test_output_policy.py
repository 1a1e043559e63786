"""Every command that writes a folder goes through one output-folder policy (issue 15, data loss 1-3).

Each case runs the command as a user would (a subprocess, relative paths, from another folder or
from the repository root) and checks: exit code 2, a message naming the folder at fault, no
traceback, the inputs byte-identical (hashed), nothing new written.
"""

import shutil

import pytest

from _helpers_rerun import REPO, assert_clean_error, kincal, listing, tree_hash

from kincal.io.output import write_marker

SOURCES = [REPO / name for name in ("notebooks", "src", "book", "data", "tests")]


@pytest.fixture
def arm(tmp_path):
    """A folder ``d`` with a robot file, a measured campaign and its sidecars, as a user has."""
    d = tmp_path / "d"
    d.mkdir()
    shutil.copy(REPO / "data" / "examples" / "ur5.toml", d / "ur5.toml")
    for name in ("identification.csv", "identification.meta.json"):
        shutil.copy(REPO / "data" / "examples" / "ur5-tracker" / name, d / name)
    return d


@pytest.mark.parametrize("args, culprit", [
    (["run-notebook", "01_dh_modelling", "--out", "notebooks", "--force"], "notebooks"),
    (["run-notebook", "01_dh_modelling", "--out", "notebooks/runs/x"], "notebooks"),
    (["run-notebook", "01_dh_modelling", "--out", "src/kincal", "--force"], "src"),
    (["run-notebook", "01_dh_modelling", "--out", ".", "--force"], "current folder"),
    (["reproduce", "--out", "book", "--force", "--no-book"], "book"),
    (["reproduce", "--out", "data/x", "--no-book"], "data"),
    (["simulate", "rs10n", "--seed", "1", "--out", "tests", "--force"], "tests"),
    (["simulate", "rs10n", "--seed", "1", "--out", "data/campaigns/rs10n-memoir", "--force"], "data"),
    (["study", "--cache", "runs/c", "--out", "notebooks", "--force"], "notebooks"),
    (["calibrate", "rs10n", "data/campaigns/rs10n-memoir/identification.csv", "--out", "data", "--force"], "data"),
])
def test_repository_sources_are_never_an_output(args, culprit):
    before = tree_hash(*SOURCES)
    top = listing(REPO)
    proc = kincal(*args, cwd=REPO)
    assert_clean_error(proc, 2, culprit)
    assert tree_hash(*SOURCES) == before
    assert listing(REPO) == top  # no 'latest' link, no staging folder in the root


def test_simulate_refuses_an_output_holding_its_robot_file(arm, tmp_path):
    before = tree_hash(arm)
    proc = kincal("simulate", "d/ur5.toml", "--n-identification", "10", "--n-validation", "5", "--seed", "1",
                  "--out", "d", "--force", cwd=tmp_path)
    assert_clean_error(proc, 2, "contains the input d/ur5.toml")
    assert tree_hash(arm) == before


def test_calibrate_refuses_an_output_holding_or_inside_its_inputs(arm, tmp_path):
    before = tree_hash(arm)
    for out in ("d", "."):
        proc = kincal("calibrate", "d/ur5.toml", "d/identification.csv", "--method", "lm", "--out", out,
                      "--force", cwd=tmp_path)
        assert_clean_error(proc, 2, "output folder")
    assert tree_hash(arm) == before
    assert listing(tmp_path) == ["d"]


def test_study_out_is_staged_and_needs_force(tmp_path):
    (tmp_path / "S").mkdir()
    (tmp_path / "S" / "mine.txt").write_text("keep")
    proc = kincal("study", "--cache", "cache", "--out", "S", cwd=tmp_path)
    assert_clean_error(proc, 2, "already exists", "--force")
    assert listing(tmp_path / "S") == ["mine.txt"] and not (tmp_path / "cache").exists()
    for args, culprit in ((["--cache", "S/cache", "--out", "S", "--force"], "contains the input S/cache"),
                          (["--cache", "S", "--out", "S/out"], "inside the input folder S"),
                          (["--cache", "S/mine.txt", "--out", "new"], "--cache S/mine.txt is a file")):
        assert_clean_error(kincal("study", *args, cwd=tmp_path), 2, culprit)
    assert listing(tmp_path) == ["S"] and listing(tmp_path / "S") == ["mine.txt"]


def test_study_writes_through_a_staged_folder(tmp_path, monkeypatch):
    """``kincal study`` replaces OUT only once the new outputs are complete, with --force."""
    import kincal.study.report as report
    from kincal.cli import main

    seen = {}

    def fake_study(size, **kwargs):
        import pandas as pd

        seen["cache"] = kwargs["cache_dir"]
        return {"all": pd.DataFrame({"status": ["ok"]}), "timing": {"trials": 1, "wall_s": 0.0, "trial_time_s": 0.0,
                                                                    "backend": "test", "workers": 1},
                "claims": pd.DataFrame({"verdict": ["x"], "claim": ["y"]})}

    def fake_write(results, out):
        seen["out"] = out
        (out / "trials.csv").write_text("new")
        raise RuntimeError("disk full")  # fails half-way

    monkeypatch.setattr(report, "run_sized_study", fake_study)
    monkeypatch.setattr(report, "write_outputs", fake_write)
    monkeypatch.chdir(tmp_path)
    (tmp_path / "S").mkdir()
    (tmp_path / "S" / "old.csv").write_text("old")
    write_marker(tmp_path / "S")  # a previous study output
    assert main(["study", "--cache", "c", "--out", "S", "--force"]) == 1
    assert seen["out"].name.startswith(".S.partial.")  # written beside S, not into it
    assert listing(tmp_path / "S") == ["old.csv"] and listing(tmp_path) == ["S"]


def test_relative_paths_resolve_from_where_the_command_runs(tmp_path):
    """``simulate --out`` relative, from a folder outside the repository."""
    proc = kincal("simulate", "rs10n", "--n-identification", "8", "--n-validation", "2", "--seed", "3",
                  "--out", "camp", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert sorted(listing(tmp_path / "camp")) == ["campaign.json", "identification.csv", "identification.meta.json",
                                                  "validation.csv", "validation.meta.json"]
    assert listing(tmp_path) == ["camp"]


def test_every_command_with_an_output_folder_uses_the_policy():
    """A command added later with ``--out`` must write through kincal.io.output too."""
    import kincal.cli

    with_out = []
    for name in kincal.cli.COMMANDS:
        path = REPO / "src" / "kincal" / "cli" / f"{name}.py"
        text = path.read_text()
        if '"--out"' not in text and "add_output(" not in text:  # add_output: --out and --force
            continue
        with_out.append(name)
        if '"--cache"' in text:  # a folder the command keeps and adds to: the same policy
            assert "check_work_folder(" in text, name
        if name == "reproduce":
            text = (REPO / "src" / "kincal" / "pipeline" / "run.py").read_text()
            assert "check_written_parameters(" in text  # cache_dir and the other written path parameters
        if "check_output_file(" in text:  # a one-file output (export, exercises grade): the file policy
            assert "inputs=" in text.split("check_output_file(", 1)[1].split(")")[0], name
            continue
        # a folder: kincal.io.output.staged_folder, directly or through kincal.cli.arguments.output_folder
        writer = "output_folder(" if "output_folder(" in text else "staged_folder("
        assert writer in text and "inputs=" in text.split(writer, 1)[1].split(")")[0], name
    assert len(with_out) >= 9, with_out


def test_one_file_outputs_follow_the_file_policy(arm, tmp_path):
    """export and exercises grade write one file: never over an input, never into the sources."""
    before, sources = tree_hash(arm), tree_hash(*SOURCES)
    cases = [
        (["export", "d/ur5.toml", "--format", "toml", "--out", "d/ur5.toml", "--force"], "is the input d/ur5.toml"),
        (["export", "d/ur5.toml", "--format", "urdf", "--out", str(REPO / "src" / "arm.urdf")], "kincal sources"),
        (["export", "d/ur5.toml", "--format", "urdf", "--out", "d"], "is a folder"),
        (["export", "d/ur5.toml", "--format", "urdf", "--out", "missing/arm.urdf"], "does not exist"),
        (["exercises", "grade", str(REPO / "exercises"), "--out", str(REPO / "exercises" / "grades.csv")],
         "kincal sources"),
    ]
    for args, culprit in cases:
        assert_clean_error(kincal(*args, cwd=tmp_path), 2, culprit)
    (tmp_path / "arm.urdf").write_text("old\n")
    assert_clean_error(kincal("export", "d/ur5.toml", "--format", "urdf", "--out", "arm.urdf", cwd=tmp_path), 2,
                       "already exists")
    assert (tmp_path / "arm.urdf").read_text() == "old\n"
    assert tree_hash(arm) == before and tree_hash(*SOURCES) == sources
    proc = kincal("export", "d/ur5.toml", "--format", "urdf", "--out", "arm.urdf", "--force", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert (tmp_path / "arm.urdf").read_text().lstrip().startswith("<?xml")
