"""Wrong results never pass silently: each alarm fires where it should, and not on a good calibration.

Issue 14 item 4 and issue 15 items 5, 6, 7, 12.  Each case builds the
situation that should trip one self-check of :mod:`kincal.calibration.alarms`,
runs it as a user would (``kincal calibrate`` from a scratch folder, or
:func:`kincal.calibration.calibrate`) and checks the alarm in the console
summary, ``result.json`` and ``report.md``, and exit code 3 with ``--strict``.
"""

from __future__ import annotations

import dataclasses
import json
import shutil
import warnings
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from kincal.calibration import alarms as A
from kincal.calibration import calibrate
from kincal.calibration.base import CalibrationResult
from kincal.calibration.diagnostics import Diagnostics
from kincal.cli import main
from kincal.cli.arguments import EXIT_ALARM
from kincal.formats.robots import load_robot
from kincal.simulation import simulate_campaign

from _scratch import EXAMPLES, work  # noqa: F401  (work: the fixture)
EXAMPLE = ["ur5.toml", "identification.csv", "--validate", "validation.csv"]


def run(capsys, argv, *, strict=True):
    """Run ``kincal calibrate``; returns (exit code, stdout, result.json, report.md)."""
    out = Path("out")
    if out.exists():
        shutil.rmtree(out)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        rc = main(["calibrate", *argv, "--out", "out", "-q", "--no-figures"] + (["--strict"] if strict else []))
    captured = capsys.readouterr()
    assert "Traceback" not in captured.out + captured.err
    document = json.loads((out / "result.json").read_text())
    report = (out / "report.md").read_text()
    return rc, captured.out, document, report


def codes(document) -> list[str]:
    return [a["code"] for a in document["alarms"]]


def assert_flagged(rc, stdout, document, report, code):
    assert rc == EXIT_ALARM
    assert code in codes(document)
    assert f"ALARM [{code}]" in stdout
    assert f"**{code}**" in report
    for alarm in document["alarms"]:
        assert set(alarm) == {"code", "message", "value", "threshold"} and alarm["message"]


# --- a good calibration raises nothing -----------------------------------------------------------


@pytest.mark.parametrize("method, options", [("lm", []), ("lse", []), ("ekf", []), ("iekf", []), ("ukf", [])])
def test_no_alarm_on_a_good_calibration(capsys, work, method, options):
    rc, stdout, document, report = run(capsys, EXAMPLE + ["--method", method] + options)
    assert rc == 0, stdout
    assert document["alarms"] == [] and document["diagnostics"]["warnings"] == []
    assert "checks: no alarm" in stdout
    assert "## Alarms\n\nNone" in report
    noise = document["noise"]
    assert noise["source"] == "default" and noise["assumed_std_mm"] == pytest.approx(0.01)
    assert 0.5 < noise["estimated_std_mm"] / 0.01 < 1.5  # the example was simulated at 0.01 mm


# --- each alarm, in a case built to trip it ------------------------------------------------------


def test_degenerate_measurements_all_zero(capsys, work):
    frame = pd.read_csv("identification.csv")
    frame[["x_mm", "y_mm", "z_mm"]] = 0.0
    frame.drop(columns=["x_true_mm", "y_true_mm", "z_true_mm"]).to_csv("zeros.csv", index=False)
    rc, stdout, document, report = run(capsys, ["ur5", "zeros.csv"])
    assert_flagged(rc, stdout, document, report, "degenerate-measurements")
    assert "noise-mismatch" in codes(document)  # fitted far below the noise: 0.0000 mm is not a success


def test_gross_outlier_stops_lm_at_its_evaluation_limit(capsys, work):
    frame = pd.read_csv("identification.csv").drop(columns=["x_true_mm", "y_true_mm", "z_true_mm"])
    frame.loc[3, "x_mm"] += 98_000.0  # 98 m: inside the reader's 100 m bound
    frame.to_csv("outlier.csv", index=False)
    rc, stdout, document, report = run(capsys, ["ur5", "outlier.csv"])
    assert_flagged(rc, stdout, document, report, "not-converged")
    assert document["diagnostics"]["convergence"]["converged"] is False


