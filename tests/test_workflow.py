"""calibrate_arm: base frame, SMR offset and DH deviations from a tracker-frame campaign."""

import numpy as np
import pytest
import scipy.optimize
from scipy.stats import chi2

from kincal.calibration.selection import FixedParameter, parse_groups, select_parameters
from kincal.arm.workflow import calibrate_arm
from kincal.model.conventions import hayati_description
from kincal.analysis.identifiability import analyse
from kincal.model.kinematics import smr_positions
from kincal.model.error_model import CalibrationModel
from kincal.analysis.registration import RegistrationError, apply_transform
from kincal.formats.robots import load_robot
from kincal.model.orientation import matrix_to_rpy, rpy_to_matrix
from kincal.simulation import simulate_campaign

#: The unknown tracker_T_base: 2.5 m away, turned 120° about z and a few degrees about x and y.
TRUE_BASE_RPY_DEG = (3.0, -2.0, 120.0)
TRUE_BASE_MM = (2500.0, 300.0, -200.0)
#: The unknown SMR offset error: a few millimetres off the nominal nest.
SMR_ERROR_MM = (2.0, -3.0, 1.5)


def true_base():
    T = np.eye(4)
    T[:3, :3] = rpy_to_matrix(np.radians(TRUE_BASE_RPY_DEG))
    T[:3, 3] = TRUE_BASE_MM
    return T


def tracker_campaign(name, seed, n_identification=60, n_validation=40):
    """A campaign measured in the tracker frame (tracker at its own origin)."""
    nominal = load_robot(name)
    true_arm = nominal.replace(base=true_base(), smr=nominal.smr + np.array(SMR_ERROR_MM))
    ident, valid = simulate_campaign(true_arm, truth="realistic", n_identification=n_identification,
                                     n_validation=n_validation, tracker_position=[0.0, 0.0, 0.0], rng=seed)
    return nominal, true_arm, ident, valid


def test_matrix_to_rpy_inverts_rpy_to_matrix():
    rng = np.random.default_rng(3)
    for rpy in rng.uniform([-np.pi, -1.5, -np.pi], [np.pi, 1.5, np.pi], size=(50, 3)):
        np.testing.assert_allclose(matrix_to_rpy(rpy_to_matrix(rpy)), rpy, atol=1e-12)


def test_parse_groups_accepts_tool_alias_and_rejects_unknown():
    assert parse_groups("base,tool,dh") == ("dh", "smr", "base")
    assert parse_groups(["smr"]) == ("smr",)
    with pytest.raises(ValueError, match="unknown parameter group"):
        parse_groups("dh,flange")
    with pytest.raises(ValueError, match="repeated"):
        parse_groups("tool,smr")


def test_select_parameters_fixes_the_dependent_column_and_names_the_combination():
    rng = np.random.default_rng(0)
    a, b, c = rng.normal(size=(3, 30))
    # column 2 equals 2 a - 0.5 b: one dependency; column 3 independent.
    J = np.column_stack([a, b, 2 * a - 0.5 * b, c])
    sel = select_parameters(J, ["p", "q", "r", "s"])
    assert sel.rank == 3 == sel.selected.sum()
    (fixed,) = sel.fixed
    assert fixed.kind == "merged" and fixed.name in "pqr"
    assert set(fixed.partners) == {"p", "q", "r"} - {fixed.name}
    # the reported combination moves nothing: J @ direction = 0
    direction = {"p": 0.0, "q": 0.0, "r": 0.0, "s": 0.0}
    for term in fixed.combination.replace("- ", "+ -").split("+ "):
        parts = term.split()
        coefficient = 1.0 if len(parts) == 1 else float(parts[0])
        name = parts[-1]
        if name.startswith("-"):
            coefficient, name = -coefficient, name[1:]
        direction[name] = coefficient
    vector = np.array([direction[n] for n in "pqrs"])
    assert np.linalg.norm(J @ vector) < 1e-10 * np.linalg.norm(J)
    # priority: a tier listing r first keeps r and fixes p or q instead
    sel2 = select_parameters(J, ["p", "q", "r", "s"], tiers=[[2], [0, 1, 3]])
    assert sel2.selected[2] and sel2.selected.sum() == 3
    assert sel2.fixed[0].name in ("p", "q")


