"""Helpers the chapter notebooks call instead of defining them in cells (issue #12)."""

from __future__ import annotations

import numpy as np
import pytest

from kincal.formats.robots import rs10n


def test_table3_deviations_are_the_published_columns_by_name():
    from kincal.published import table3, table3_deviations
    from kincal.simulation.truth import memoir_deviations

    robot = rs10n()
    ekf = table3_deviations("ekf")
    assert set(ekf) == set(robot.parameter_names)
    t = table3()
    assert ekf["alpha0"] == t.loc[1, "ekf_dalpha_rad"] and ekf["a5"] == t.loc[6, "ekf_da_mm"]
    assert ekf["d3"] == t.loc[3, "ekf_dd_mm"] and ekf["theta6"] == t.loc[6, "ekf_dtheta_rad"]
    assert table3_deviations("ekf_pf") == memoir_deviations(robot)
    with pytest.raises(ValueError, match="methods"):
        table3_deviations("pf")


def test_linearisation_error_single_and_batched():
    from kincal.experiments import linearisation_error
    from kincal.model.error_model import CalibrationModel
    from kincal.simulation.configurations import random_configurations

    robot = rs10n()
    q = random_configurations(robot, 15, np.random.default_rng(0))
    x = np.random.default_rng(1).normal(scale=1e-3, size=24)
    one = linearisation_error(robot, q, x)
    model = CalibrationModel(robot, q)
    direct = np.linalg.norm(model.errors(x) - model.jacobian() @ x, axis=-1)
    np.testing.assert_array_equal(one["per_pose"], direct)
    assert one["median"] == np.median(direct) and one["max"] == direct.max()
    batch = linearisation_error(robot, q, np.stack([x, 2 * x, 0 * x]))["per_pose"]
    assert batch.shape == (3, 15)
    np.testing.assert_allclose(batch[0], direct, rtol=0, atol=1e-10)  # [mm]: rounding of mm-size positions
    assert np.all(batch[1] > 3 * batch[0])  # a second-order remainder: twice the deviation, four times the error
    np.testing.assert_array_equal(batch[2], 0.0)


def test_dh_table_in_degrees_and_mm():
    from kincal.model.conventions import to_standard
    from kincal.plotting.tables import dh_table

    robot = rs10n()
    t = dh_table(robot)
    assert list(t.index) == [1, 2, 3, 4, 5, 6] and t.index.name == "i"
    assert list(t.columns) == ["αᵢ₋₁ [deg]", "aᵢ₋₁ [mm]", "dᵢ [mm]", "θᵢ offset [deg]"]  # the memoir's Table 2 headers
    np.testing.assert_allclose(t["αᵢ₋₁ [deg]"], np.degrees(robot.dh[:, 0]))
    np.testing.assert_array_equal(t["dᵢ [mm]"], robot.dh[:, 2])
    assert list(dh_table(to_standard(robot)).columns)[:2] == ["αᵢ [deg]", "aᵢ [mm]"]


def test_glue_values_glues_text_as_markdown_and_skips_lists(monkeypatch):
    import myst_nb
    from IPython.display import Markdown

    from kincal.plotting.glue import glue_values

    glued = {}
    monkeypatch.setattr(myst_nb, "glue", lambda name, value, display=True: glued.update({name: (value, display)}))
    glue_values({"text": "**bold**", "n": 3, "x": 0.5, "flag": True, "none": None, "names": ["d2 - d3"]})
    assert set(glued) == {"text", "n", "x", "flag", "none"}
    assert isinstance(glued["text"][0], Markdown) and glued["text"][0].data == "**bold**"
    assert glued["n"] == (3, False) and glued["none"] == (None, False)


def test_compare_methods_adds_the_requested_diagnostics():
    from kincal.calibration.compare import compare_methods
    from kincal.simulation import simulate_campaign

    robot = rs10n()
    ident, valid = simulate_campaign(robot, truth="realistic", n_identification=20, n_validation=5, rng=3)
    runs = {"lm": ("lm", {}), "ekf": ("ekf", {})}
    results, table, _ = compare_methods(robot, ident, valid, runs, rng=0, diagnostics=("nis_mean", "n_steps"))
    assert list(table.index) == ["lm", "ekf"] and table["n_steps"].isna().all()  # an SMC key: NaN for both
    plain = compare_methods(robot, ident, valid, runs, rng=0)[1]
    assert "n_steps" not in plain.columns
    with pytest.raises(ValueError, match="'absent_key' is not a diagnostics key"):
        compare_methods(robot, ident, valid, runs, rng=0, diagnostics=("nis_mean", "absent_key"))
    np.testing.assert_array_equal(plain["val_rms_vs_truth_mm"], table["val_rms_vs_truth_mm"])
