"""Typed diagnostics (kincal.calibration.diagnostics): every method's family part, the JSON keys of
result.json (unchanged from the untyped dicts), and strict read-only mapping access by the old keys."""

from __future__ import annotations

import dataclasses
import json
import warnings
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from kincal.calibration import available_methods, calibrate, method_function
from kincal.calibration import diagnostics as D
from kincal.calibration.base import CalibrationResult
from kincal.calibration.full_pose import flange_rotations
from kincal.arm.workflow import calibrate_arm
from kincal.model.dataset import Dataset
from kincal.analysis.identifiability import Identifiability
from kincal.io.json import to_jsonable
from kincal.model.kinematics import smr_positions
from kincal.formats.robots import load_robot, rs10n
from kincal.simulation import simulate_campaign

KEYS = json.loads((Path(__file__).parent / "data" / "diagnostics_keys.json").read_text())

#: Method -> (family part, options) on the small problem; ekf+pf also with the SMC stage.
RUNS = {
    "ekf-memoir": (D.KalmanDiagnostics, {}),
    "ekf": (D.KalmanDiagnostics, {}),
    "iekf": (D.KalmanDiagnostics, {}),
    "ukf": (D.KalmanDiagnostics, {}),
    "lse": (D.LeastSquaresDiagnostics, {}),
    "lm": (D.LeastSquaresDiagnostics, {}),
    "pf-memoir": (D.ParticleFilterDiagnostics, {"n_particles": 200}),
    "smc": (D.SMCDiagnostics, {"n_particles": 200}),
    "ekf+pf": (D.ParticleFilterDiagnostics, {"n_particles": 200}),
    "ekf+pf/smc": (D.SMCDiagnostics, {"particle_method": "smc", "n_particles": 200}),
}


@pytest.fixture(scope="module")
def results():
    """Every registered method on 20 simulated RS10N poses, all 24 parameters (rank deficient: d2 - d3)."""
    ident, _ = simulate_campaign(rs10n(), truth="realistic", n_identification=20, n_validation=1, rng=5)
    out = {}
    for key, (_, options) in RUNS.items():
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # the memoir's PF collapses, on purpose
            out[key] = calibrate(rs10n(), ident, key.split("/")[0], rng=1, **options)
    return out


def _keys(value):
    return {k: _keys(v) if isinstance(v, dict) else None for k, v in value.items()}


def test_every_registered_method_is_covered():
    built_in = {m for m in available_methods() if method_function(m).__module__.startswith("kincal.")}  # not tests'
    # full-pose: test_the_full_pose_solver_returns_its_family_part
    assert {key.split("/")[0] for key in RUNS} == built_in - {"full-pose"}
    assert set(RUNS) == set(KEYS) - {"_comment"}


@pytest.mark.parametrize("key", list(RUNS))
def test_every_method_returns_typed_diagnostics_with_its_family_part(results, key):
    family, _ = RUNS[key]
    d = results[key].diagnostics
    assert isinstance(d, D.Diagnostics) and type(d.family) is family
    assert isinstance(d.identifiability, Identifiability) and isinstance(d.identifiability_at_estimate, Identifiability)
    assert d.identifiability.rank == 23 and d.unidentified_directions == ("d2 - d3",)
    assert any("d2 - d3" in w for w in d.warnings)
    assert isinstance(d.measurement_noise, D.NoiseDescription) and d.measurement_noise.source == "default"
    assert isinstance(d.noise, D.NoiseCheck) and d.noise.ratio > 0
    if family is D.KalmanDiagnostics:
        assert isinstance(d.innovation, D.InnovationStatistics) and d.innovation.nis_expected == 3.0
        assert isinstance(d.convergence, (D.FilterConvergence, D.IteratedConvergence))
        assert (d.family.weights is not None) == (key == "ukf")
    else:
        assert d.innovation is None
    if family is D.LeastSquaresDiagnostics:
        expected = D.LinearSolveConvergence if key == "lse" else D.SolverConvergence
        assert isinstance(d.convergence, expected) and d.convergence.converged
        assert d.at_estimate_note is not None if key == "lse" else d.at_estimate_note is None
    if family in (D.ParticleFilterDiagnostics, D.SMCDiagnostics):
        assert d.convergence is None and d.family.n_particles == 200
        ci = d.family.credible_interval
        assert isinstance(ci, D.CredibleInterval) and ci.lower.shape == (24,) and np.all(ci.lower <= ci.upper)
        assert isinstance(d.family.likelihood, D.LikelihoodDescription) and d.family.likelihood.kind == "gaussian"
    if family is D.SMCDiagnostics:
        assert d.family.reached_one and isinstance(d.family.laplace, D.LaplaceStart)
    if key.startswith("ekf+pf"):
        assert isinstance(d.ekf, D.EKFStage) and d.ekf.method == "ekf-memoir"
        assert type(d.ekf.diagnostics.family) is D.KalmanDiagnostics and d.ekf.estimate.shape == (24,)
    else:
        assert d.ekf is None


