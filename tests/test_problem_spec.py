"""One problem specification for every identification method (kincal.calibration.spec)."""

import json
import warnings

import numpy as np
import pytest

from kincal.calibration import (DEFAULT_PRIOR_STD, MEMOIR, IdentificationSpec, available_methods, calibrate,
                                method_function)
from kincal.calibration.base import extra_options, method_options, uses_field
from kincal.calibration.spec import SPEC_FIELDS
from kincal.cli import main
from kincal.formats.dataset import write_dataset
from kincal.formats.robots import rs10n
from kincal.simulation import simulate_campaign

#: The registered methods of kincal itself (other tests register their own).
BUILT_IN = [m for m in available_methods() if method_function(m).__module__.startswith("kincal.")]

#: The positions methods: full-pose adds the probe's tool angles to the parameters and has its own
#: diagnostics (tests/test_full_pose.py, tests/test_diagnostics.py).
POSITIONS = [m for m in BUILT_IN if m != "full-pose"]

#: Small options so every method runs in about a second.
SMALL = {"pf-memoir": {"n_particles": 200}, "smc": {"n_particles": 100, "max_moves": 5},
         "ekf+pf": {"n_particles": 200}, "iekf": {"passes": 2}}


@pytest.fixture(scope="module")
def problem():
    robot = rs10n()
    ident, valid = simulate_campaign(robot, truth="realistic", n_identification=15, n_validation=5,
                                     noise="gaussian:0.01", rng=4)
    return robot, ident, valid


def run(robot, ident, method, **options):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # pf-memoir's collapse warning
        return calibrate(robot, ident, method, rng=1, **{**SMALL.get(method, {}), **options})


SPEC = IdentificationSpec(measurement_std=0.01, prior_std={"mm": 2.0, "rad": 0.05}, start=np.zeros(24))


@pytest.mark.parametrize("method", POSITIONS)
def test_every_method_runs_the_same_spec_and_returns_the_common_fields(problem, method):
    robot, ident, _ = problem
    res = run(robot, ident, method, spec=SPEC)
    p = robot.n_parameters
    assert res.names == robot.parameter_names and res.units == robot.parameter_units
    assert res.estimate.shape == (p,) and np.all(np.isfinite(res.estimate))
    assert res.mask.shape == (p,) and res.mask.all()
    if res.covariance is not None:
        assert res.covariance.shape == (p, p)
        scale = np.abs(res.covariance).max()
        np.testing.assert_allclose(res.covariance, res.covariance.T, rtol=0, atol=1e-12 * scale)
        assert np.linalg.eigvalsh(0.5 * (res.covariance + res.covariance.T)).min() >= -1e-9 * scale
    assert "estimate" in res.history and res.history["estimate"].shape[-1] == p
    for key in ("identifiability", "identifiability_at_estimate", "measurement_noise", "warnings"):
        assert key in res.diagnostics.as_dict(), key
    assert isinstance(res.alarms, list)
    # the spec is recorded: what the method used under its name, what it did not in not_used
    not_used = res.options["not_used"]
    for field in SPEC.options():
        assert (field in not_used) != uses_field(method, field) or method == "ekf+pf", (method, field)
    json.dumps(res.summary())


def test_which_method_uses_which_field_comes_from_its_declaration():
    assert len(BUILT_IN) == 10
    starts = {m for m in BUILT_IN if uses_field(m, "start")}
    assert starts == {"ekf", "iekf", "ukf", "lm", "pf-memoir", "smc"}
    priors = {m for m in BUILT_IN if uses_field(m, "prior_std")}
    assert priors == {"ekf", "iekf", "ukf", "ekf-memoir", "pf-memoir", "smc", "ekf+pf"}
    assert not uses_field("smc", "process_std") and uses_field("pf-memoir", "process_std")
    for method in BUILT_IN:
        assert not set(extra_options(method)) & set(SPEC_FIELDS)
        assert uses_field(method, "measurement_std")
    assert "n_particles" in extra_options("smc") and "kappa" in extra_options("ukf") and "loss" in extra_options("lm")


def test_a_field_the_method_cannot_use_is_recorded_not_refused(problem):
    robot, ident, _ = problem
    lm = run(robot, ident, "lm", prior_std=0.5, process_std=0.01)
    assert set(lm.options["not_used"]) == {"prior_std", "process_std"}
    assert "no prior" in lm.options["not_used"]["prior_std"]
    np.testing.assert_array_equal(lm.estimate, run(robot, ident, "lm").estimate)
    lse = run(robot, ident, "lse", start=np.zeros(24))
    assert "nominal" in lse.options["not_used"]["start"]
    # a static method given a zero process noise: nothing to report
    assert run(robot, ident, "smc", process_std=0.0).options["not_used"] == {}
    assert "process_std" in run(robot, ident, "smc", process_std=0.01).options["not_used"]


def test_the_spec_and_the_same_keyword_options_give_the_same_estimate(problem):
    robot, ident, _ = problem
    for method in ("ekf", "smc", "lm"):
        a = run(robot, ident, method, spec=SPEC)
        b = run(robot, ident, method, **SPEC.options())
        np.testing.assert_array_equal(a.estimate, b.estimate)
    with pytest.raises(ValueError, match="prior_std given both in spec and as an option"):
        calibrate(robot, ident, "ekf", spec=SPEC, prior_std=1.0)


