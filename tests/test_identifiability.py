import numpy as np
import pytest

from conftest import campaign
from kincal.analysis.identifiability import analyse, format_combination, projector
from kincal.model.error_model import CalibrationModel


def test_rs10n_parallel_axes_2_and_3(robot):
    ident, _, _ = campaign(robot, 40, n=60)
    info = analyse(CalibrationModel(robot, ident.joints).jacobian(), robot.parameter_names)
    assert info.rank == 23 and info.deficiency == 1
    assert info.null_directions() == ["d2 - d3"]
    assert np.isfinite(info.condition_number) and info.full_condition_number == np.inf
    assert info.singular_values[-1] < 1e-12 * info.singular_values[0]


def test_smr_on_the_joint6_axis_makes_theta6_invisible(robot):
    ident, _, _ = campaign(robot, 41, n=60)
    on_axis = robot.replace(smr=np.array([0.0, 0.0, 50.0]))
    info = analyse(CalibrationModel(on_axis, ident.joints).jacobian(), robot.parameter_names)
    assert "theta6" in info.null_directions()
    assert "d2 - d3" in info.null_directions()


def test_base_and_smr_groups_show_their_dependencies(robot):
    ident, _, _ = campaign(robot, 42, n=60)
    model = CalibrationModel(robot, ident.joints, identify=("dh", "smr", "base"))
    directions = analyse(model.jacobian(), model.names).null_directions()
    assert "d6 - smr_z" in directions and "d1 - base_z" in directions


def test_rank_does_not_depend_on_units_and_null_vectors_are_null(robot):
    ident, _, _ = campaign(robot, 43, n=30)
    J = CalibrationModel(robot, ident.joints).jacobian()
    rng = np.random.default_rng(43)
    a = analyse(J, robot.parameter_names)
    b = analyse(J, robot.parameter_names, scale=rng.uniform(0.1, 10, 24))
    assert a.rank == b.rank
    np.testing.assert_allclose(J.reshape(-1, 24) @ a.null_space.T, 0, atol=1e-9)
    Pr = projector(a)
    np.testing.assert_allclose(Pr @ Pr, Pr, atol=1e-10)
    np.testing.assert_allclose(Pr @ a.null_space.T, 0, atol=1e-10)


def test_format_combination():
    assert format_combination([0, 1, -1], ["a", "b", "c"]) == "b - c"
    assert format_combination([-1, 0.5, 0], ["a", "b", "c"]) == "-a + 0.5 b"
    with pytest.raises(ValueError):
        analyse(np.zeros((6, 3)), ["a", "b"])


def _direct_svd_analysis(J, names):
    """analyse() as it was before the QR reduction: the SVD of the whole stacked (3M, p) matrix."""
    import kincal.analysis.identifiability as I

    original = I._singular_values_and_vectors

    def direct(Js):
        _, s, vt = np.linalg.svd(Js, full_matrices=Js.shape[0] < Js.shape[1])
        return s, vt

    I._singular_values_and_vectors = direct
    try:
        return analyse(J, names)
    finally:
        I._singular_values_and_vectors = original


@pytest.mark.parametrize("case", ["rs10n-100", "rs10n-13-poses", "rs10n-smr-on-axis", "dh-smr-base", "ur5",
                                  "rs10n-estimate", "rs10n-4-poses"])
def test_svd_of_the_r_factor_reports_what_the_full_svd_reports(robot, case):
    """The tall-matrix shortcut (SVD of the QR factor R instead of the (3M, p) matrix): the same
    singular values to rounding, the same rank, null directions and weakest direction."""
    from kincal.formats.robots import load_robot

    n = {"rs10n-13-poses": 13, "rs10n-4-poses": 4}.get(case, 100)
    model_robot = {"rs10n-smr-on-axis": robot.replace(smr=np.array([0.0, 0.0, 50.0])),
                   "ur5": load_robot("ur5")}.get(case, robot)
    ident, _, truth = campaign(model_robot if case == "ur5" else robot, 44, n=n)
    model = CalibrationModel(model_robot, ident.joints,
                             identify=("dh", "smr", "base") if case == "dh-smr-base" else ("dh",))
    J = model.jacobian(np.pad(truth, (0, model.n_params - truth.size)) if case == "rs10n-estimate" else None)
    fast, direct = analyse(J, model.names), _direct_svd_analysis(J, model.names)
    s, s_ref = fast.singular_values, direct.singular_values
    assert s.shape == s_ref.shape
    np.testing.assert_allclose(s, s_ref, rtol=0, atol=1e-13 * s_ref[0])
    assert fast.rank == direct.rank and fast.deficiency == direct.deficiency
    assert fast.null_directions() == direct.null_directions()
    assert fast.weakest_direction() == direct.weakest_direction()
    np.testing.assert_allclose(fast.condition_number, direct.condition_number, rtol=1e-9)
    np.testing.assert_allclose(fast.null_space, direct.null_space, rtol=0, atol=1e-9)
    # The identifiable subspace (sign-free): the same projector.
    np.testing.assert_allclose(projector(fast), projector(direct), rtol=0, atol=1e-9)
