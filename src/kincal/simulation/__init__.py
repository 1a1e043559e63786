"""Simulated laser-tracker campaigns, the memoir's procedure (III.3).

* :mod:`~kincal.simulation.configurations` — random joint configurations within
  the joint limits, rejected if in collision (floor, self, keep-out zone around
  the base, tracker beam) or if the SMR does not face the tracker, with
  workspace-coverage control ("small" and "large", Figures 19–20);
* :mod:`~kincal.simulation.noise` — laser-tracker measurement-noise models;
* :mod:`~kincal.simulation.truth` — the true deviations of the simulated arm;
* :mod:`~kincal.simulation.campaign` — all of it together:
  :func:`~kincal.simulation.campaign.simulate_campaign`.
"""

from kincal.simulation.campaign import simulate_campaign
from kincal.simulation.configurations import (
    Coverage,
    Workcell,
    check_configurations,
    coverage_region,
    default_workcell,
    link_segments,
    random_configurations,
    segment_distances,
)
from kincal.simulation.noise import NoiseModel, parse_noise
from kincal.simulation.truth import TRUTH_PRESETS, true_deviations

__all__ = [
    "Coverage",
    "NoiseModel",
    "TRUTH_PRESETS",
    "Workcell",
    "check_configurations",
    "coverage_region",
    "default_workcell",
    "link_segments",
    "parse_noise",
    "random_configurations",
    "segment_distances",
    "simulate_campaign",
    "true_deviations",
]
