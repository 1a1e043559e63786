"""Notebook parameters are refused before any kernel starts (issue 15 items 11, 14, 15, 16, 17; issue 13).

Every notebook names a validator in its metadata and every one of its parameters is checked with
bounds that keep memory and time finite.  Through the CLI: exit 2, the parameter named, no
traceback, no run folder, no ``latest`` link.
"""

import json

import pytest

from _helpers_rerun import REPO, assert_clean_error, kincal, listing

from kincal.pipeline.parameters import VALIDATORS, check_run
from kincal.pipeline.plan import NotebookRun, PipelineInputError, planned_runs

RUNS = {run.name: run for run in planned_runs()}

#: (notebook, parameters, words the message must contain)
BAD = [
    ("01_dh_modelling", {"n_workspace_samples": -5}, ["n_workspace_samples", "-5"]),
    ("01_dh_modelling", {"n_workspace_samples": 2_000_000_000}, ["n_workspace_samples", "1,000,000"]),
    ("01_dh_modelling", {"pose_deg": [0, 0, 0]}, ["pose_deg", "6"]),
    ("01_dh_modelling", {"scale_min": 5.0}, ["scale_min", "scale_max"]),
    ("01_dh_modelling", {"seed": 1.5}, ["seed", "int"]),
    ("02_kalman_filters", {"n_identification": 1e400}, ["n_identification", "inf"]),
    ("02_kalman_filters", {"noise_sigma": float("nan")}, ["noise_sigma"]),
    ("02_kalman_filters", {"methods": ["lm", "lm"]}, ["methods", "repeated"]),
    ("03_particle_filters", {"n_particles": 10.0}, ["n_particles", "int"]),
    ("03_particle_filters", {"n_particles": 10**9}, ["n_particles", "100,000"]),
    ("03_particle_filters", {"noise": "gaussian:"}, ["noise"]),
    ("03_particle_filters", {"smc_ekf_method": "ukf"}, ["smc_ekf_method"]),
    ("04_rs10n_campaign", {"noise": "gaussian:abc"}, ["noise", "abc"]),
    ("04_rs10n_campaign", {"noise": "student-t:0.01:1e-300"}, ["noise", "1e-300"]),
    ("04_rs10n_campaign", {"noise": "gaussian:1e6"}, ["noise", "1e6"]),
    ("04_rs10n_campaign", {"coverage": "huge"}, ["coverage", "huge"]),
    ("04_rs10n_campaign", {"n_validation": 0}, ["n_validation"]),
    ("04_rs10n_experiments", {"n_identification": 100_000_000}, ["n_identification", "100,000"]),
    ("04_rs10n_experiments", {"n_identification": 40.0}, ["n_identification", "int"]),
    ("04_rs10n_experiments", {"smc_particles": -1}, ["smc_particles"]),
    ("04_rs10n_experiments", {"ekf_r": float("inf")}, ["ekf_r"]),
    ("05_identifiability", {"pose_counts": [6, 10**9]}, ["pose_counts[1]"]),
    ("05_identifiability", {"n_candidates": 10**8}, ["n_candidates"]),
    ("05_identifiability", {"index": "O9"}, ["index", "O9"]),
    ("05_identifiability", {"n_repeats": 0}, ["n_repeats"]),
    ("06_monte_carlo", {"seeds": 10**9}, ["seeds"]),
    ("06_monte_carlo", {"n_jobs": 0}, ["n_jobs"]),
    ("06_monte_carlo", {"size": "huge"}, ["size"]),
]


def test_every_notebook_names_a_validator_and_its_defaults_pass():
    for path in sorted((REPO / "notebooks").glob("*.ipynb")):
        meta = json.loads(path.read_text())["metadata"]
        assert meta["kincal"]["validator"] == VALIDATORS[path.stem], path.name
    for run in RUNS.values():  # the runs.toml extra runs too
        check_run(run)


@pytest.mark.parametrize("name, parameters, words", BAD, ids=[f"{n}-{list(p)[0]}" for n, p, _ in BAD])
def test_bad_parameters_are_refused_naming_them(name, parameters, words):
    with pytest.raises(PipelineInputError) as caught:
        check_run(NotebookRun(RUNS[name].notebook, name, parameters))
    for word in words:
        assert word in str(caught.value)


@pytest.mark.parametrize("args, words", [
    (["-p", "n_identification", "100000000"], ["n_identification", "100,000"]),
    (["-p", "n_identification", "1e400"], ["n_identification", "finite number", "1e400"]),  # the strict number reader
    (["-p", "noise", "laplace:x"], ["noise", "laplace:x"]),
    (["-p", "seed", "7", "-p", "seed", "8"], ["-p seed given twice"]),
    (["-p", "output_dir", "/x"], ["output_dir is set by kincal", "--out"]),
    (["-p", "sede", "7"], ["unknown parameter", "sede"]),
    (["--out", "."], ["is the current folder"]),
])
def test_run_notebook_refuses_bad_input_with_exit_2(tmp_path, args, words):
    proc = kincal("run-notebook", "04_rs10n_experiments", *args, cwd=tmp_path)
    assert_clean_error(proc, 2, *words)
    assert listing(tmp_path) == []  # no run folder, no latest, no staging folder


def test_unknown_notebook_is_exit_2(tmp_path):
    assert_clean_error(kincal("run-notebook", "07_nope", cwd=tmp_path), 2, "07_nope", "available")
