"""kincal.experiments: the memoir's RS10N experiments (Table 3, Figures 23-24) and their notebook.

The reference ``tests/data/table3_reference.csv`` is ``run_experiment().table3()`` at the default
parameters (regenerate deliberately, after a change of a method's algorithm, with
``PYTHONPATH=src python -c "from kincal.experiments import run_experiment;
run_experiment().table3().to_csv('tests/data/table3_reference.csv')"`` and say why in the commit).
"""

from __future__ import annotations

import ast
import json
import warnings
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from scipy.stats import chi2

from kincal.experiments import (
    DEFAULTS,
    MEMOIR_EKF,
    MEMOIR_EKF_PF,
    OUTPUT_FILES,
    check_output_dir,
    check_parameters,
    run_experiment,
    write_outputs,
)
from kincal.formats.dataset import read_dataset
from kincal.particles import ParticleCollapseWarning
from kincal.published import table3 as published_table3
from kincal.simulation.truth import memoir_deviations

ROOT = Path(__file__).resolve().parents[1]
REFERENCE = ROOT / "tests" / "data" / "table3_reference.csv"
NOTEBOOK = ROOT / "notebooks" / "04_rs10n_experiments.ipynb"

#: Relative tolerance of the Table 3 regression.  The computation is deterministic (seeded
#: streams, no threads in the methods); what can differ between machines is floating-point
#: rounding in BLAS/LAPACK kernels (SIMD width, summation order), ~1e-16 relative per
#: operation, amplified by the EKF's ~100 sequential updates and the PF's 100 reweightings to
#: well below 1e-9.  A change of any algorithm moves entries by far more than that.
RTOL, ATOL = 1e-9, 1e-12


def _run(**parameters):
    with warnings.catch_warnings():  # the memoir's PF warns that its cloud collapses; nothing else is expected
        warnings.filterwarnings("ignore", message="particle cloud collapsed", category=ParticleCollapseWarning)
        return run_experiment(**parameters)


@pytest.fixture(scope="module")
def default():
    """The default configuration exactly: the memoir's two experiments plus ekf, ukf, smc, lm."""
    return _run()


# ---------------------------------------------------------------- regression and reproducibility


def test_table3_matches_the_committed_reference(default):
    reference = pd.read_csv(REFERENCE, index_col="joint")
    table = default.table3()
    assert list(table.columns) == list(reference.columns)
    assert list(table.index) == list(reference.index)
    np.testing.assert_allclose(table.to_numpy(), reference.to_numpy(), rtol=RTOL, atol=ATOL)


def test_rerun_with_the_same_seed_writes_byte_identical_files(default, tmp_path):
    from kincal.plotting.experiments import figure23, figure24

    again = _run()
    for folder, result in (("a", default), ("b", again)):
        write_outputs(result, tmp_path / folder, figures={"figure23": figure23(result), "figure24": figure24(result)})
    for name in ("table3.csv", "summary.csv", "estimates.csv", "metrics.json", "figure23.png", "figure24.png",
                 "figure23.svg", "figure24.svg"):
        assert (tmp_path / "a" / name).read_bytes() == (tmp_path / "b" / name).read_bytes(), name
    import matplotlib.pyplot as plt

    plt.close("all")


def test_default_campaign_is_the_canonical_one(default):
    canonical = ROOT / "data" / "campaigns" / "rs10n-memoir"
    for group, data in (("identification", default.identification), ("validation", default.validation)):
        stored = read_dataset(canonical / f"{group}.csv")
        np.testing.assert_allclose(data.joints, stored.joints, rtol=0, atol=1e-12)  # deg in the file
        np.testing.assert_allclose(data.positions, stored.positions, rtol=0, atol=1e-9)


# ---------------------------------------------------------------- the numbers themselves