def test_memoir_particle_filter_collapses_at_tiny_noise(capsys, work, tmp_path):
    ident, valid = simulate_campaign("ur5", truth="realistic", n_identification=60, n_validation=30,
                                     noise="gaussian:1e-6", rng=3)
    from kincal.formats.dataset import write_dataset

    write_dataset(ident, "i6.csv")
    write_dataset(valid, "v6.csv")
    for method in ("pf-memoir", "ekf+pf"):
        rc, stdout, document, report = run(capsys, ["ur5", "i6.csv", "--validate", "v6.csv", "--identify", "dh",
                                                    "--method", method, "-o", "measurement_std=1e-6"])
        assert_flagged(rc, stdout, document, report, "particle-collapse")
        assert "worse-than-start" in codes(document)


def test_memoir_ekf_worse_than_its_start(capsys, work):
    rc, stdout, document, report = run(capsys, EXAMPLE + ["--method", "ekf-memoir"])
    assert_flagged(rc, stdout, document, report, "worse-than-start")
    errors = document["position_errors_mm"]["identification"]
    assert errors["calibrated"]["measured"]["rms"] > errors["registered"]["measured"]["rms"]
    # without --strict the same run exits 0 but still says so
    rc, stdout, document, _ = run(capsys, EXAMPLE + ["--method", "ekf-memoir"], strict=False)
    assert rc == 0 and "ALARM [worse-than-start]" in stdout


def test_noise_mismatch_and_the_estimated_noise(capsys, work):
    ident, valid = simulate_campaign("ur5", truth="realistic", n_identification=60, n_validation=30,
                                     noise="gaussian:0.1", rng=4)
    from kincal.formats.dataset import write_dataset

    write_dataset(ident, "i.csv")
    write_dataset(valid, "v.csv")
    # A filter weighs the data with the σ it is given: 10x the noise assumed is an alarm with the σ to use.
    rc, stdout, document, report = run(capsys, ["ur5", "i.csv", "--validate", "v.csv", "--identify", "dh",
                                                "--method", "ekf"])
    assert_flagged(rc, stdout, document, report, "noise-mismatch")
    assert "measurement_std=0.1" in stdout
    assert "the identified geometry stands" in stdout  # an alarm on the uncertainties, not on the geometry
    # Least squares scales its covariance by the residual variance (issue 26): the σ is estimated and reported,
    # with that consequence, and is no alarm; the noise floor is at the estimated level.
    rc, stdout, document, report = run(capsys, ["ur5", "i.csv", "--validate", "v.csv", "--identify", "dh"])
    assert rc == 0 and "noise-mismatch" not in codes(document), stdout
    assert document["noise"]["estimated_std_mm"] == pytest.approx(0.1, rel=0.2)
    assert document["noise_floor"]["measurement_std_mm"] == document["noise"]["estimated_std_mm"]
    assert "Assumed σ 0.01 mm" in report and "scales its covariance by the residual variance" in report
    assert "the covariance is scaled to the estimate" in stdout
    rc, stdout, document, _ = run(capsys, ["ur5", "i.csv", "--validate", "v.csv", "--identify", "dh",
                                           "-o", "measurement_std=0.1"])
    assert rc == 0 and document["alarms"] == []


@pytest.mark.parametrize("options", [["passes=2"], ["initialisation=reference", "max_steps=3"]])
def test_not_converged_filters(capsys, work, options):
    """IEKF stopped after two passes; SMC from the prior stopped before λ = 1 (the Laplace start
    reaches λ = 1 in one step, so the prior start is what can run out of steps)."""
    method = "iekf" if options[0].startswith("passes") else "smc"
    rc, stdout, document, report = run(capsys, EXAMPLE + ["--method", method]
                                       + [arg for option in options for arg in ("-o", option)])
    assert_flagged(rc, stdout, document, report, "not-converged")


def test_unidentified_direction_kept_by_a_kalman_filter():
    """Issue 15 item 12: EKF/UKF with the structural d2 - d3 direction left in the vector."""
    ident, _ = simulate_campaign("rs10n", truth="memoir", n_identification=300, n_validation=1, rng=11)
    full = calibrate("rs10n", ident, "ukf")
    alarm = next(a for a in full.alarms if a.code == "unidentified-direction")
    assert "d2 - d3" in alarm.message
    assert full.summary()["alarms"][0]["code"] in A.alarm_codes(full.alarms)
    selected = calibrate("rs10n", ident, "ukf", mask=[n for n in full.names if n != "d3"])
    assert "unidentified-direction" not in A.alarm_codes(selected.alarms)