def test_select_parameters_zero_and_excluded_columns():
    rng = np.random.default_rng(1)
    J = np.column_stack([rng.normal(size=12), np.zeros(12), rng.normal(size=12)])
    sel = select_parameters(J, ["a", "b", "c"], candidates=[True, True, False])
    kinds = {f.name: f.kind for f in sel.fixed}
    assert kinds == {"b": "no effect", "c": "excluded"}
    assert sel.selected_names == ("a",)
    assert "excluded" in FixedParameter("c", "excluded").reason


@pytest.mark.parametrize("name, expected", [
    ("rs10n", {"alpha0": "alpha0 - base_rx", "a0": "a0 - base_x", "d1": "d1 - base_z",
               "theta1": "theta1 - base_rz", "d6": "d6 - smr_z", "d3": "d2 - d3"}),
    # the standard-DH ur5 is calibrated in modified DH with Hayati at its parallel joints 3 and 4
    # (kincal.model.conventions.hayati_description): beta2 and beta3 are identified where d3 and d4 merged into d2
    ("ur5", {"alpha0": "alpha0 - base_rx", "a0": "a0 - base_x", "d1": "d1 - base_z",
             "theta1": "theta1 - base_rz", "d6": "d6 - smr_z"}),
])
def test_frame_parameters_claim_the_merged_directions(name, expected):
    nominal, _, ident, _ = tracker_campaign(name, seed=5, n_validation=5)
    arm = calibrate_arm(nominal, ident, method="lse")
    sel = arm.selection
    combos = {f.name: f.combination for f in sel.fixed}
    for key, text in expected.items():
        assert combos[key] == text
    # every base and SMR parameter is identified; the count is the SVD rank
    assert all(sel.selected[sel.names.index(n)] for n in sel.names if n.startswith(("base_", "smr_")))
    model = CalibrationModel(arm.start_robot.replace(base=np.eye(4)), ident.joints, identify=("dh", "smr", "base"))
    assert sel.selected.sum() == sel.rank == analyse(model.jacobian(), model.names).rank
    # parallel axes: exactly one of each dependent d is fixed, as a difference
    parallel = [f for f in sel.fixed if f.name.startswith("d") and f.name not in ("d1", "d6")]
    assert len(parallel) == (1 if name == "rs10n" else 0)
    assert all(" - " in f.combination and f.residual < 1e-9 for f in parallel)
    if name == "ur5":
        assert arm.start_robot.hayati == (3, 4)
        assert all(sel.selected[sel.names.index(n)] for n in ("beta2", "beta3"))


def _identifiable_target(arm, true_arm, ident):
    """Selected-parameter values that reproduce the noise-free positions exactly.

    The true arm in model coordinates (working frame = registered base frame),
    with the fixed parameters at zero and the selected ones fitted to the
    noise-free positions: what an unbiased estimator of the selected set targets.
    """
    nominal = arm.start_robot  # in the description calibrated (a standard-DH arm: modified DH with Hayati)
    T0 = arm.registration["tracker_T_base0"]
    W = np.linalg.solve(T0, true_arm.base)  # base0_T_base of the truth
    if nominal.convention == arm.robot.convention:
        truth = nominal.deviations_from_dict(ident.truth["deviations"])
    else:  # the truth re-described likewise: the start of the fit (Hayati's beta 0, d there as in the table)
        true_dh = arm.robot.with_deviations(arm.robot.deviations_from_dict(ident.truth["deviations"]))
        truth = hayati_description(true_dh).nominal_parameters - nominal.nominal_parameters
    x_true = np.concatenate([truth, true_arm.smr - nominal.smr, W[:3, 3], matrix_to_rpy(W)])
    model = CalibrationModel(nominal.replace(base=np.eye(4)), ident.joints, identify=("dh", "smr", "base"))
    target_positions = apply_transform(np.linalg.inv(T0), ident.true_positions)
    sel = arm.selection.selected

    def full(y):
        x = np.zeros(model.n_params)
        x[sel] = y
        return x

    def residual(y):
        return (model.positions(full(y)) - target_positions).ravel()

    solution = scipy.optimize.least_squares(residual, x_true[sel], jac=lambda y: model.jacobian(full(y))[..., sel].reshape(-1, sel.sum()),
                                            method="lm", xtol=1e-15, ftol=1e-15, gtol=1e-15)
    return full(solution.x), float(np.sqrt(np.mean(solution.fun**2))), x_true


