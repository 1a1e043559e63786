"""The memoir's RS10N experiments (Chapter III.7), re-run: Table 3 and Figures 23–24.

One call, :func:`run_experiment`, does what the memoir's Schéma 2 and 3
describe — simulate a 100-pose laser-tracker campaign, identify the 24 DH
deviations with the memoir's EKF (``"ekf-memoir"``, P0 = Q = 1e-4 I,
R = 1e-4 I3), then run the particle filter initialised from the EKF result
(``"ekf+pf"``) — and, on the same data, the comparison methods (relinearised
EKF, UKF, tempered SMC, Levenberg–Marquardt).  It returns an
:class:`ExperimentResult` holding the datasets, every
:class:`~kincal.calibration.CalibrationResult`, Δe (III.24) before and after
calibration on the identification and validation poses, the noise floor,
the identifiability analysis and the regenerated Table 3.
:func:`write_outputs` writes ``table3.csv``, ``summary.csv``,
``estimates.csv``, ``metrics.json`` and the figures into an output folder.

Every method is called through :func:`kincal.calibration.calibrate` only, so
improvements of the methods reach these experiments without change here.

Random streams.  The campaign is :func:`~kincal.simulation.simulate_campaign`
with ``rng=seed`` (so the default seed, 20240601, gives exactly the canonical
campaign ``data/campaigns/rs10n-memoir``); each method gets its own stream
``SeedSequence(seed, spawn_key=(1000, crc32(label)))``, so adding a method to
``methods`` changes no other method's result.

Output folders.  A run never overwrites another run's results:
:func:`write_outputs` refuses a folder that already holds a result
(``metrics.json``, ``table3.csv``...) unless that result was produced with
exactly the same parameters (then its files are regenerated identically and
nothing is lost).  The pipeline (``kincal reproduce``, ``kincal
run-notebook``) gives every run a fresh, empty folder.  Files are written
into a hidden temporary folder first and moved into place at the end, so an
error leaves no half-written result.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import tempfile
import zlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from kincal import identifiability
from kincal.calibration import CalibrationResult, available_methods, calibrate
from kincal.dataset import Dataset
from kincal.metrics import delta_e, error_statistics, noise_floor
from kincal.model import CalibrationModel
from kincal.robot import Robot, rs10n

__all__ = [
    "DEFAULTS",
    "ExperimentResult",
    "OUTPUT_FILES",
    "check_output_dir",
    "check_parameters",
    "published_table3",
    "run_experiment",
    "write_outputs",
]

#: Default parameters: the memoir's experiments (Schéma 2 and 3).
DEFAULTS = {
    "seed": 20240601,
    "truth": "memoir",
    "n_identification": 100,
    "n_validation": 100,
    "noise": "gaussian:0.01",
    "smr_offset_mm": [30.0, 20.0, 50.0],
    "ekf_p0": 1e-4,
    "ekf_q": 1e-4,
    "ekf_r": 1e-4,
    "particle_method": "pf-memoir",
    "n_particles": 1000,
    "smc_particles": 200,
    "methods": ["ekf", "ukf", "smc", "lm"],
}

#: Labels of the memoir's two experiments.
MEMOIR_EKF, MEMOIR_EKF_PF = "ekf-memoir", "ekf+pf"

#: Particle methods the memoir's pipeline can end with (``"ekf+pf"``'s ``particle_method``).
PARTICLE_METHODS = ("pf-memoir", "smc")

#: Files :func:`write_outputs` writes (figures in PNG and SVG).  All but
#: ``timings.json`` (wall-clock times) are byte-identical for the same parameters.
OUTPUT_FILES = ("table3.csv", "summary.csv", "estimates.csv", "metrics.json", "timings.json")

#: The memoir's Table 3, as published.

#: Table 3 quantities: column stem, DH letter, unit.
_QUANTITIES = (("dalpha", "alpha", "rad"), ("da", "a", "mm"), ("dd", "d", "mm"), ("dtheta", "theta", "rad"))

#: Largest number of Metropolis sweeps per tempering step of ``smc`` here (an upper bound:
#: from its Laplace start the sampler reaches λ = 1 in one or a few steps, with independent
#: moves accepted almost always, so the bound rarely binds).
SMC_MAX_MOVES = 5


# ---------------------------------------------------------------------------
# Parameters
# ---------------------------------------------------------------------------


def _integer(name: str, value, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer, float)):
        raise ValueError(f"{name} must be an integer, got {value!r}")
    if isinstance(value, float) and not value.is_integer():
        raise ValueError(f"{name} must be an integer, got {value!r}")
    if int(value) < minimum:
        raise ValueError(f"{name} must be at least {minimum}, got {value!r}")
    return int(value)


def _positive(name: str, value, *, zero_ok: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ValueError(f"{name} must be a number, got {value!r}")
    v = float(value)
    if not math.isfinite(v) or v < 0 or (v == 0 and not zero_ok):
        raise ValueError(f"{name} must be {'non-negative' if zero_ok else 'positive'} and finite, got {value!r}")
    return v


def check_parameters(
    seed=DEFAULTS["seed"],
    truth=DEFAULTS["truth"],
    n_identification=DEFAULTS["n_identification"],
    n_validation=DEFAULTS["n_validation"],
    noise=DEFAULTS["noise"],
    smr_offset_mm=DEFAULTS["smr_offset_mm"],
    ekf_p0=DEFAULTS["ekf_p0"],
    ekf_q=DEFAULTS["ekf_q"],
    ekf_r=DEFAULTS["ekf_r"],
    particle_method=DEFAULTS["particle_method"],
    n_particles=DEFAULTS["n_particles"],
    smc_particles=DEFAULTS["smc_particles"],
    methods=DEFAULTS["methods"],
) -> dict:
    """Validate the parameters of ``notebooks/04_rs10n_experiments`` before anything runs.

    The pipeline calls it (notebook metadata ``kincal.validator``) with the
    final parameters; :func:`run_experiment` calls it too.  Cheap: no
    simulation, no calibration.

    Returns
    -------
    dict
        The normalised parameters (ints, floats, lists).

    Raises
    ------
    ValueError
        Naming the parameter at fault: unknown truth preset or noise model,
        counts below their minimum (``n_identification`` ≥ 8: 24 parameters,
        3 equations per pose), a non-finite or malformed SMR offset, a
        non-positive EKF variance, an unknown or repeated method.
    """
    from kincal.simulation import parse_noise
    from kincal.simulation.truth import TRUTH_PRESETS

    out = {"seed": _integer("seed", seed, 0)}
    if truth not in TRUTH_PRESETS:
        raise ValueError(f"truth must be one of {', '.join(TRUTH_PRESETS)}, got {truth!r}")
    out["truth"] = truth
    out["n_identification"] = _integer("n_identification", n_identification, 8)
    out["n_validation"] = _integer("n_validation", n_validation, 1)
    if not isinstance(noise, str):
        raise ValueError(f"noise must be a spec string such as 'gaussian:0.01', got {noise!r}")
    try:
        out["noise"] = parse_noise(noise).spec
    except ValueError as exc:
        raise ValueError(f"noise: {exc}") from None
    try:
        smr = np.asarray(smr_offset_mm, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"smr_offset_mm must be 3 numbers [mm], got {smr_offset_mm!r}") from None
    if isinstance(smr_offset_mm, (str, bytes)) or smr.shape != (3,) or not np.all(np.isfinite(smr)):
        raise ValueError(f"smr_offset_mm must be 3 finite numbers [mm] (x, y, z in the flange frame), got {smr_offset_mm!r}")
    if np.linalg.norm(smr) > 1000.0:
        raise ValueError(f"smr_offset_mm is {np.linalg.norm(smr):.0f} mm from the flange: the offset is in mm "
                         f"(an SMR nest sits within centimetres of the flange), got {smr_offset_mm!r}")
    out["smr_offset_mm"] = smr.tolist()
    out["ekf_p0"] = _positive("ekf_p0", ekf_p0)
    out["ekf_q"] = _positive("ekf_q", ekf_q, zero_ok=True)
    out["ekf_r"] = _positive("ekf_r", ekf_r)
    if particle_method not in PARTICLE_METHODS:
        raise ValueError(f"particle_method must be one of {', '.join(PARTICLE_METHODS)}, got {particle_method!r}")
    out["particle_method"] = particle_method
    out["n_particles"] = _integer("n_particles", n_particles, 10)
    out["smc_particles"] = _integer("smc_particles", smc_particles, 10)
    if isinstance(methods, str) or not isinstance(methods, (list, tuple)):
        raise ValueError(f"methods must be a list of method names, got {methods!r}")
    known = available_methods()
    for m in methods:
        if m in (MEMOIR_EKF, MEMOIR_EKF_PF):
            raise ValueError(f"methods: {m!r} is the memoir's pipeline, which always runs; list only the comparison methods")
        if m not in known:
            raise ValueError(f"methods: unknown method {m!r}; available: {', '.join(k for k in known if k not in (MEMOIR_EKF, MEMOIR_EKF_PF))}")
    repeated = sorted({m for m in methods if list(methods).count(m) > 1})
    if repeated:
        raise ValueError(f"methods: repeated {', '.join(repeated)}")
    out["methods"] = list(methods)
    return out


def _method_rng(seed: int, label: str) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(1000, zlib.crc32(label.encode()))))


def method_options(label: str, config: dict) -> dict:
    """Options passed to :func:`~kincal.calibration.calibrate` for one method of the experiment.

    One :class:`~kincal.calibration.spec.IdentificationSpec` vocabulary for
    every method.  Every method assumes the same Gaussian tracker noise
    R = ``ekf_r`` I3 (σ = 0.01 mm by default) — none is told the true noise
    model.  The memoir's pipeline runs with the memoir's settings
    (:data:`~kincal.calibration.spec.MEMOIR` with the configured P0 = ``ekf_p0`` I
    and Q = ``ekf_q`` I: σ = 0.01 by default), and ``pf-memoir``'s random walk
    U_k is that Q; every other method keeps the one default prior and a
    static state.  Particle counts (and smc's Metropolis bound) go to the
    methods that declare them.
    """
    from kincal.calibration.base import method_options as declared
    from kincal.calibration.spec import IdentificationSpec

    common = IdentificationSpec(measurement_std=math.sqrt(config["ekf_r"]))
    memoir = common.replace(prior_std=math.sqrt(config["ekf_p0"]), process_std=math.sqrt(config["ekf_q"]))
    spec = {MEMOIR_EKF: memoir, MEMOIR_EKF_PF: memoir,
            "pf-memoir": common.replace(process_std=memoir.process_std)}.get(label, common)
    options = {"spec": spec}
    particle = config["particle_method"] if label == MEMOIR_EKF_PF else label
    if label == MEMOIR_EKF_PF:
        options["particle_method"] = particle
    if "n_particles" in declared(particle):
        options["n_particles"] = config["smc_particles" if label == "smc" else "n_particles"]
    if "max_moves" in declared(particle):
        options["max_moves"] = SMC_MAX_MOVES
    return options


# ---------------------------------------------------------------------------
# Result
# ---------------------------------------------------------------------------


@dataclass(eq=False)
class ExperimentResult:
    """Everything one run of the memoir's experiments produced.

    Attributes
    ----------
    config : dict
        Normalised parameters (:func:`check_parameters`).
    robot : Robot
        Nominal RS10N with the configured SMR offset.
    identification, validation : Dataset
        The simulated campaign (measured and true positions, truth).
    truth : ndarray, shape (24,)
        True deviations [rad, mm], order (III.8).
    results : dict of str to CalibrationResult
        ``"ekf-memoir"``, ``"ekf+pf"``, then ``config["methods"]`` in order.
    delta_e : dict
        ``delta_e[set][label]`` Δe (III.24) per pose against the measured
        positions [mm], shape (M,), ``set`` in {"identification",
        "validation"}, ``label`` "before" (nominal) or a method label;
        ``delta_e_truth`` the same against the noise-free positions.
    floor : dict
        Noise floor (:func:`~kincal.metrics.noise_floor` at the truth, with
        the true noise covariance): ``validation_rms_vs_truth``,
        ``validation_rms_vs_measured``, ``identification_rms_vs_truth``,
        ``identification_rms_vs_measured`` [mm].
    identifiability : dict
        ``"nominal"`` and ``"truth"``: :class:`~kincal.identifiability.Identifiability`
        of the identification Jacobian at nominal and at the true arm.
    linearisation : dict
        ``|K(X_N + X) − K(X_N) − J X|`` over the identification poses at the true
        deviations X [mm]: ``median``, ``max``, ``per_pose`` (M,).
    """

    config: dict
    robot: Robot
    identification: Dataset
    validation: Dataset
    truth: np.ndarray
    results: dict
    delta_e: dict
    delta_e_truth: dict
    floor: dict
    identifiability: dict
    linearisation: dict
    _table3: object = field(default=None, repr=False)

    # ----------------------------------------------------------------- tables
    @property
    def names(self) -> tuple:
        return self.robot.parameter_names

    @property
    def units(self) -> tuple:
        return self.robot.parameter_units

    @property
    def labels(self) -> list[str]:
        return list(self.results)

    def table3(self):
        """Table 3 in the memoir's layout, full precision (pandas DataFrame).

        Index ``joint`` 1–6; row i holds Δα_{i-1}, Δa_{i-1}, Δd_i, Δθ_i (rad,
        mm).  Columns ``ekf_*`` (the memoir's EKF), ``ekfpf_*`` (EKF+PF),
        ``truth_*`` (the simulated arm) and ``published_ekf_*``,
        ``published_ekfpf_*`` (the memoir's printed values), each with the
        stems ``dalpha_rad, da_mm, dd_mm, dtheta_rad``.
        """
        import pandas as pd

        if self._table3 is not None:
            return self._table3.copy()
        n = self.robot.n_joints
        index = pd.Index(range(1, n + 1), name="joint")
        columns = {}

        def block(prefix, vector):
            by_name = dict(zip(self.names, vector))
            for stem, letter, unit in _QUANTITIES:
                offset = 1 if letter in ("alpha", "a") else 0
                columns[f"{prefix}_{stem}_{unit}"] = [by_name[f"{letter}{i - offset}"] for i in index]

        block("ekf", self.results[MEMOIR_EKF].estimate)
        block("ekfpf", self.results[MEMOIR_EKF_PF].estimate)
        block("truth", self.truth)
        published = published_table3()
        for stem, _, unit in _QUANTITIES:
            columns[f"published_ekf_{stem}_{unit}"] = published[f"ekf_{stem}_{unit}"].to_numpy()
        for stem, _, unit in _QUANTITIES:
            columns[f"published_ekfpf_{stem}_{unit}"] = published[f"ekf_pf_{stem}_{unit}"].to_numpy()
        self._table3 = pd.DataFrame(columns, index=index)
        return self._table3.copy()

    def rendered_table3(self, decimals: int = 4, groups=("ekf", "ekfpf", "truth", "published_ekf", "published_ekfpf")):
        """Table 3 as displayed: rounded to the memoir's 4 decimals, grouped columns.

        Parameters
        ----------
        decimals : int
            Decimals shown (the memoir prints 4).
        groups : sequence of str
            Column groups to show, from ``ekf``, ``ekfpf`` (regenerated), ``truth``,
            ``published_ekf``, ``published_ekfpf``; the book shows the regenerated pair in
            the memoir's layout and the truth and published columns in a second table.
        """
        import pandas as pd

        t = self.table3()
        keep = [c for c in t.columns if any(c.startswith(g + "_") and c[len(g) + 1:] in
                                            ("dalpha_rad", "da_mm", "dd_mm", "dtheta_rad") for g in groups)]
        t = t[keep]
        groups = {"ekf": "EKF (regenerated)", "ekfpf": "EKF+PF (regenerated)", "truth": "truth (simulated arm)",
                  "published_ekf": "EKF (published)", "published_ekfpf": "EKF+PF (published)"}
        quantity = {"dalpha_rad": "Δα [rad]", "da_mm": "Δa [mm]", "dd_mm": "Δd [mm]", "dtheta_rad": "Δθ [rad]"}
        tuples = []
        for column in t.columns:
            for prefix in sorted(groups, key=len, reverse=True):
                if column.startswith(prefix + "_") and column[len(prefix) + 1:] in quantity:
                    tuples.append((groups[prefix], quantity[column[len(prefix) + 1:]]))
                    break
        out = t.round(decimals)
        out.columns = pd.MultiIndex.from_tuples(tuples)
        return out

    def estimates(self):
        """Every method's estimate and standard deviation per parameter, with the truth (DataFrame)."""
        import pandas as pd

        data = {"unit": list(self.units), "truth": self.truth}
        for label, res in self.results.items():
            data[label] = res.estimate
            data[f"{label}_std"] = res.std if res.std is not None else np.full(len(self.names), np.nan)
        return pd.DataFrame(data, index=pd.Index(self.names, name="parameter"))

    def summary(self):
        """Δe statistics per method (rows) on both sets, against measured and true positions [mm].

        Columns ``{set}_{mean,rms,max}_mm`` against the measured positions
        (what a tracker shows), ``{set}_truth_{mean,rms,max}_mm`` against the
        noise-free ones.  The last row, ``noise floor``, holds the RMS an
        efficient (least-squares) estimator would reach.
        """
        import pandas as pd

        rows = {}
        for label in ["before", *self.results]:
            row = {}
            for group in ("identification", "validation"):
                for ref, errors in (("", self.delta_e), ("truth_", self.delta_e_truth)):
                    stats = error_statistics(errors[group][label])
                    for key in ("mean", "rms", "max"):
                        row[f"{group}_{ref}{key}_mm"] = stats[key]
            rows[label] = row
        floor = {k: np.nan for k in next(iter(rows.values()))}
        for group in ("identification", "validation"):
            floor[f"{group}_rms_mm"] = self.floor[f"{group}_rms_vs_measured"]
            floor[f"{group}_truth_rms_mm"] = self.floor[f"{group}_rms_vs_truth"]
        rows["noise floor"] = floor
        frame = pd.DataFrame.from_dict(rows, orient="index")
        frame.index.name = "method"
        return frame

    # ----------------------------------------------------------- conclusions
    def identifiable_error(self, label: str, *, rtol: float = 1e-2) -> dict:
        """Estimate minus truth on the well-identified directions, in units of its stated σ.

        The identification Jacobian at the *true* arm is analysed with a
        relative singular-value cut ``rtol`` (scaled columns): at nominal
        ``Δd2 − Δd3`` is exactly unidentifiable; at the memoir's deviations
        ``Δα2`` tilts axis 3 and that direction becomes *weakly* identifiable
        (s/s_max ≈ 1e-3), a direction no method's first-order covariance
        describes well.  ``rtol = 1e-2`` keeps the 23 directions the data
        determine and drops that one.  In the kept orthonormal (scaled)
        basis ``V``, ``z_i = (Vᵀ D⁻¹ (x̂ − x))_i / sqrt((Vᵀ D⁻¹ C D⁻¹ V)_ii)``.

        Returns
        -------
        dict
            ``z`` (r,), ``max_abs_z``, ``chi2`` (Mahalanobis², r degrees of
            freedom), ``rank`` r, or ``None`` values for a method without covariance.
        """
        res = self.results[label]
        J = CalibrationModel(self.robot, self.identification.joints).jacobian(self.truth)
        info = identifiability.analyse(J, self.names, rtol=rtol)
        V, D = info.identifiable_basis, info.scale
        if res.covariance is None:
            return {"z": None, "max_abs_z": None, "chi2": None, "rank": info.rank}
        y = V @ ((res.estimate - self.truth) / D)
        C = V @ (res.covariance / np.outer(D, D)) @ V.T
        std = np.sqrt(np.clip(np.diag(C), 0.0, None))
        with np.errstate(divide="ignore", invalid="ignore"):
            z = np.where(std > 0, y / std, np.inf)
        try:
            chi2 = float(y @ np.linalg.solve(C, y))
        except np.linalg.LinAlgError:
            chi2 = float("inf")
        return {"z": z, "max_abs_z": float(np.max(np.abs(z))), "chi2": chi2, "rank": int(info.rank)}

    def best_method(self) -> str:
        """Label of the method with the smallest validation RMS Δe against the true positions."""
        return min(self.results, key=lambda k: error_statistics(self.delta_e_truth["validation"][k])["rms"])

    def validation_rms(self, label: str, *, truth: bool = True) -> float:
        errors = self.delta_e_truth if truth else self.delta_e
        return error_statistics(errors["validation"][label])["rms"]

    def conclusions(self) -> dict:
        """Numbers and sentence fragments, chosen from the numbers, for the chapter's prose.

        Every entry is computed, so the text stays true when the parameters change.
        """
        c = {}
        ekf, pf = self.validation_rms(MEMOIR_EKF), self.validation_rms(MEMOIR_EKF_PF)
        before = self.validation_rms("before")
        best = self.best_method()
        floor = self.floor["validation_rms_vs_truth"]
        c["noise"] = self.config["noise"]
        c["before_rms_mm"] = before
        c["ekf_rms_mm"] = ekf
        c["ekfpf_rms_mm"] = pf
        c["ekfpf_over_ekf"] = pf / ekf
        c["best_method"] = best
        c["best_rms_mm"] = self.validation_rms(best)
        c["floor_rms_mm"] = floor
        c["best_over_floor"] = self.validation_rms(best) / floor if floor > 0 else float("nan")
        c["ekf_over_floor"] = ekf / floor if floor > 0 else float("nan")
        if pf < 0.95 * ekf:
            c["claim_verdict"] = "holds: the particle filter reduces the EKF's validation error"
        elif pf <= 1.05 * ekf:
            c["claim_verdict"] = "does not hold: the particle filter leaves the EKF's validation error essentially unchanged"
        else:
            c["claim_verdict"] = "fails: the particle filter makes the EKF's validation error worse"
        c["claim_holds"] = bool(pf < 0.95 * ekf)
        c["ekf_improves"] = bool(ekf < before)
        c["ekf_verdict"] = ("improves on the nominal model" if ekf < 0.95 * before else
                            "does not improve on the nominal model")
        ratio = c["best_over_floor"]
        if not math.isfinite(ratio):
            c["best_verdict"] = f"`{best}` has the smallest validation error (the noise has no finite variance, so no floor)"
        elif ratio < 1.5:
            c["best_verdict"] = (f"`{best}` is at the noise floor ({ratio:.2f} × the expected floor; one campaign's "
                                 "error scatters around that expectation)")
        else:
            c["best_verdict"] = f"`{best}` has the smallest validation error but stays {ratio:.1f} × above the noise floor"
        z = self.identifiable_error(best)
        c["best_max_abs_z"] = z["max_abs_z"]
        c["best_rank_z"] = z["rank"]
        c["best_within_4sigma"] = bool(z["max_abs_z"] is not None and z["max_abs_z"] < 4)
        c["best_z_verdict"] = (
            f"within {z['max_abs_z']:.1f} of its stated standard deviations of the truth on each of the "
            f"{z['rank']} well-identified directions" if c["best_within_4sigma"] else
            "further from the truth than its stated uncertainty allows on some well-identified direction "
            f"(largest |error|/σ = {z['max_abs_z']:.1f})" if z["max_abs_z"] is not None else "without a covariance to check")
        from kincal.simulation import parse_noise

        model = parse_noise(self.config["noise"]).describe()["model"]
        c["noise_kind"] = "Gaussian" if model in ("gaussian", "tracker") else f"non-Gaussian ({model})"
        pf_res = self.results[MEMOIR_EKF_PF]
        d = pf_res.diagnostics
        if self.config["particle_method"] == "pf-memoir":
            c["pf_collapsed"] = bool(d.get("collapsed"))
            c["pf_min_distinct"] = d.get("min_distinct")
            few = d.get("min_distinct")
            c["pf_verdict"] = (
                f"collapses: at some step only {few} distinct particle{'s' if few != 1 else ''} of "
                f"{self.config['n_particles']} survive{'s' if few == 1 else ''}, so the estimate is the EKF "
                "estimate plus a random walk, not a posterior mean"
                if d.get("collapsed") else "stays diverse (no step leaves fewer than "
                f"{self.config['n_particles'] // 100} distinct particles)")
        else:
            c["pf_collapsed"] = False
            c["pf_min_distinct"] = None
            c["pf_verdict"] = "stays diverse: the tempered SMC sampler moves its particles at every step"
        better = [(k, self.validation_rms(k)) for k in self.results if k not in (MEMOIR_EKF, MEMOIR_EKF_PF)
                  and self.validation_rms(k) < 0.95 * ekf]
        c["improvers_text"] = (
            "what does reduce it on the same data is " + ", ".join(f"`{k}` ({v:.3g} mm)" for k, v in sorted(better, key=lambda kv: kv[1]))
            if better else "none of the comparison methods does better than the memoir's EKF on these data")
        # Table 3 against the published values and the truth.
        t = self.table3()
        stems = [f"{s}_{u}" for s, _, u in _QUANTITIES]
        mm = [s for s in stems if s.endswith("_mm")]
        rad = [s for s in stems if s.endswith("_rad")]
        for key, prefix, ref in (("ekf_vs_published", "ekf", "published_ekf"), ("ekfpf_vs_published", "ekfpf", "published_ekfpf"),
                                 ("ekf_vs_truth", "ekf", "truth"), ("ekfpf_vs_truth", "ekfpf", "truth")):
            diff = {s: (t[f"{prefix}_{s}"] - t[f"{ref}_{s}"]).abs().max() for s in stems}
            c[f"{key}_max_mm"] = float(max(diff[s] for s in mm))
            c[f"{key}_max_rad"] = float(max(diff[s] for s in rad))
        gap = {s: (t[f"published_ekf_{s}"] - t[f"published_ekfpf_{s}"]).abs().max() for s in stems}
        c["published_gap_max_mm"] = float(max(gap[s] for s in mm))
        c["published_gap_max_rad"] = float(max(gap[s] for s in rad))
        reproduced = c["ekf_vs_published_max_mm"] < 0.05 and c["ekf_vs_published_max_rad"] < 0.005
        c["ekf_reproduced"] = bool(reproduced)
        c["ekf_reproduced_verdict"] = ("reproduces the published EKF column" if reproduced else
                                       "does not reproduce the published EKF column")
        # Identifiability.
        nominal = self.identifiability["nominal"]
        c["rank_nominal"] = int(nominal.rank)
        c["null_directions"] = nominal.null_directions()
        c["null_text"] = ", ".join(f"Δ({d})" for d in c["null_directions"]) or "none"
        c["theta6_visible"] = not any(dir_.strip() == "theta6" for dir_ in c["null_directions"])
        c["theta6_verdict"] = (
            "the SMR sits off the joint-6 axis, so Δθ6 moves the measured point and is identified"
            if c["theta6_visible"] else
            "the SMR sits on the joint-6 axis, so Δθ6 moves no measured point and cannot be identified")
        c["rank_truth"] = int(self.identifiability["truth"].rank)
        at_truth = self.identifiability["truth"]
        c["weakest_truth"] = at_truth.weakest_direction()
        sv = at_truth.singular_values[: at_truth.rank]
        c["weakest_truth_ratio"] = float(sv[-1] / sv[-2]) if sv.size >= 2 else float("nan")
        c["d2_plus_d3_truth"] = float(self.truth[self.names.index("d2")] + self.truth[self.names.index("d3")])
        ekf_est = self.results[MEMOIR_EKF].estimate
        c["d2_plus_d3_ekf"] = float(ekf_est[self.names.index("d2")] + ekf_est[self.names.index("d3")])
        # The memoir's tuning against the truth's size.
        units = np.asarray(self.units)
        sigma0 = math.sqrt(self.config["ekf_p0"])
        c["p0_sigma"] = sigma0
        c["truth_max_mm"] = float(np.abs(self.truth[units == "mm"]).max()) if np.any(units == "mm") else 0.0
        c["truth_max_rad"] = float(np.abs(self.truth[units == "rad"]).max()) if np.any(units == "rad") else 0.0
        c["truth_mm_in_prior_sigma"] = c["truth_max_mm"] / sigma0
        c["truth_rad_in_prior_sigma"] = c["truth_max_rad"] / sigma0
        c["tuning_verdict"] = (
            f"the prior puts the largest true length deviation {c['truth_mm_in_prior_sigma']:.0f} σ away"
            if c["truth_mm_in_prior_sigma"] > 5 else "the prior is wide enough for the true deviations")
        # Linearisation at the truth's size against the noise.
        c["linearisation_median_mm"] = float(self.linearisation["median"])
        c["linearisation_max_mm"] = float(self.linearisation["max"])
        noise_sigma = math.sqrt(self.config["ekf_r"])
        c["linearisation_over_noise"] = c["linearisation_median_mm"] / noise_sigma
        c["linearisation_verdict"] = (
            f"the linearisation at nominal errs by {c['linearisation_median_mm']:.2g} mm (median) — "
            f"{c['linearisation_over_noise']:.0f} times the tracker noise the filter is told about"
            if c["linearisation_over_noise"] > 3 else
            f"the linearisation error ({c['linearisation_median_mm']:.2g} mm median) is below the noise")
        return c

    def metrics(self) -> dict:
        """Machine-readable record of the run (JSON-ready)."""
        from kincal.jsonable import to_jsonable

        summary = self.summary()
        methods = {}
        for label, res in self.results.items():
            entry = {"method": res.method, "options": to_jsonable(res.options),
                     "estimate": dict(zip(self.names, map(float, res.estimate))),
                     "std": None if res.std is None else dict(zip(self.names, map(float, res.std))),
                     "delta_e_mm": {k: _finite(v) for k, v in summary.loc[label].items()}}
            ie = self.identifiable_error(label)
            entry["identifiable_error"] = {"max_abs_z": ie["max_abs_z"], "chi2": ie["chi2"], "rank": ie["rank"]}
            warnings = res.diagnostics.get("warnings")
            if warnings:
                entry["warnings"] = to_jsonable(warnings)
            methods[label] = entry
        conclusions = self.conclusions()
        return to_jsonable({
            "schema": "kincal-experiment/1",
            "config": self.config,
            "robot": self.robot.name,
            "truth": dict(zip(self.names, map(float, self.truth))),
            "noise_floor_mm": self.floor,
            "delta_e_before_mm": {k: _finite(v) for k, v in summary.loc["before"].items()},
            "methods": methods,
            "identifiability": {k: v.as_dict() for k, v in self.identifiability.items()},
            "linearisation_error_mm": {"median": float(self.linearisation["median"]), "max": float(self.linearisation["max"])},
            "conclusions": {k: (v if not isinstance(v, float) else _finite(v)) for k, v in conclusions.items()},
        })


def _finite(value):
    value = float(value)
    return value if math.isfinite(value) else None


def published_table3(path=None):
    """The memoir's Table 3 as published (:func:`kincal.published.table3`), indexed by joint.

    ``path``: another CSV in the same layout instead of the shipped one.
    """
    import pandas as pd

    from kincal.published import table3

    if path is None:
        return table3()
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"published Table 3 not found: {path}")
    return pd.read_csv(path, index_col="joint")


# ---------------------------------------------------------------------------
# Running
# ---------------------------------------------------------------------------


def _noise_covariances(noise_model, dataset: Dataset, tracker) -> np.ndarray:
    """Per-pose, per-axis noise variances (M, 3) [mm²] of the simulated tracker."""
    return np.broadcast_to(noise_model.std(dataset.true_positions, tracker) ** 2, dataset.true_positions.shape)


def _floor(robot, identification, validation, truth, noise_model, tracker) -> dict:
    """Noise floor with the true noise variances (heteroscedastic: whitened Jacobians)."""
    J = CalibrationModel(robot, identification.joints).jacobian(truth)
    Jv = CalibrationModel(robot, validation.joints).jacobian(truth)
    var_i = _noise_covariances(noise_model, identification, tracker)
    var_v = _noise_covariances(noise_model, validation, tracker)
    if not (np.all(np.isfinite(var_i)) and np.all(np.isfinite(var_v))):
        nan = float("nan")
        return {"validation_rms_vs_truth": nan, "validation_rms_vs_measured": nan,
                "identification_rms_vs_truth": nan, "identification_rms_vs_measured": nan,
                "note": "the noise has no finite variance: no least-squares floor"}
    Jw = J / np.sqrt(var_i)[..., None]  # whitened: R = I
    val = noise_floor(Jw, Jv, np.eye(3), R_validation=np.diag(var_v.mean(axis=0)))
    ident = noise_floor(Jw, J, np.eye(3), R_validation=np.diag(var_i.mean(axis=0)))
    ms_ident = ident["rms_vs_truth"] ** 2
    return {
        "validation_rms_vs_truth": val["rms_vs_truth"],
        "validation_rms_vs_measured": val["rms_vs_measured"],
        "identification_rms_vs_truth": ident["rms_vs_truth"],
        # residual of a least-squares fit: E‖y − ŷ‖²/M = tr(R) − E‖J(x̂ − x)‖²/M
        "identification_rms_vs_measured": float(np.sqrt(max(np.trace(np.diag(var_i.mean(axis=0))) - ms_ident, 0.0))),
        "note": "least-squares (Cramér–Rao for Gaussian noise) floor with the simulated noise's variance",
    }


def _linearisation(robot, joints, x) -> dict:
    model = CalibrationModel(robot, joints)
    exact = model.errors(x)  # K(X_N + x) − K(X_N), (M, 3)
    linear = model.jacobian(np.zeros(model.n_params)) @ x  # (M, 3)
    per_pose = np.linalg.norm(exact - linear, axis=-1)
    return {"median": float(np.median(per_pose)), "max": float(per_pose.max()), "per_pose": per_pose}


def run_experiment(**parameters) -> ExperimentResult:
    """Run the memoir's experiments (Schéma 2 and 3) and the comparison methods.

    Parameters
    ----------
    **parameters
        Those of :data:`DEFAULTS` (missing ones take their default):
        ``seed``; ``truth`` preset; ``n_identification``, ``n_validation``;
        ``noise`` spec (:func:`~kincal.simulation.parse_noise`);
        ``smr_offset_mm`` (3,) [mm]; ``ekf_p0``, ``ekf_q``, ``ekf_r`` (the
        memoir's P0 = p0 I, Q = q I, R = r I3); ``particle_method`` and
        ``n_particles`` of ``"ekf+pf"``; ``smc_particles`` of the ``smc``
        comparison; ``methods``, the comparison methods.

    Returns
    -------
    ExperimentResult

    Raises
    ------
    ValueError
        From :func:`check_parameters`, before any computation.
    """
    from kincal.simulation import parse_noise, simulate_campaign
    from kincal.simulation.configurations import default_workcell

    unknown = sorted(set(parameters) - set(DEFAULTS))
    if unknown:
        raise TypeError(f"run_experiment: unknown parameter(s) {', '.join(unknown)}; known: {', '.join(DEFAULTS)}")
    config = check_parameters(**{**DEFAULTS, **parameters})
    robot = rs10n().replace(smr=np.asarray(config["smr_offset_mm"], dtype=float))
    noise_model = parse_noise(config["noise"])
    identification, validation = simulate_campaign(
        robot, truth=config["truth"], n_identification=config["n_identification"],
        n_validation=config["n_validation"], noise=noise_model, rng=config["seed"])
    truth = robot.deviations_from_dict(identification.truth["deviations"])
    tracker = default_workcell(robot).tracker_position

    results: dict[str, CalibrationResult] = {}
    for label in (MEMOIR_EKF, MEMOIR_EKF_PF, *config["methods"]):
        results[label] = calibrate(robot, identification, label, rng=_method_rng(config["seed"], label),
                                   **method_options(label, config))

    errors, errors_truth = {}, {}
    for group, data in (("identification", identification), ("validation", validation)):
        model = CalibrationModel(robot, data.joints)
        predicted = {"before": model.nominal_positions}
        predicted.update({label: model.positions(res.estimate) for label, res in results.items()})
        errors[group] = {k: delta_e(p, data.positions) for k, p in predicted.items()}
        errors_truth[group] = {k: delta_e(p, data.true_positions) for k, p in predicted.items()}

    J0 = CalibrationModel(robot, identification.joints).jacobian()
    Jt = CalibrationModel(robot, identification.joints).jacobian(truth)
    return ExperimentResult(
        config=config, robot=robot, identification=identification, validation=validation, truth=truth,
        results=results, delta_e=errors, delta_e_truth=errors_truth,
        floor=_floor(robot, identification, validation, truth, noise_model, tracker),
        identifiability={"nominal": identifiability.analyse(J0, robot.parameter_names),
                         "truth": identifiability.analyse(Jt, robot.parameter_names)},
        linearisation=_linearisation(robot, identification.joints, truth),
    )


# ---------------------------------------------------------------------------
# Writing
# ---------------------------------------------------------------------------


def _previous_config(folder: Path):
    metrics = folder / "metrics.json"
    if not metrics.exists():
        return None
    try:
        return json.loads(metrics.read_text(encoding="utf-8")).get("config")
    except (OSError, ValueError):
        return "unreadable"


def check_output_dir(output_dir, config: dict | None = None, *, figures=("figure23", "figure24")) -> Path:
    """Refuse an output folder that holds another run's results; return it as a Path.

    Accepted: a folder that does not exist or holds none of this
    experiment's output files (the pipeline's fresh ``RUN/results/<name>``),
    or one whose ``metrics.json`` records exactly ``config`` (a rerun with
    the same parameters regenerates the same files).  Anything else raises
    ``FileExistsError`` naming the folder and the files, before any computation.

    Parameters
    ----------
    output_dir : str or os.PathLike
    config : dict, optional
        The normalised parameters of the run about to write
        (:func:`check_parameters`); ``None`` accepts only a folder without results.
    figures : sequence of str
        Figure stems (PNG and SVG) the run writes.
    """
    folder = Path(output_dir)
    if folder.exists() and not folder.is_dir():
        raise FileExistsError(f"output_dir {str(folder)!r} is a file, not a folder")
    names = list(OUTPUT_FILES) + [f"{f}.{ext}" for f in figures for ext in ("png", "svg")]
    present = [n for n in names if (folder / n).exists()]
    if not present:
        return folder
    previous = _previous_config(folder)
    if config is not None and previous == json.loads(json.dumps(config)):
        return folder
    reason = ("made with other parameters" if isinstance(previous, dict) else
              "whose parameters are unknown" if previous is None else "with an unreadable metrics.json")
    raise FileExistsError(
        f"output_dir {str(folder)!r} already holds a result {reason} ({', '.join(present)}); "
        "a run never overwrites another run's results: choose a new output_dir (kincal run-notebook "
        "gives each run its own folder) or delete that one"
    )


def write_outputs(result: ExperimentResult, output_dir, *, figures: dict | None = None) -> list[Path]:
    """Write the run's tables, metrics and figures into ``output_dir``, all or nothing.

    Files: ``table3.csv`` (full precision), ``summary.csv``,
    ``estimates.csv``, ``metrics.json``, ``timings.json`` (run times, the
    only file that differs between identical runs) and, for each ``{stem: figure}`` of
    ``figures``, ``stem.png`` and ``stem.svg`` (through
    :func:`kincal.plotting.save_figure`).  Everything is written to a hidden
    temporary folder inside ``output_dir`` and moved into place at the end.

    Returns
    -------
    list of pathlib.Path
        Files written.

    Raises
    ------
    FileExistsError
        See :func:`check_output_dir`.
    """
    from kincal.plotting import save_figure

    figures = dict(figures or {})
    folder = check_output_dir(output_dir, result.config, figures=tuple(figures))
    folder.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(dir=folder, prefix=".writing-"))
    try:
        result.table3().to_csv(staging / "table3.csv")
        result.summary().to_csv(staging / "summary.csv")
        result.estimates().to_csv(staging / "estimates.csv")
        timings = {label: float(res.run_time_s) for label, res in result.results.items()}
        (staging / "timings.json").write_text(json.dumps({"run_time_s": timings}, indent=2) + "\n", encoding="utf-8")
        (staging / "metrics.json").write_text(json.dumps(result.metrics(), indent=2, sort_keys=True) + "\n",
                                              encoding="utf-8")
        for stem, fig in figures.items():
            save_figure(fig, staging / stem)
        written = []
        for path in sorted(staging.iterdir()):
            target = folder / path.name
            os.replace(path, target)
            written.append(target)
        return written
    finally:
        shutil.rmtree(staging, ignore_errors=True)