def test_one_default_prior_for_every_method(problem):
    robot, ident, _ = problem
    explicit = {"prior_std": dict(DEFAULT_PRIOR_STD)}
    for method in ("ekf", "ukf", "smc", "pf-memoir"):
        np.testing.assert_array_equal(run(robot, ident, method).estimate,
                                      run(robot, ident, method, **explicit).estimate, err_msg=method)
    # the memoir's EKF keeps the memoir's settings, MEMOIR (sigma 0.01: P0 = Q = R = 1e-4 I)
    np.testing.assert_array_equal(run(robot, ident, "ekf-memoir").estimate,
                                  run(robot, ident, "ekf-memoir", spec=MEMOIR).estimate)
    units = np.array(robot.parameter_units)
    by_name = {n: (2.0 if u == "mm" else 0.05) for n, u in zip(robot.parameter_names, units)}
    np.testing.assert_array_equal(run(robot, ident, "ekf").estimate, run(robot, ident, "ekf", prior_std=by_name).estimate)
    array = np.where(units == "mm", 2.0, 0.05)
    np.testing.assert_array_equal(run(robot, ident, "ekf").estimate,
                                  run(robot, ident, "ekf", prior_covariance=array**2).estimate)


#: (method, an option name of the untyped versions): the aliases are gone (0.1.0 was never released),
#: each old name is an unknown option, refused before any computation.
OLD_NAMES = [("ekf-memoir", "p0"), ("ekf-memoir", "r"), ("ekf", "x0"), ("ekf", "length_std"),
             ("iekf", "initial_covariance"), ("ukf", "angle_std"), ("lm", "x0"), ("pf-memoir", "noise_cov"),
             ("pf-memoir", "initial_mean"), ("smc", "prior_cov"), ("smc", "initial_cov")]


@pytest.mark.parametrize("method, old", OLD_NAMES, ids=[f"{m}-{o}" for m, o in OLD_NAMES])
def test_old_option_names_are_unknown_options(problem, method, old):
    from kincal.errors import InputError

    robot, ident, _ = problem
    with pytest.raises(InputError, match=f"method '{method}' has no option '{old}'"):
        calibrate(robot, ident, method, rng=1, **{**SMALL.get(method, {}), old: 0.01})
    assert old not in method_options(method)


def test_unknown_option_suggests_the_spec_field(problem):
    robot, ident, _ = problem
    with pytest.raises(ValueError, match="has no option 'prior_sd' \\(did you mean 'prior_std'\\?\\)"):
        calibrate(robot, ident, "lse", prior_sd=1.0)
    with pytest.raises(ValueError, match="did you mean 'n_particles'"):
        calibrate(robot, ident, "smc", n_particle=10)


@pytest.mark.parametrize("field, value, message", [
    ("prior_std", -1.0, "prior_std must be positive"),
    ("prior_std", {"d2": 0.0}, "prior_std for d2 must be positive"),
    ("prior_std", "wide", "prior_std must be a number"),
    ("process_std", -0.1, "process_std must be non-negative"),
    ("prior_covariance", np.ones((2, 3)), "prior_covariance must be a square matrix"),
    ("process_covariance", -1.0, "process_covariance variances must be non-negative"),
    ("start", [0.0, np.nan], "start must be a finite vector"),
    ("measurement_std", 0.0, "measurement_std must be positive"),
])
def test_spec_validation_names_the_field(field, value, message):
    with pytest.raises(ValueError, match=message):
        IdentificationSpec(**{field: value})


def test_spec_rejects_both_forms_of_the_prior():
    with pytest.raises(ValueError, match="give prior_std or prior_covariance, not both"):
        IdentificationSpec(prior_std=1.0, prior_covariance=1.0)
    assert MEMOIR.options() == {"measurement_std": 0.01, "prior_std": 0.01, "process_std": 0.01}
    assert MEMOIR.prior_std**2 == 1e-4 and MEMOIR.replace(prior_std=None).prior_std is None


@pytest.fixture(scope="module")
def files(problem, tmp_path_factory):
    robot, ident, valid = problem
    folder = tmp_path_factory.mktemp("spec_cli")
    write_dataset(ident, folder / "identification.csv")
    write_dataset(valid, folder / "validation.csv")
    return folder


def _cli(files, tmp_path, method, *options):
    out = tmp_path / method
    argv = ["calibrate", "rs10n", str(files / "identification.csv"), "--identify", "dh", "--method", method,
            "--out", str(out), "--no-figures", "--quiet"]
    for option in options:
        argv += ["-o", option]
    assert main(argv) == 0
    return json.loads((out / "result.json").read_text())


@pytest.mark.parametrize("method, extra", [("ekf", ()), ("smc", ("n_particles=100", "max_moves=5"))])
def test_cli_prior_std_reaches_a_kalman_and_a_particle_method(files, tmp_path, capsys, method, extra):
    wide = _cli(files, tmp_path / "wide", method, "prior_std=1.0", *extra)
    narrow = _cli(files, tmp_path / "narrow", method, 'prior_std={"mm": 0.001, "rad": 0.001}', *extra)
    assert wide["options"]["prior_std"] == 1.0 and wide["options"]["not_used"] == {}
    a = [wide["deviations"][n]["estimate"] for n in ("a1", "theta3")]
    b = [narrow["deviations"][n]["estimate"] for n in ("a1", "theta3")]
    assert a != b  # the prior was used
    assert "note" not in capsys.readouterr().err


def test_cli_notes_a_field_the_method_does_not_use(files, tmp_path, capsys):
    result = _cli(files, tmp_path, "lm", "prior_std=1.0")
    err = capsys.readouterr().err
    assert "note: lm does not use prior_std" in err and len(err.strip().splitlines()) == 1
    assert "prior_std" in result["options"]["not_used"]
