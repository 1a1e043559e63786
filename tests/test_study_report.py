"""Study design, sized runs, written outputs, the ``kincal study`` command and the notebook validator."""

import json

import pandas as pd
import pytest

from kincal.cli import main as cli_main
from kincal.study.design import SIZES, all_trials, design, settings
from kincal.study.report import full_size_comparison, run_sized_study, validate_notebook_parameters, write_outputs
from kincal.study.spec import NOISE_MODELS, VARIANTS

TINY = dict(seeds=1, noises=("gaussian", "laplace"), methods=("lse", "ekf", "ekf-memoir", "ekf+pf"),
            n_identification=12, n_validation=6, pose_counts=(8, 12), pose_seeds=1, pose_methods=("lse", "ekf"),
            start_seeds=1, options={"ekf+pf": {"n_particles": 50}})


def test_full_design_is_the_complete_grid():
    full = design("full")
    s = SIZES["full"]
    assert len(full["main"]) == s["seeds"] * len(NOISE_MODELS) * 2 * len(VARIANTS)
    cells = {(t.noise, t.truth, t.label) for t in full["main"]}
    assert len(cells) == len(NOISE_MODELS) * 2 * len(VARIANTS)
    assert {t.n_identification for t in full["poses"]} == {8, 12, 25, 50, 100}
    assert all(t.start == "perturbed:2" for t in full["start"])


def test_book_design_is_the_full_grid_with_fewer_seeds():
    import argparse

    from kincal.cli.study import add_parser

    book, full = design("book"), design("full")
    for name in ("main", "poses", "start"):
        assert {(t.noise, t.truth, t.label, t.options, t.n_identification, t.start) for t in book[name]} == \
            {(t.noise, t.truth, t.label, t.options, t.n_identification, t.start) for t in full[name]}
        assert set(book[name]) <= set(full[name])  # the same trials as full's first seeds (shared cache)
        assert len({t.seed for t in book[name]}) == SIZES["book"]["seeds"]
    parser = argparse.ArgumentParser()
    add_parser(parser.add_subparsers())
    sizes = next(a for a in parser._subparsers._group_actions[0].choices["study"]._actions if a.dest == "size")
    assert tuple(sizes.choices) == tuple(SIZES)  # kincal study offers every size


def test_ci_design_keeps_every_method():
    ci = design("ci")
    assert {t.label for t in ci["main"]} == set(VARIANTS)
    assert len({t.seed for t in ci["main"]}) == 2
    # the pose sweep's 100-pose Gaussian trials are the main study's: run once
    assert len(all_trials(ci)) < sum(len(v) for v in ci.values())


def test_settings_refuse_unknown_names():
    with pytest.raises(ValueError, match="size"):
        settings("huge")
    with pytest.raises(ValueError, match="unknown study setting"):
        settings("ci", particles=3)
    with pytest.raises(ValueError, match="unknown method variant"):
        settings("ci", methods=("ekf", "kalman++"))


def test_sized_run_writes_tables_and_figures(tmp_path):
    results = run_sized_study("ci", cache_dir=tmp_path / "cache", n_jobs=1, progress_stream=False, **TINY)
    assert set(results) >= {"all", "main", "poses", "start", "timing"}
    assert (results["all"]["status"] == "ok").all(), results["all"]["error"].tolist()
    written = write_outputs(results, tmp_path / "out")
    for name in ("trials", "floor_ratio", "failures", "run_time", "poses", "claims", "table1", "timing",
                 "figure_floor_ratio", "figure_pose_counts", "figure_run_time"):
        assert written[name].exists() and written[name].stat().st_size > 0, name
    timing = json.loads(written["timing"].read_text())
    assert timing["trials"] == len(results["all"])
    assert set(timing["code"]) == {"lse", "ekf", "ekf-memoir", "ekf+pf"}
    assert not list((tmp_path / "out").glob(".*"))
    # chapter 6 compares its verdicts with a full-size run's claims.csv and timing.json
    same = full_size_comparison(results["claims"], tmp_path / "out")
    assert same["table"]["same"].all() and same["differ"] == [] and same["changed"] == []
    claims = pd.read_csv(written["claims"])
    claims.loc[0, "verdict"] = "inconclusive" if claims.loc[0, "verdict"] != "inconclusive" else "holds"
    claims.to_csv(written["claims"], index=False)
    timing["code"]["ekf"] = "0" * 16  # the full run used another ekf
    written["timing"].write_text(json.dumps(timing))
    other = full_size_comparison(results["claims"], tmp_path / "out")
    assert other["differ"] == [claims.loc[0, "claim"]] and other["changed"] == ["ekf"]


@pytest.mark.parametrize("argv, message", [
    (["study", "--jobs", "-1", "--cache", "c", "--out", "o"], "--jobs"),  # 0 is one per core
    (["study", "--dask-local", "0", "--cache", "c", "--out", "o"], "--dask-local"),
    (["study", "--seeds", "0", "--cache", "c", "--out", "o"], "--seeds"),
])
def test_cli_rejects_bad_options(argv, message, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert cli_main(argv) == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "c").exists()


def test_cli_dask_options_are_exclusive(capsys):
    assert cli_main(["study", "--dask-local", "2", "--dask-scheduler", "tcp://x:1", "--cache", "c", "--out", "o"]) == 2
    assert "not allowed with" in capsys.readouterr().err


def test_notebook_validator(tmp_path):
    from kincal.pipeline.parameters import monte_carlo  # bounds, then the study's own check of the size

    monte_carlo(size="ci", seeds=None, seed=0, n_jobs=2)
    validate_notebook_parameters(size="book")
    for bad in ({"size": "xl"}, {"seeds": 0}, {"n_jobs": 0}, {"seed": -1}, {"full_size_dir": str(tmp_path)}):
        with pytest.raises(ValueError):
            monte_carlo(**bad)
    for name in ("claims.csv", "timing.json"):
        (tmp_path / name).write_text("")
    monte_carlo(size="book", full_size_dir=str(tmp_path))  # a full run's --out folder