def test_table3_layout_truth_and_published_columns(default):
    table = default.table3()
    assert list(table.index) == [1, 2, 3, 4, 5, 6]
    stems = ["dalpha_rad", "da_mm", "dd_mm", "dtheta_rad"]
    expected = [f"{p}_{s}" for p in ("ekf", "ekfpf", "truth", "published_ekf", "published_ekfpf") for s in stems]
    assert list(table.columns) == expected
    published = published_table3()
    for s in stems:
        np.testing.assert_array_equal(table[f"published_ekf_{s}"], published[f"ekf_{s}"])
        np.testing.assert_array_equal(table[f"published_ekfpf_{s}"], published[f"ekf_pf_{s}"])
        # truth = memoir preset = the published EKF+PF column
        np.testing.assert_array_equal(table[f"truth_{s}"], published[f"ekf_pf_{s}"])
    # row i holds alpha_{i-1}, a_{i-1}, d_i, theta_i of the EKF estimate
    est = default.results["ekf-memoir"].as_dict()
    assert table.loc[3, "ekf_dalpha_rad"] == est["alpha2"] and table.loc[3, "ekf_dd_mm"] == est["d3"]
    assert table.loc[6, "ekf_da_mm"] == est["a5"] and table.loc[6, "ekf_dtheta_rad"] == est["theta6"]
    rendered = default.rendered_table3()
    assert rendered.shape == table.shape
    assert np.allclose(rendered.to_numpy(), table.round(4).to_numpy())


def test_truth_is_the_memoir_preset(default):
    np.testing.assert_array_equal(default.truth, default.robot.deviations_from_dict(memoir_deviations(default.robot)))


def _check_within_uncertainty(result, label):
    err = result.identifiable_error(label)
    assert err["z"] is not None, f"{label} reports no covariance"
    assert err["rank"] == 23  # 24 parameters, d2 - d3 only weakly identifiable at the true arm
    assert err["max_abs_z"] < 4.0, (label, np.round(err["z"], 2))
    # jointly: Mahalanobis distance below the 99.9 % point of chi2(r)
    assert err["chi2"] < chi2.ppf(0.999, err["rank"]), (label, err["chi2"])


def test_best_method_is_within_its_stated_uncertainty_of_the_truth(default):
    best = default.best_method()
    assert best not in ("ekf-memoir", "ekf+pf")
    _check_within_uncertainty(default, best)
    # and it is a real calibration: validation error at the noise floor's order
    assert default.validation_rms(best) < 2 * default.floor["validation_rms_vs_truth"]


@pytest.mark.parametrize("seed", [3, 11, 2024])
def test_least_squares_within_uncertainty_at_other_seeds(seed):
    result = _run(seed=seed, methods=["lm"])
    assert result.best_method() == "lm"
    _check_within_uncertainty(result, "lm")


def test_identifiability_and_conclusions_follow_the_numbers(default):
    c = default.conclusions()
    assert c["null_directions"] == ["d2 - d3"] and c["rank_nominal"] == 23
    assert c["theta6_visible"]
    truth = dict(zip(default.names, default.truth))
    assert c["d2_plus_d3_truth"] == pytest.approx(truth["d2"] + truth["d3"])
    assert c["claim_holds"] == (c["ekfpf_rms_mm"] < 0.95 * c["ekf_rms_mm"])
    assert c["ekfpf_over_ekf"] == pytest.approx(c["ekfpf_rms_mm"] / c["ekf_rms_mm"])
    assert c["best_rms_mm"] == min(default.validation_rms(k) for k in default.results)
    # the memoir's unit-mixing prior: sigma0 = 0.01 (mm and rad)
    assert c["p0_sigma"] == pytest.approx(0.01)
    assert c["truth_mm_in_prior_sigma"] == pytest.approx(np.abs(default.truth[6:18]).max() / 0.01)


def test_theta6_unidentifiable_with_the_smr_on_the_joint6_axis():
    result = _run(smr_offset_mm=[0.0, 0.0, 50.0], methods=["lm"], n_identification=30, n_validation=10)
    c = result.conclusions()
    assert not c["theta6_visible"]
    assert "theta6" in c["null_directions"]


def test_linearisation_error_matches_the_model():
    result = _run(methods=[], n_identification=12, n_validation=3)
    from kincal.model.error_model import CalibrationModel

    model = CalibrationModel(result.robot, result.identification.joints)
    direct = np.linalg.norm(model.errors(result.truth) - model.jacobian() @ result.truth, axis=-1)
    np.testing.assert_allclose(result.linearisation["per_pose"], direct)