@pytest.mark.parametrize("name, method, seed", [("rs10n", "lm", 11), ("ur5", "lm", 12), ("rs10n", "iekf", 13),
                                                ("ur5", "ekf", 14)])
def test_end_to_end_tracker_frame_back_to_the_noise_floor(name, method, seed):
    """Unknown base frame (2.5 m, 120 deg) and SMR offset (mm): back to the noise floor.

    The validation RMS of one campaign fluctuates about its floor by ~15 %
    (the estimate error has ~25 degrees of freedom), so the 1.5x criterion is
    applied to three independent campaigns pooled (root mean square of the
    RMS values against that of the floors); the parameter check runs on each.
    """
    achieved, floors = [], []
    for k, child in enumerate(np.random.SeedSequence(seed).spawn(3)):
        nominal, true_arm, ident, valid = tracker_campaign(name, int(child.generate_state(1)[0]))
        messages = []
        arm = calibrate_arm(nominal, ident, method=method, validation=valid, progress=messages.append)
        assert [m.split(":")[0] for m in messages] == ["registration", "selection", "selection", "identification",
                                                        "evaluation"]
        # before: the nominal arm in its own frame is metres off; the registration leaves millimetres
        val = arm.errors["validation"]
        assert val["nominal"]["measured"]["rms"] > 1000
        assert 0.5 < val["registered"]["measured"]["rms"] < 20
        achieved.append([val["calibrated"]["truth"]["rms"], val["calibrated"]["measured"]["rms"]])
        floors.append([arm.noise_floor["rms_vs_truth_mm"], arm.noise_floor["rms_vs_measured_mm"]])
        # the calibrated Robot alone (tracker frame, no model) predicts the noise-free positions
        predicted = smr_positions(arm.calibrated, valid.joints)
        rms = np.sqrt(np.mean(np.sum((predicted - valid.true_positions) ** 2, axis=1)))
        assert rms == pytest.approx(val["calibrated"]["truth"]["rms"], rel=1e-9)
        # base frame and SMR offset: the identifiable combinations within 4 sigma each
        # (Bonferroni: 4 sigma over ~26 quantities is a 0.2 % false alarm), and the
        # stated covariance not over-confident (Mahalanobis distance against chi^2 at 0.1 %)
        target, fit_rms, _ = _identifiable_target(arm, true_arm, ident)
        assert fit_rms < 1e-3  # the merges are exact: fixing the dependent parameters costs nothing
        sel = arm.selection.selected
        std = arm.result.std
        z = (arm.result.estimate - target)[sel] / std[sel]
        names = np.array(arm.result.names)[sel]
        worst = int(np.argmax(np.abs(z)))
        assert np.all(np.abs(z) < 4.0), f"campaign {k}: {names[worst]} off by {z[worst]:.2f} sigma"
        error = (arm.result.estimate - target)[sel]
        mahalanobis = error @ np.linalg.solve(arm.result.covariance[np.ix_(sel, sel)], error)
        assert mahalanobis < chi2.ppf(0.999, sel.sum())
        # the final frame is the true one up to the merged DH deviations (~0.2 mm, ~1 mrad)
        T = arm.calibrated.base
        assert np.linalg.norm(T[:3, 3] - true_base()[:3, 3]) < 5.0
        angle = np.arccos(np.clip((np.trace(T[:3, :3].T @ true_base()[:3, :3]) - 1) / 2, -1, 1))
        assert angle < np.radians(0.5)
        assert all(n in arm.selection.selected_names for n in ("smr_x", "smr_y", "smr_z"))
    pooled = np.sqrt(np.mean(np.square(achieved), axis=0))
    pooled_floor = np.sqrt(np.mean(np.square(floors), axis=0))
    assert np.all(pooled < 1.5 * pooled_floor), (pooled, pooled_floor)


