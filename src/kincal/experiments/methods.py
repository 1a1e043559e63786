"""How each method of the experiments is called: its options and its random stream.

:func:`method_options` gives the options passed to :func:`kincal.calibration.calibrate`
for one label; :func:`method_rng` the label's own random stream, so adding a method
changes no other method's result.
"""

from __future__ import annotations

import math
import zlib

import numpy as np

from kincal.calibration.base import method_options as declared_options
from kincal.calibration.spec import IdentificationSpec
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

    Every method assumes the Gaussian noise R = ``ekf_r`` I3 (none is told the true model); the
    memoir's pipeline has P0 = ``ekf_p0`` I and Q = ``ekf_q`` I (``pf-memoir``'s random walk is
    that Q), the others the default prior and a static state.  Particle counts and smc's
    Metropolis bound go to the methods that declare them.
    """
    common = IdentificationSpec(measurement_std=math.sqrt(config["ekf_r"]))
    memoir = common.replace(prior_std=math.sqrt(config["ekf_p0"]), process_std=math.sqrt(config["ekf_q"]))
    spec = {MEMOIR_EKF: memoir, MEMOIR_EKF_PF: memoir,
            "pf-memoir": common.replace(process_std=memoir.process_std)}.get(label, common)
    options = {"spec": spec}
    particle = config["particle_method"] if label == MEMOIR_EKF_PF else label
    if label == MEMOIR_EKF_PF:
        options["particle_method"] = particle
    if "n_particles" in declared_options(particle):
        options["n_particles"] = config["smc_particles" if label == "smc" else "n_particles"]
    if "max_moves" in declared_options(particle):
        options["max_moves"] = SMC_MAX_MOVES
    return options