def test_summary_and_noise_floor(default):
    s = default.summary()
    assert list(s.index) == ["before", *default.results, "noise floor"]
    for group in ("identification", "validation"):
        for ref in ("", "truth_"):
            assert (s[f"{group}_{ref}mean_mm"].drop("noise floor") <= s[f"{group}_{ref}rms_mm"].drop("noise floor") + 1e-12).all()
            assert (s[f"{group}_{ref}rms_mm"].drop("noise floor") <= s[f"{group}_{ref}max_mm"].drop("noise floor") + 1e-12).all()
    # Gaussian 0.01 mm, 24 directions over 100 poses: floor^2 ~ sigma^2 r / M against the truth
    assert default.floor["identification_rms_vs_truth"] == pytest.approx(0.01 * np.sqrt(24 / 100), rel=1e-6)
    m = json.loads(json.dumps(default.metrics()))
    assert m["config"] == check_parameters(**DEFAULTS)
    assert set(m["methods"]) == set(default.results)


def test_student_t_noise_floor_uses_its_variance():
    result = _run(noise="student-t:0.01:3", methods=[], n_identification=20, n_validation=5)
    gaussian = _run(noise="gaussian:0.01", methods=[], n_identification=20, n_validation=5)
    ratio = result.floor["validation_rms_vs_truth"] / gaussian.floor["validation_rms_vs_truth"]
    assert ratio == pytest.approx(np.sqrt(3.0), rel=1e-9)  # std of t(3) = scale * sqrt(3)
    infinite = _run(noise="student-t:0.01:2", methods=[], n_identification=20, n_validation=5)
    assert np.isnan(infinite.floor["validation_rms_vs_truth"])


# ---------------------------------------------------------------- parameters


def test_defaults_pass_and_are_normalised():
    out = check_parameters(**DEFAULTS)
    assert out["smr_offset_mm"] == [30.0, 20.0, 50.0] and out["noise"] == "gaussian:0.01"
    assert check_parameters(seed=7.0, n_identification=8.0)["seed"] == 7


@pytest.mark.parametrize(
    ("name", "value", "match"),
    [
        ("noise", "bogus:0.01", "noise"),
        ("noise", "gaussian:-1", "noise"),
        ("noise", 0.01, "noise must be a spec string"),
        ("n_identification", -5, "n_identification must be at least 8"),
        ("n_identification", 0, "n_identification must be at least 8"),
        ("n_identification", 7, "n_identification must be at least 8"),
        ("n_identification", 10.5, "n_identification must be an integer"),
        ("n_validation", 0, "n_validation must be at least 1"),
        ("n_particles", -1, "n_particles"),
        ("smc_particles", 0, "smc_particles"),
        ("seed", -1, "seed"),
        ("seed", True, "seed must be an integer"),
        ("truth", "perfect", "truth must be one of memoir, realistic, none"),
        ("methods", ["ekf", "kalman9000"], "methods: unknown method 'kalman9000'"),
        ("methods", ["lm", "lm"], "methods: repeated lm"),
        ("methods", ["ekf+pf"], "memoir's pipeline"),
        ("methods", "lm", "methods must be a list"),
        ("particle_method", "bootstrap", "particle_method must be one of pf-memoir, smc"),
        ("smr_offset_mm", [30, 20], "smr_offset_mm must be 3 finite numbers"),
        ("smr_offset_mm", [30, 20, float("nan")], "smr_offset_mm must be 3 finite numbers"),
        ("smr_offset_mm", ["a", 1, 2], "smr_offset_mm must be 3 numbers"),
        ("smr_offset_mm", "30,20,50", "smr_offset_mm must be 3"),
        ("smr_offset_mm", [30000.0, 0.0, 0.0], "smr_offset_mm is 30000 mm"),
        ("ekf_p0", 0.0, "ekf_p0 must be positive"),
        ("ekf_q", -1e-4, "ekf_q must be non-negative"),
        ("ekf_r", float("inf"), "ekf_r must be positive"),
    ],
)
def test_validator_names_the_parameter(name, value, match):
    with pytest.raises(ValueError, match=match.replace("+", r"\+").replace("(", r"\(")):
        check_parameters(**{**DEFAULTS, name: value})


