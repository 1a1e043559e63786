"""The chapter analyses the notebooks call (chapters 3 and 5): kincal.experiments.null_space and
kincal.experiments.particle_comparison, checked on small cases whose answer is known."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from kincal.experiments import null_space as ns
from kincal.experiments.particle_comparison import (
    PARTICLE_COMPARISON_KEYS,
    particle_comparison,
    particle_comparison_facts,
)
from kincal.formats.robots import rs10n
from kincal.simulation import simulate_campaign
from kincal.simulation.configurations import random_configurations


@pytest.fixture(scope="module")
def robot():
    return rs10n()


@pytest.fixture(scope="module")
def spectra(robot):
    q = random_configurations(robot, 40, np.random.default_rng(3))
    models = {"plain": (robot, None), "hayati": (robot.replace(hayati=(3,)), None),
              "on axis": (robot.replace(smr=np.array([0.0, 0.0, 50.0])), None)}
    return ns.model_spectra(models, q)


def test_model_spectra_finds_the_d2_d3_direction_and_hayati_removes_it(spectra, robot):
    table, analyses = spectra
    assert list(table.index) == ["plain", "hayati", "on axis"]
    assert table.loc["plain", "rank"] == robot.n_parameters - 1 and table.loc["plain", "deficiency"] == 1
    assert "d2" in table.loc["plain", "unidentifiable directions"] and "d3" in table.loc["plain", "unidentifiable directions"]
    assert table.loc["hayati", "deficiency"] == 0 and table.loc["hayati", "unidentifiable directions"] == "none"
    assert table.loc["on axis", "deficiency"] > 1
    assert "condition (identifiable, lever arm 1 m)" in table.columns
    _, J, info = analyses["plain"]
    assert J.shape == (40, 3, robot.n_parameters) and info.rank == table.loc["plain", "rank"]


def test_subset_table_drops_one_of_d2_d3_and_the_cut_is_sharp(spectra, robot):
    table = ns.subset_table(spectra[1], ["plain", "hayati"])
    assert table.loc["plain", "kept"] == robot.n_parameters - 1
    assert table.loc["plain", "dropped"] in ("d2", "d3")
    assert table.loc["plain", "|R_kk|/|R_11| first dropped"] < 1e-9 < table.loc["plain", "|R_kk|/|R_11| last kept"]
    assert table.loc["hayati", "dropped"] == "none" and np.isnan(table.loc["hayati", "|R_kk|/|R_11| first dropped"])


def test_null_direction_behaviour_lm_is_minimum_norm_and_ekf_keeps_its_prior(robot):
    ident, _ = simulate_campaign(robot, truth="realistic", n_identification=30, n_validation=5,
                                 noise="gaussian:0.01", rng=11)
    table, collapsed = ns.null_direction_behaviour(robot, ident, ["lm", "ekf"], rng=11)
    assert collapsed == []
    assert abs(table.loc["lm", "c = (d2-d3)/2 estimate [mm]"]) < 1e-6
    assert table.loc["lm", "c truth [mm]"] == table.loc["ekf", "c truth [mm]"]
    assert table.loc["lm", "reported std of c [mm]"] < 1e-6  # the pseudo-inverse covariance: "not estimated"
    assert table.loc["ekf", "reported std of c [mm]"] > 0.1  # the prior is all there is along c
    assert (table["error of d2+d3 [mm]"].abs() < 0.05).all()


def test_design_summary_medians_floors_and_verdicts():
    designs = pd.DataFrame([
        {"design": "random", "O1": 1.0, "O2": 1.0, "floor_mm": 0.010},
        {"design": "random", "O1": 2.0, "O2": 3.0, "floor_mm": 0.030},
        {"design": "random", "O1": 3.0, "O2": 2.0, "floor_mm": 0.020},
        {"design": "selected by O1", "O1": 5.0, "O2": 4.0, "floor_mm": 0.005},
        {"design": "selected by O2", "O1": 4.0, "O2": 6.0, "floor_mm": 0.008},
    ])
    summary, facts = ns.design_summary(designs, criteria=("O1", "O2"))
    assert list(summary.index) == ["random (median)", "selected by O1", "selected by O2"]
    assert summary.loc["random (median)", "O1"] == 2.0 and "floor_mm" not in summary
    assert facts["floor_random_compare_um"] == pytest.approx(20.0)
    assert facts["floor_O1_compare_um"] == pytest.approx(5.0) and facts["floor_O2_compare_um"] == pytest.approx(8.0)
    assert facts["not_own_best"] == "none" and facts["all_above_median"] == "every"
    designs.loc[4, "O2"] = 2.5  # O2's own set now loses on O2 to O1's, and sits at the random median's side
    _, facts = ns.design_summary(designs, criteria=("O1", "O2"))
    assert facts["not_own_best"] == "O2" and facts["all_above_median"] == "every"
    designs.loc[4, "O1"] = 1.5  # below the random median of O1
    assert ns.design_summary(designs, criteria=("O1", "O2"))[1]["all_above_median"] == "not every"


def test_pose_count_facts_read_the_floors():
    columns = pd.MultiIndex.from_tuples([("selected", "floor"), ("random", "floor"), ("random", "lm")],
                                        names=["design", "estimator"])
    table = pd.DataFrame([[40.0, 400.0, 500.0], [20.0, 60.0, 70.0], [10.0, 30.0, 31.0], [5.0, 12.0, 13.0]],
                         index=pd.Index([8, 16, 32, 100], name="n_poses"), columns=columns)
    facts = ns.pose_count_facts(table, noise_std=0.01)  # sigma sqrt(3) = 17.3 um
    assert facts["floor8_selected_um"] == 40.0 and facts["floor8_random_um"] == 400.0
    assert facts["floor_max_random_um"] == 12.0 and facts["floor_max_selected_um"] == 5.0
    assert facts["equiv8"] == 32 and facts["equiv16"] == 100
    assert facts["n_noise_selected"] == 32 and facts["n_noise_random"] == 100
    facts = ns.pose_count_facts(table.drop(index=[8, 16]), noise_std=0.01)
    assert facts["equiv8"] == "n/a" and facts["equiv16"] == "n/a" and facts["floor8_selected_um"] == 10.0


def test_particle_comparison_runs_the_five_identifications_and_states_their_numbers(robot):
    ident, valid = simulate_campaign(robot, truth="realistic", n_identification=20, n_validation=20,
                                     noise="gaussian:0.01", rng=5)
    results, table = particle_comparison(robot, ident, valid, n_particles=60, n_particles_smc=60, rng=5)
    assert list(table.index) == list(PARTICLE_COMPARISON_KEYS) == list(results)
    assert table.index.name == "method" and not table["collapse warning"].isna().any()
    facts = particle_comparison_facts(robot, valid, results, table)
    assert set(facts) == {"rms_before", "smc_steps", "pf_median_ess", *PARTICLE_COMPARISON_KEYS.values()}
    for label, key in PARTICLE_COMPARISON_KEYS.items():
        assert float(facts[key]) == pytest.approx(table.loc[label, "validation RMS Δe vs truth [mm]"], abs=5e-5)
        assert len(facts[key].split(".")[1]) == 4
    assert float(facts["rms_ekf"]) < float(facts["rms_before"])  # calibration helps
    assert isinstance(facts["smc_steps"], int) and facts["smc_steps"] >= 1