def _crafted(std=None, estimate=None):
    """A good lm result on a UR5 campaign (DH and SMR, identifiable set), with its covariance or estimate replaced."""
    from kincal.calibration.base import Problem
    from kincal.calibration.selection import select_parameters
    from kincal.model.error_model import CalibrationModel

    data, _ = simulate_campaign("ur5", truth="realistic", n_identification=40, n_validation=1, rng=5)
    model = CalibrationModel(load_robot("ur5"), data.joints, identify=("dh", "smr"))
    tiers = [list(range(model.n_params)[model.slices[g]]) for g in ("smr", "dh")]  # SMR first, as kincal calibrate
    mask = select_parameters(model.jacobian(), model.names, tiers=tiers).selected
    good = calibrate("ur5", data, "lm", identify=("dh", "smr"), mask=mask)
    problem = Problem(model=model, measured=data.positions, mask=good.mask, rng=np.random.default_rng(0))
    covariance = good.covariance if std is None else np.diag(std**2)
    result = CalibrationResult(method="lm", names=good.names, units=good.units,
                               estimate=good.estimate if estimate is None else estimate, covariance=covariance,
                               mask=good.mask, diagnostics=good.diagnostics)
    return problem, good, result


def test_absurd_uncertainty_of_the_smr_offset():
    """The UR5 case of issue 14: SMR z with σ 952 mm."""
    problem, good, _ = _crafted()
    assert A.result_alarms(problem, good, noise_std=np.full(3, 0.01)) == []
    std = good.std.copy()
    name = next(n for n, m in zip(good.names, good.mask) if m and n.startswith("smr_"))
    std[good.names.index(name)] = 952.0
    _, _, bad = _crafted(std=std)
    found = [a for a in A.result_alarms(problem, bad, noise_std=np.full(3, 0.01)) if a.code == "absurd-uncertainty"]
    assert found and f"{name} σ 952 mm" in found[0].message


def test_absurd_geometry_and_ill_conditioning():
    """Joint 5 α −152° and a5 −114 mm (issue 14): deviations no manufacturing error makes."""
    problem, good, _ = _crafted()
    estimate = good.estimate.copy()
    estimate[good.names.index("alpha4")] = np.radians(-152.0 - 90.0)
    estimate[good.names.index("a4")] = -114.0
    _, _, bad = _crafted(estimate=estimate)
    from kincal.calibration.finish import identifiability_diagnostics

    bad.diagnostics = dataclasses.replace(
        bad.diagnostics, identifiability_at_estimate=identifiability_diagnostics(problem, problem.model.jacobian(estimate)))
    found = A.alarm_codes(A.result_alarms(problem, bad, noise_std=np.full(3, 0.01)))
    assert "absurd-geometry" in found and "worse-than-start" in found


def test_ill_conditioned_estimate():
    """An estimate where two axes become parallel: the condition number explodes."""
    problem, good, _ = _crafted()
    ident = good.diagnostics.identifiability
    at_start = ident.condition_number

    def at_estimate(condition_number):
        return Diagnostics(identifiability=ident,
                           identifiability_at_estimate=dataclasses.replace(ident, condition_number=condition_number))

    result = CalibrationResult(method="x", names=good.names, units=good.units, estimate=good.estimate,
                               covariance=good.covariance, mask=good.mask, diagnostics=at_estimate(500 * at_start))
    found = [a for a in A.result_alarms(problem, result, noise_std=None) if a.code == "ill-conditioned"]
    assert found and found[0].value == pytest.approx(500)
    result.diagnostics = at_estimate(1.05 * at_start)
    assert "ill-conditioned" not in A.alarm_codes(A.result_alarms(problem, result, noise_std=None))


# --- the SMR offset on the command line, and "before" both ways -------------------------------------