def test_run_experiment_rejects_unknown_parameters_before_computing():
    with pytest.raises(TypeError, match="unknown parameter.*n_poses"):
        run_experiment(n_poses=10)
    with pytest.raises(ValueError, match="noise"):
        run_experiment(noise="cauchy:1")


def test_notebook_declares_the_parameters_and_the_validator():
    nb = json.loads(NOTEBOOK.read_text(encoding="utf-8"))
    # the bounds of kincal.pipeline.parameters, then check_parameters
    assert nb["metadata"]["kincal"] == {"validator": "kincal.pipeline.parameters:rs10n_experiments"}
    first = nb["cells"][0]
    assert "parameters" in first["metadata"].get("tags", [])
    tree = ast.parse("".join(first["source"]))
    values = {node.targets[0].id: ast.literal_eval(node.value) for node in tree.body}
    assert values.pop("output_dir").startswith("../runs/")
    assert values == DEFAULTS


# ---------------------------------------------------------------- output folders


def test_output_dir_policy(default, tmp_path):
    assert check_output_dir(tmp_path / "new", default.config) == tmp_path / "new"
    (tmp_path / "other").mkdir()
    (tmp_path / "other" / "notes.txt").write_text("unrelated")
    check_output_dir(tmp_path / "other", default.config)  # no result in it: accepted
    write_outputs(default, tmp_path / "done")
    check_output_dir(tmp_path / "done", default.config)  # same parameters: regenerated identically
    with pytest.raises(FileExistsError, match="other parameters.*never overwrites"):
        check_output_dir(tmp_path / "done", {**default.config, "seed": 1})
    with pytest.raises(FileExistsError, match="already holds a result"):
        check_output_dir(tmp_path / "done", None)
    (tmp_path / "stale").mkdir()
    (tmp_path / "stale" / "table3.csv").write_text("x")
    with pytest.raises(FileExistsError, match="parameters are unknown"):
        check_output_dir(tmp_path / "stale", default.config)
    (tmp_path / "afile").write_text("x")
    with pytest.raises(FileExistsError, match="is a file"):
        check_output_dir(tmp_path / "afile", default.config)


def test_write_outputs_is_all_or_nothing(default, tmp_path):
    class Broken:
        def savefig(self, *args, **kwargs):
            raise RuntimeError("disk full")

    with pytest.raises(RuntimeError, match="disk full"):
        write_outputs(default, tmp_path / "out", figures={"figure23": Broken()})
    assert list((tmp_path / "out").iterdir()) == []  # no file, no staging folder
    written = write_outputs(default, tmp_path / "out")
    assert sorted(p.name for p in written) == sorted(OUTPUT_FILES)


# ---------------------------------------------------------------- figures


def test_figures_have_the_memoir_layout(default):
    import matplotlib.pyplot as plt

    from kincal.plotting.experiments import figure23, figure24, plot_deviation_histories

    fig = figure23(default)
    axes = fig.get_axes()
    assert len(axes) == 4 and [a.get_title() for a in axes] == ["Δα [rad]", "Δa [mm]", "Δd [mm]", "Δθ [rad]"]
    # per panel: 6 joints x (EKF, PF, truth) lines + the EKF/PF separator
    assert all(len(a.get_lines()) == 6 * 3 + 1 for a in axes)
    fig = figure24(default)  # the memoir's one panel: the measured positions, before, EKF, EKF+PF
    (ax,) = fig.get_axes()
    assert [line.get_label().split(" (")[0] for line in ax.get_lines()][:3] == ["before", MEMOIR_EKF, MEMOIR_EKF_PF]
    assert len(ax.get_lines()[0].get_xdata()) == default.config["n_identification"]
    with pytest.raises(ValueError, match="histories"):
        plot_deviation_histories(np.zeros((3, 24)), np.zeros((3, 23)), np.zeros(24), default.names)
    plt.close("all")


# ---------------------------------------------------------------- pipeline and CLI