def test_calibrated_robot_keeps_name_and_records_the_calibration():
    nominal, _, ident, valid = tracker_campaign("rs10n", seed=21, n_validation=10)
    arm = calibrate_arm("rs10n", ident, method="lm", validation=valid)
    assert arm.calibrated.name == nominal.name
    assert "fixed at nominal" in arm.calibrated.notes["calibration"]
    for name in arm.selection.fixed_names:  # fixed parameters keep their nominal values
        if name in nominal.parameter_names:
            i = nominal.parameter_index(name)
            assert arm.calibrated.nominal_parameters[i] == nominal.nominal_parameters[i]
    rows = arm.parameter_rows()
    assert {r["status"] for r in rows} == {"identified", "merged"}
    assert all(r["std"] is None for r in rows if r["status"] != "identified")
    summary = arm.summary()
    assert summary["selection"]["n_selected"] == int(arm.selection.selected.sum())
    assert summary["base"]["tracker_T_base"][0][0] == pytest.approx(arm.calibrated.base[0, 0])


def test_known_base_dh_only_needs_no_registration():
    nominal, true_arm, ident, valid = tracker_campaign("ur5", seed=31)
    known = nominal.replace(base=true_arm.base, smr=true_arm.smr)
    arm = calibrate_arm(known, ident, method="lm", validation=valid, identify="dh")
    assert arm.registration is None and arm.base is None
    assert "registered" not in arm.errors["validation"]
    assert arm.errors["validation"]["calibrated"]["truth"]["rms"] < 1.5 * arm.noise_floor["rms_vs_truth_mm"]


def test_bad_inputs_raise_before_identification():
    nominal, _, ident, _ = tracker_campaign("rs10n", seed=41, n_validation=5)
    with pytest.raises(ValueError, match="unknown calibration method"):
        calibrate_arm(nominal, ident, method="nope")
    with pytest.raises(ValueError, match="unknown parameter group"):
        calibrate_arm(nominal, ident, identify="dh,flange")
    flat = ident.replace(joints=np.zeros_like(ident.joints) + ident.joints[:1], positions=np.repeat(ident.positions[:1], ident.n_poses, 0),
                         true_positions=None)
    with pytest.raises(RegistrationError):
        calibrate_arm(nominal, flat)


def test_calibrated_robot_file_round_trip(tmp_path):
    from kincal.formats.robot_file import read_robot_file, write_robot_file

    nominal, _, ident, valid = tracker_campaign("ur5", seed=51, n_validation=10)
    arm = calibrate_arm(nominal, ident, method="lm", validation=valid)
    for angle_unit in ("rad", "deg"):
        back = read_robot_file(write_robot_file(arm.calibrated, tmp_path / f"cal-{angle_unit}.toml",
                                                angle_unit=angle_unit))
        compare = np.testing.assert_array_equal if angle_unit == "rad" else (
            lambda a, b: np.testing.assert_allclose(a, b, rtol=1e-14, atol=1e-12))
        for name in ("dh", "joint_limits", "base", "flange", "smr", "beta"):
            compare(getattr(back, name), getattr(arm.calibrated, name))
        # the standard-DH ur5 is written as calibrated: modified DH with Hayati at its parallel joints
        assert (back.name, back.convention, back.hayati, back.notes) == (arm.calibrated.name, "modified", (3, 4),
                                                                          arm.calibrated.notes)