def test_smr_option_and_before_as_given(capsys, work):
    rc, stdout, document, report = run(capsys, EXAMPLE + ["--smr", "40,0,60"])
    assert rc == 0
    assert document["inputs"]["smr"] == [40.0, 0.0, 60.0]
    assert "mm as given" in stdout and "after registration" in stdout
    assert "Before, as given" in report
    given = document["position_errors_mm"]["validation"]["nominal"]["measured"]["rms"]
    registered = document["position_errors_mm"]["validation"]["registered"]["measured"]["rms"]
    assert f"{given:.4f} mm as given" in stdout and f"{registered:.4f} mm after registration" in stdout
    rc, _, other, _ = run(capsys, EXAMPLE + ["--smr", "0,0,100"])
    assert rc == 0 and other["smr"]["nominal_mm"] == [0.0, 0.0, 100.0]
    assert Path("ur5.toml").read_text() == (EXAMPLES / "ur5.toml").read_text()


def test_per_point_uncertainties_are_used():
    """measurement_std per point: a point declared 100 times noisier barely moves the estimate."""
    data, _ = simulate_campaign("ur5", truth="realistic", n_identification=40, n_validation=1, rng=6)
    positions = data.positions.copy()
    positions[7] += [5.0, -5.0, 5.0]  # a bad point
    bad = data.replace(positions=positions)
    std = np.full((40, 3), 0.01)
    std[7] = 1000.0
    clean = calibrate("ur5", data, "lm", identify=("dh",))
    for method in ("lm", "ekf", "ekf-memoir"):
        options = {}
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            reference = calibrate("ur5", data, method, identify=("dh",), mask=clean.mask, **options)
            weighted = calibrate("ur5", bad, method, identify=("dh",), mask=clean.mask, measurement_std=std, **options)
            plain = calibrate("ur5", bad, method, identify=("dh",), mask=clean.mask, **options)
        assert weighted.diagnostics.measurement_noise.per_point is True
        shift = np.linalg.norm(weighted.estimate - reference.estimate)
        assert shift < 0.5 * np.linalg.norm(plain.estimate - reference.estimate), method


def test_particle_likelihood_with_per_point_noise_is_the_product_of_gaussians():
    """The particle methods' target with per-point σ against scipy's multivariate normal, point by point."""
    from scipy.stats import multivariate_normal

    from kincal.calibration.base import Problem
    from kincal.calibration.particle import CalibrationTarget
    from kincal.calibration.spec import measurement_noise
    from kincal.model.error_model import CalibrationModel

    data, _ = simulate_campaign("ur5", truth="realistic", n_identification=12, n_validation=1, rng=8)
    model = CalibrationModel(load_robot("ur5"), data.joints)
    problem = Problem(model=model, measured=data.positions, mask=np.ones(model.n_params, bool),
                      rng=np.random.default_rng(0))
    rng = np.random.default_rng(1)
    std = rng.uniform(0.005, 0.05, (12, 3))
    target = CalibrationTarget.from_noise(problem, measurement_noise(problem, std), "gaussian", 4.0, 0.05, 100.0)
    cloud = rng.normal(0.0, 1e-3, (5, model.n_params))
    predicted = model.positions(cloud)  # (5, 12, 3)
    expected = np.array([[multivariate_normal(predicted[i, k], np.diag(std[k] ** 2)).logpdf(data.positions[k])
                          for k in range(12)] for i in range(5)])
    assert np.allclose(target.log_likelihood(cloud), expected.sum(axis=1), rtol=1e-10)
    for k in (0, 5, 11):
        assert np.allclose(target.log_likelihood_at(k, cloud), expected[:, k], rtol=1e-10)


def test_strict_exit_code_from_another_folder(tmp_path):
    """The real process: relative paths from a scratch folder, exit 3 under --strict, one-line alarms, no traceback."""
    import subprocess
    import sys

    shutil.copytree(EXAMPLES / "ur5-tracker", tmp_path / "data")
    shutil.copy(EXAMPLES / "ur5.toml", tmp_path / "data" / "ur5.toml")
    command = [sys.executable, "-m", "kincal", "calibrate", "data/ur5.toml", "data/identification.csv",
               "--method", "ekf-memoir", "--out", "result", "-q", "--no-figures"]
    done = subprocess.run(command + ["--strict"], cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert done.returncode == EXIT_ALARM, done.stderr
    assert "ALARM [worse-than-start]" in done.stdout and "Traceback" not in done.stderr
    assert "--strict" in done.stderr and (tmp_path / "result" / "report.md").exists()
    done = subprocess.run(command[:-4] + ["--method", "lm", "--out", "good", "--strict", "-q"], cwd=tmp_path,
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0 and "checks: no alarm" in done.stdout, done.stdout + done.stderr
