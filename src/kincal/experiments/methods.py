"""How each method of the experiments is called: its options and its random stream.

:func:`method_options` gives the options passed to :func:`kincal.calibration.calibrate`
for one label; :func:`method_rng` the label's own random stream, so adding a method
changes no other method's result.
"""

from __future__ import annotations

import math
import zlib

import numpy as np

from kincal.experiments.parameters import MEMOIR_EKF, MEMOIR_EKF_PF

__all__ = ["SMC_MAX_MOVES", "method_options", "method_rng"]

#: Largest number of Metropolis sweeps per tempering step of ``smc`` here (an upper bound:
#: from its Laplace start the sampler reaches λ = 1 in one or a few steps, with independent
#: moves accepted almost always, so the bound rarely binds).
SMC_MAX_MOVES = 5


def method_rng(seed: int, label: str) -> np.random.Generator:
    """The random stream of method ``label``: ``SeedSequence(seed, spawn_key=(1000, crc32(label)))``."""
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(1000, zlib.crc32(label.encode()))))


def method_options(label: str, config: dict) -> dict:
    """Options passed to :func:`~kincal.calibration.calibrate` for one method of the experiment.

    The memoir's pipeline uses its settings (P0, Q, R, particle count); every
    other method assumes the same Gaussian tracker noise R = ``ekf_r`` I3
    (σ = 0.01 mm by default) — none is told the true noise model.
    """
    sigma = math.sqrt(config["ekf_r"])
    noise = {"measurement_std": sigma}  # one option for every method
    ekf = {"p0": config["ekf_p0"], "q": config["ekf_q"], **noise}
    if label == MEMOIR_EKF:
        return ekf
    if label == MEMOIR_EKF_PF:
        options = {"ekf_method": MEMOIR_EKF, "ekf_options": ekf, "particle_method": config["particle_method"],
                   "n_particles": config["n_particles"], **noise}
        if config["particle_method"] == "pf-memoir":
            options["process_cov"] = config["ekf_q"]  # the memoir's U_k: its EKF's Q
        else:
            options["max_moves"] = SMC_MAX_MOVES
        return options
    if label == "smc":
        return {"n_particles": config["smc_particles"], "max_moves": SMC_MAX_MOVES, **noise}
    if label == "pf-memoir":
        return {"n_particles": config["n_particles"], "process_cov": config["ekf_q"], **noise}
    return dict(noise)