@pytest.mark.parametrize("key", list(RUNS))
def test_json_keys_are_unchanged(results, key):
    """result.json's "diagnostics" has the keys of the untyped dicts (recorded in tests/data)."""
    result = results[key]
    document = json.loads(json.dumps(result.summary()))
    assert _keys(document["diagnostics"]) == KEYS[key]
    assert document["diagnostics"] == to_jsonable(result.diagnostics.as_dict())


def test_the_dict_is_a_copy_of_the_typed_attributes_and_there_is_no_mapping_access(results):
    from kincal.calibration.diagnostics import known_keys

    d = results["smc"].diagnostics
    plain = d.as_dict()
    assert plain["n_steps"] == d.family.n_steps and plain["identifiability"]["rank"] == 23
    assert plain["credible_interval"]["level"] == 0.95 and set(plain) <= known_keys()
    plain["identifiability"]["rank"] = 0  # a copy: the typed object is unchanged
    assert d.identifiability.rank == 23 and d.as_dict()["identifiability"]["rank"] == 23
    assert "median_ess" in known_keys() and "median_ess" not in plain  # a pf-memoir key
    with pytest.raises(TypeError):
        d["n_steps"]  # one way to read diagnostics: attributes, or the dict of as_dict()
    with pytest.raises(dataclasses.FrozenInstanceError):
        d.warnings = ()


def test_a_result_needs_typed_diagnostics():
    with pytest.raises(TypeError, match="Diagnostics"):
        CalibrationResult(method="x", names=("a",), units=("mm",), estimate=np.zeros(1), diagnostics={"warnings": []})
    assert CalibrationResult(method="x", names=("a",), units=("mm",), estimate=np.zeros(1)).summary()["diagnostics"] \
        == {"warnings": []}


def test_the_full_pose_solver_returns_its_family_part():
    """The own-arm workflow's full-pose identification (positions and orientations)."""
    rng = np.random.default_rng(2)
    nominal = load_robot("ur10")
    deviations = np.zeros(nominal.n_parameters)
    deviations[6:12] = rng.normal(0, 0.3, 6)
    true = nominal.with_deviations(deviations)
    q = rng.uniform(-np.pi, np.pi, (40, 6))
    rpy = Rotation.from_matrix(flange_rotations(true, q) @ np.eye(3)).as_euler("xyz")
    data = Dataset(joints=q, positions=smr_positions(true, q), orientations=rpy, robot=nominal.name)
    d = calibrate_arm(nominal, data, identify="tool,dh", orientation="on").result.diagnostics
    assert type(d.family) is D.FullPoseDiagnostics and d.family.full_pose
    assert isinstance(d.convergence, D.FullPoseConvergence)
    assert set(d.as_dict()) == {"convergence", "residual_rms_mm", "orientation_residual_rms_deg", "full_pose",
                                "deficiency_policy", "warnings"}