@pytest.mark.parametrize(
    ("parameters", "match"),
    [
        ({"noise": "bogus:0.01"}, "noise"),
        ({"n_identification": -3}, "n_identification"),
        ({"methods": ["ekf", "magic"]}, "unknown method 'magic'"),
        ({"smr_offset_mm": [1.0, 2.0]}, "smr_offset_mm"),
    ],
)
def test_pipeline_refuses_invalid_parameters_before_running(tmp_path, parameters, match):
    from kincal.pipeline.plan import PipelineError
    from kincal.pipeline.run import reproduce

    out = tmp_path / "run"
    with pytest.raises(PipelineError, match=match):
        reproduce(out, only=["04_rs10n_experiments"], extra_parameters={"04_rs10n_experiments": parameters},
                  book=False)
    assert list(tmp_path.iterdir()) == []  # no run, .partial or .failed folder


def test_student_t_run_is_planned_and_valid():
    from kincal.pipeline.parameters import check_run
    from kincal.pipeline.plan import planned_runs

    runs = {r.name: r for r in planned_runs()}
    run = runs["04_rs10n_experiments_student_t"]
    assert run.notebook == NOTEBOOK and run.parameters == {"noise": "student-t:0.01:3"}
    assert check_run(run)["noise"] == "student-t:0.01:3"


def test_cli_run_notebook_fails_cleanly(tmp_path, capsys):
    from kincal.cli import main

    out = tmp_path / "laplace"
    code = main(["run-notebook", "04_rs10n_experiments", "-p", "seed", "7", "-p", "noise", "laplace:-1",
                 "--out", str(out)])
    assert code != 0
    err = capsys.readouterr().err
    assert "noise" in err and "04_rs10n_experiments" in err
    assert list(tmp_path.iterdir()) == []
    code = main(["run-notebook", "04_rs10n_experiments", "-p", "n_validation", "-1", "--out", str(out)])
    assert code != 0 and "n_validation must be at least 1" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []


# ---------------------------------------------------------------- wording: named thresholds


def test_every_threshold_is_listed_and_documented():
    import inspect

    from kincal.experiments import wording

    listed = {name: value for name, value, _, _ in wording.THRESHOLDS}
    constants = {n: getattr(wording, n) for n in wording.__all__ if n.isupper() and isinstance(getattr(wording, n), float)}
    assert listed == constants
    source = inspect.getsource(wording)
    for name in listed:  # a "#:" comment (what it means, why that value) right above each definition
        assert "#: " in source.split(f"\n{name} = ")[0].rsplit("\n\n", 1)[-1], name
    table = wording.thresholds_table()
    assert list(table["constant"]) == list(listed) and list(table["value"]) == list(listed.values())
    assert table["meaning"].str.len().min() > 20 and table["why"].str.len().min() > 20


def test_the_verdicts_follow_the_named_thresholds(default, monkeypatch):
    from kincal.experiments import wording

    c = default.conclusions()
    ratio = c["ekfpf_over_ekf"]
    monkeypatch.setattr(wording, "CLAIM_IMPROVES_RATIO", ratio * 1.01)
    monkeypatch.setattr(wording, "CLAIM_WORSE_RATIO", ratio * 1.02)
    assert default.conclusions()["claim_verdict"].startswith("holds")
    monkeypatch.setattr(wording, "CLAIM_IMPROVES_RATIO", ratio * 0.5)
    monkeypatch.setattr(wording, "CLAIM_WORSE_RATIO", ratio * 0.9)
    assert default.conclusions()["claim_verdict"].startswith("fails")
    monkeypatch.setattr(wording, "Z_WITHIN", 0.0)
    assert not default.conclusions()["best_within_4sigma"]


def test_page_values_name_the_canonical_campaign():
    from kincal.experiments.wording import PAGE_TITLE, page_values

    canonical = page_values(check_parameters(**DEFAULTS))
    assert canonical["page_title"] == PAGE_TITLE and "rs10n-memoir" in canonical["canonical_text"]
    assert canonical["smr_text"] == "(30, 20, 50)" and canonical["noise_spec"] == "`gaussian:0.01`"
    other = page_values(check_parameters(**{**DEFAULTS, "seed": 7, "noise": "laplace:0.01"}))
    assert other["canonical_text"] == "" and other["page_title"].endswith("with laplace:0.01 noise")
