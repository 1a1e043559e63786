"""The Kalman filters' estimates stay what they were before the speed work of issue 18.

``tests/data/filter_reference.json`` holds, for a few fixed problems (RS10N
modified DH, the UR5's standard DH, a Hayati joint, per-point noise, a masked
parameter set, the ``smr``/``base`` groups), the final estimate, the final
variances and the NIS history of ``ekf``, ``iekf``, ``ukf`` and
``ekf-memoir``, recorded with the code as it was before the per-measurement
paths were specialised.  The faster paths must reproduce them to rounding,
not bit for bit (they evaluate the same formulas in another order): within
1e-10 of each quantity's scale, or ten times the change a rounding-level
change of R (one part in 1e15) causes, where the problem amplifies rounding
more than that (rank-deficient problems and the UKF do, by up to 1e8).

Regenerate (only where a documented fix changes a number)::

    PYTHONPATH=src python tests/test_filter_reference.py
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from kincal.calibration import calibrate
from kincal.model.kinematics import use_kernel
from kincal.formats.robots import load_robot, rs10n
from kincal.simulation import simulate_campaign

DATA = Path(__file__).parent / "data" / "filter_reference.json"
METHODS = ("ekf", "iekf", "ukf", "ekf-memoir")


def _cases():
    """name -> (robot, dataset, calibrate keyword arguments, methods)."""
    robot = rs10n()
    ident, _ = simulate_campaign(robot, truth="realistic", n_identification=100, n_validation=1,
                                 noise="gaussian:0.01", rng=np.random.default_rng(1))
    small, _ = simulate_campaign(robot, truth="realistic", n_identification=30, n_validation=1,
                                 noise="gaussian:0.01", rng=np.random.default_rng(2))
    ur5 = load_robot("ur5")
    ur5_data, _ = simulate_campaign(ur5, truth="realistic", n_identification=40, n_validation=1,
                                    noise="gaussian:0.01", rng=np.random.default_rng(3))
    hayati = robot.replace(hayati=(3,))
    hayati_data, _ = simulate_campaign(hayati, truth="realistic", n_identification=40, n_validation=1,
                                       noise="gaussian:0.01", rng=np.random.default_rng(4))
    per_point = np.random.default_rng(5).uniform(0.005, 0.02, size=30)
    masked = [n for n in robot.parameter_names if n not in ("d2", "d3", "theta1")]
    return {
        "rs10n-100": (robot, ident, {}, METHODS),
        "rs10n-per-point-noise": (robot, small, {"measurement_std": per_point}, ("ekf", "iekf", "ukf")),
        "rs10n-masked": (robot, small, {"mask": masked}, ("ekf", "iekf", "ukf")),
        "rs10n-smr-base": (robot, ident, {"identify": ("dh", "smr", "base")}, ("ekf", "iekf", "ukf")),
        "ur5-standard": (ur5, ur5_data, {}, ("ekf", "iekf", "ukf")),
        "rs10n-hayati": (hayati, hayati_data, {}, ("ekf", "iekf", "ukf")),
    }


#: The prior the reference was recorded with: the filters' default before the one default prior of
#: issue 12 (2 mm, 0.05 rad).  Pinned here so the file stays a check of the speed work alone.
RECORDED_PRIOR = {"mm": 1.0, "rad": 0.01}


def _run(robot, dataset, kwargs, method) -> dict:
    if method != "ekf-memoir":  # the memoir's EKF has its own settings (MEMOIR), unchanged
        kwargs = {"prior_std": RECORDED_PRIOR, **kwargs}
    result = calibrate(robot, dataset, method, rng=0, **kwargs)
    return {"estimate": result.estimate.tolist(), "variance": np.diag(result.covariance).tolist(),
            "nis": np.asarray(result.history["nis"]).tolist()}


def _reference() -> dict:
    return json.loads(DATA.read_text())


CASES = [(case, method) for case, (_, _, _, methods) in _cases().items() for method in methods]


def _rounding_sensitivity(robot, dataset, kwargs, method, got) -> dict:
    """How far each quantity moves when R changes at the rounding level — the problem's own
    amplification of rounding.  Rank-deficient problems (the UR5, the ``smr``/``base`` groups)
    and the UKF amplify it by up to 1e8; reordering the same arithmetic moves them as far.  One
    perturbation samples that amplification once; the largest of three (R times 1 + 1e-15,
    1 − 1e-15, 1 + 3e-15) is a steadier estimate of it."""
    base = np.asarray(kwargs.get("measurement_std", 0.01))
    out = {key: 0.0 for key in got}
    for factor in (1 + 1e-15, 1 - 1e-15, 1 + 3e-15):
        other = _run(robot, dataset, dict(kwargs, measurement_std=base * factor), method)
        for key in got:
            out[key] = max(out[key], float(np.abs(np.asarray(other[key]) - np.asarray(got[key])).max()))
    return out


def _numba_available() -> bool:
    from kincal.model import _kinematics_numba

    return _kinematics_numba.AVAILABLE


KERNELS = [pytest.param("numpy"), pytest.param("numba", marks=pytest.mark.skipif(
    not _numba_available(), reason="numba is not installed (the compiled kernel, a core dependency)"))]


@pytest.mark.parametrize("kernel", KERNELS)
@pytest.mark.parametrize("case, method", CASES, ids=[f"{c}-{m}" for c, m in CASES])
def test_filter_matches_the_recorded_reference(case, method, kernel):
    """Equal to rounding: 1e-10 of each quantity's scale, or ten times its sensitivity to a
    rounding-level change of R where the problem amplifies rounding more than that.

    With ``kernel="numba"`` (the default) the whole run, sensitivity included, uses the compiled
    kernel where it covers the problem (the numpy reference elsewhere, ``PoseEvaluator.kernel``):
    it must reproduce the same reference, recorded on numpy."""
    robot, dataset, kwargs, _ = _cases()[case]
    expected = _reference()[case][method]
    with use_kernel(kernel):
        got = _run(robot, dataset, kwargs, method)
        sensitivity = _rounding_sensitivity(robot, dataset, kwargs, method, got)
    for key in ("estimate", "variance", "nis"):
        want, have = np.asarray(expected[key]), np.asarray(got[key])
        scale = max(np.abs(want).max(), 1e-300)
        atol = max(1e-10 * scale, 10 * sensitivity[key])
        assert atol <= 1e-4 * scale, f"{case} {method} {key}: the problem amplifies rounding too much to compare"
        np.testing.assert_allclose(have, want, rtol=0, atol=atol, err_msg=f"{case} {method} {key}")


if __name__ == "__main__":  # regenerate the reference file
    out = {case: {m: _run(robot, data, kwargs, m) for m in methods}
           for case, (robot, data, kwargs, methods) in _cases().items()}
    DATA.write_text(json.dumps(out, indent=1) + "\n")
    print(f"wrote {DATA}")
