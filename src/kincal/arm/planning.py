"""Plan a calibration campaign: which poses to measure, and how good the result will be.

:func:`plan_campaign` is the computation behind ``kincal plan``:

1. **Candidates**: a pool of valid configurations from the simulator's sampler
   (:func:`kincal.simulation.configurations.random_configurations`, procedure (III.3)) and, from
   an independent stream, the validation poses at which the error is predicted.
2. **Information**: the identification Jacobian (III.7) of the chosen groups at each candidate,
   whitened by the tracker noise there, reduced to the identifiable subspace
   (:func:`kincal.analysis.observability.reduction`).
3. **Selection**: :func:`kincal.analysis.observability.select_from_blocks` (greedy, then DETMAX
   exchange) maximises the I-optimal index ``V`` with the validation poses' information, ``1 / V``
   being exactly the predicted validation error.
4. **Prediction**: the noise floor (:func:`kincal.analysis.metrics.noise_floor`, first order) of
   the planned poses, of ``n_random`` random sets of the same count, and their curves against the
   number of poses (``tests/test_planning.py`` checks it against simulated calibrations).
5. **Order**: nearest-neighbour by the largest joint move, from the pose nearest to zero (the
   moves themselves are not collision-checked).

Units: mm and rad inside; degrees in the files.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from kincal.analysis import observability
from kincal.calibration.selection import parse_groups, priority_tiers, select_parameters
from kincal.model.compliance import actual_joints
from kincal.errors import InputError
from kincal.io.json import read_toml
from kincal.analysis.metrics import noise_floor
from kincal.model.error_model import CalibrationModel
from kincal.model.robot import Robot
from kincal.formats.robots import load_robot
from kincal.simulation.configurations import (
    Workcell,
    coverage_region,
    default_workcell,
    random_configurations,
)
from kincal.simulation.campaign import spawn_streams
from kincal.simulation.noise import parse_noise
from kincal.units import DEG


#: Child random streams of a plan, in spawn order.
STREAMS = ("candidates", "validation", "selection", "random_sets")


class PlanError(InputError):
    """A plan cannot be made as asked (bad settings, too few poses for the parameters)."""


#: The keys of a workcell file (those of ``Workcell.describe()``): Workcell field, unit suffix stripped.
_WORKCELL_KEYS = {key: key.removesuffix("_mm").removesuffix("_deg") for key in (
    "tracker_position_mm", "floor_z_mm", "keepout_radius_mm", "keepout_top_mm", "link_radius_mm", "tool_radius_mm",
    "acceptance_angle_deg", "clearance_mm", "line_of_sight")}


def read_workcell(path, robot) -> tuple[Workcell, str]:
    """Read a workcell file (TOML) and its coverage region.

    Keys (all optional; missing ones take :func:`~kincal.simulation.configurations.default_workcell`'s
    value for the robot) are those of ``Workcell.describe()``: ``tracker_position_mm``
    (3 numbers, world frame), ``floor_z_mm``, ``keepout_radius_mm``, ``keepout_top_mm``,
    ``link_radius_mm``, ``tool_radius_mm``, ``acceptance_angle_deg``, ``clearance_mm``,
    ``line_of_sight`` (true/false), and ``coverage`` (``"large"``, ``"small"``, ``"full"``).

    Returns
    -------
    workcell : Workcell
    coverage : str

    Raises
    ------
    PlanError
        Unreadable file, unknown key, wrong type; the message names the file and key.
    """
    path = Path(path)
    where = f"workcell file {str(path)!r}"
    try:
        data = read_toml(path, "workcell file")
    except FileNotFoundError:
        raise PlanError(f"cannot read {where}: no such file") from None
    except InputError as exc:  # a special file, too big or too deep, not UTF-8
        raise PlanError(str(exc)) from None
    except tomllib.TOMLDecodeError as exc:
        raise PlanError(f"{where} is not valid TOML: {exc}") from None
    unknown = set(data) - set(_WORKCELL_KEYS) - {"coverage"}
    if unknown:
        raise PlanError(f"{where}: unknown key(s) {sorted(unknown)} (allowed: {sorted([*_WORKCELL_KEYS, 'coverage'])})")
    changes = {}
    for key, value in ((key, data[key]) for key in _WORKCELL_KEYS if key in data):
        if key == "line_of_sight":
            if not isinstance(value, bool):
                raise PlanError(f"{where}: {key} must be true or false, got {value!r}")
            changes[key] = value
        elif key == "tracker_position_mm":
            if not (isinstance(value, list) and len(value) == 3 and all(
                    isinstance(v, (int, float)) and not isinstance(v, bool) for v in value)):
                raise PlanError(f"{where}: {key} must be a list of 3 numbers [mm], got {value!r}")
            changes["tracker_position"] = [float(v) for v in value]
        else:
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                raise PlanError(f"{where}: {key} must be a finite number, got {value!r}")
            changes[_WORKCELL_KEYS[key]] = float(value) * (DEG if key.endswith("_deg") else 1.0)
    coverage = data.get("coverage", "large")
    try:
        coverage_region(robot, coverage)
        workcell = default_workcell(robot, **changes)
    except ValueError as exc:
        raise PlanError(f"{where}: {exc}") from None
    return workcell, coverage


def whitened_jacobian(robot, joints, *, identify, noise, workcell: Workcell) -> tuple[np.ndarray, tuple]:
    """Identification Jacobian divided by the tracker's noise σ per pose and axis.

    Parameters
    ----------
    robot : Robot
    joints : array_like, shape (M, n)
        [rad, mm].
    identify : sequence of str
        Groups of :class:`~kincal.model.error_model.CalibrationModel`.
    noise : NoiseModel
        Its ``std`` at the nominal SMR positions (tracker at ``workcell.tracker_position``).
    workcell : Workcell

    Returns
    -------
    jacobian : ndarray, shape (M, 3, p)
        ``J_k / σ_k`` [1/rad, 1/mm]: rows in units of the noise.
    names : tuple of str
    """
    # a compliant arm: the rigid model at the joints it reaches (as the calibration sees it)
    model = CalibrationModel(robot.replace(compliance={}), actual_joints(robot, joints), identify=identify)
    sigma = noise.std(model.nominal_positions, workcell.tracker_position)  # (M, 3) [mm]
    if not np.all(np.isfinite(sigma)) or np.any(sigma <= 0):
        raise PlanError(f"noise {noise.spec}: the prediction needs a finite, positive standard deviation")
    return model.jacobian() / sigma[..., None], model.names


def predicted_error(robot, joints, validation_joints, *, identify=("dh", "smr", "base"), noise="gaussian:0.01",
                    workcell: Workcell | None = None) -> dict:
    """Predicted validation error after calibration from measurements at ``joints``.

    The noise floor (:func:`kincal.analysis.metrics.noise_floor`) with the whitened Jacobian
    (so per-pose tracker noise is accounted for): ``rms_vs_truth`` against the true
    positions at ``validation_joints``, ``rms_vs_measured`` against measured ones.

    Returns
    -------
    dict
        ``rms_vs_truth_mm``, ``rms_vs_measured_mm``; both ``inf`` when the poses cannot
        identify every direction the validation poses see.
    """
    robot = load_robot(robot)
    noise = parse_noise(noise)
    workcell = workcell or default_workcell(robot)
    groups = parse_groups(identify)
    Jw, _ = whitened_jacobian(robot, joints, identify=groups, noise=noise, workcell=workcell)
    model_v = CalibrationModel(robot, validation_joints, identify=groups)
    Jv = model_v.jacobian()
    sigma_v = noise.std(model_v.nominal_positions, workcell.tracker_position)
    reference = observability.reduction(Jw, rtol=1e-9)
    pool_rank = observability.reduction(np.concatenate([Jw, Jv / sigma_v[..., None]]), rtol=1e-9).rank
    if reference.rank < pool_rank:
        return {"rms_vs_truth_mm": math.inf, "rms_vs_measured_mm": math.inf}
    floor = noise_floor(Jw, Jv, np.eye(3))["rms_vs_truth"]
    return {"rms_vs_truth_mm": floor,
            "rms_vs_measured_mm": math.sqrt(floor**2 + float(np.mean(np.sum(sigma_v**2, axis=1))))}


def _floors(blocks, sets, G) -> np.ndarray:
    """Predicted floors sqrt(trace(G F⁻¹)) of pose sets (S, N) of reduced blocks (M, 3, L), batched."""
    A = blocks[sets]  # (S, N, 3, L)
    F = np.einsum("snia,snib->sab", A, A)
    out = np.full(F.shape[0], np.inf)
    lam = np.linalg.eigvalsh(F)
    ok = lam[:, 0] > 1e-9 * lam[:, -1]
    if ok.any():
        out[ok] = np.sqrt(np.einsum("sii->s", np.linalg.solve(F[ok], np.broadcast_to(G, F[ok].shape))))
    return out


@dataclass(eq=False)
class CampaignPlan:
    """Result of :func:`plan_campaign`.

    Attributes
    ----------
    robot : Robot
    joints : ndarray, shape (N, n)
        Planned measurement poses, in measuring order [rad, mm].
    validation_joints : ndarray, shape (Mv, n)
        Validation poses (measure them too) [rad, mm].
    predicted : dict
        ``rms_vs_truth_mm`` (the noise floor at the validation poses) and ``rms_vs_measured_mm``.
    random : dict
        Floors of ``n_random`` random N-pose sets from the same pool: ``median_mm``, ``mean_mm``
        (of the sets that identify everything), ``p10_mm``, ``p90_mm``, ``deficient`` (the others).
    curve : list of dict
        ``n_poses``, ``planned_mm`` (the first poses of one greedy selection), ``random_median_mm``,
        ``random_p10_mm``, ``random_p90_mm``.
    parameters : dict
        ``identified`` and ``fixed`` parameter names (the selection ``kincal calibrate`` makes).
    joint_travel : float
        Sum over the tour of the largest joint move between consecutive poses [rad].
    workcell : Workcell
    settings : dict
    """

    robot: Robot
    joints: np.ndarray
    validation_joints: np.ndarray
    predicted: dict
    random: dict
    curve: list
    parameters: dict
    joint_travel: float
    workcell: Workcell
    settings: dict = field(default_factory=dict)

    def summary(self) -> dict:
        """JSON-ready plan (no arrays)."""
        return {
            "robot": self.robot.name,
            "n_poses": int(self.joints.shape[0]),
            "n_validation": int(self.validation_joints.shape[0]),
            "predicted_validation_error_mm": self.predicted,
            "random_poses_same_count_mm": self.random,
            "improvement_over_random_median": (self.random["median_mm"] / self.predicted["rms_vs_truth_mm"]
                                               if math.isfinite(self.random["median_mm"]) else math.inf),
            "curve": self.curve,
            "parameters": self.parameters,
            "joint_travel_deg": self.joint_travel / DEG,
            "workcell": self.workcell.describe(),
            "settings": self.settings,
        }


def order_poses(joints) -> np.ndarray:
    """Nearest-neighbour measuring order of poses (N, n): returns the permutation (N,).

    Distance between poses: the largest joint difference (joints move together, so the
    slowest joint sets the time); start at the pose nearest to the zero configuration.
    """
    q = np.asarray(joints, dtype=float)
    n = q.shape[0]
    if n == 0:
        return np.zeros(0, dtype=int)
    distance = np.abs(q[:, None, :] - q[None, :, :]).max(axis=-1)  # (N, N)
    visited = np.zeros(n, bool)
    order = [int(np.argmin(np.abs(q).max(axis=1)))]
    visited[order[0]] = True
    for _ in range(n - 1):
        row = np.where(visited, np.inf, distance[order[-1]])
        order.append(int(np.argmin(row)))
        visited[order[-1]] = True
    return np.array(order)


def _default_counts(n: int, n_min: int, n_pool: int) -> list[int]:
    top = min(n_pool, max(2 * n, n_min + 10))
    counts = np.unique(np.round(np.geomspace(n_min, top, 10)).astype(int))
    return sorted(set(int(c) for c in counts) | {int(n)})


def plan_campaign(robot, n: int, *, rng, workcell: Workcell | None = None, coverage="large",
                  identify=("dh", "smr", "base"), noise="gaussian:0.01", n_candidates: int = 2000,
                  n_validation: int = 100, n_random: int = 20, counts=None, method: str = "exchange") -> CampaignPlan:
    """Propose ``n`` measurement poses and predict the calibration error (module notes).

    Parameters
    ----------
    robot : Robot or str
        The nominal arm; its base frame places it in the workcell's world frame.
    n : int
        Number of poses to measure.
    rng : numpy.random.Generator or int
        An int is a seed (recorded).  Child streams: candidates, validation poses,
        selection ties, random sets.
    workcell : Workcell, optional
        Default :func:`~kincal.simulation.configurations.default_workcell`.
    coverage : str or Coverage
        Workspace region of the SMR (default ``"large"``).
    identify : str or sequence
        Groups that will be calibrated (as ``kincal calibrate --identify``).
    noise : str or NoiseModel
        Assumed tracker noise (``gaussian:0.01``, ``tracker:A:B`` ...).
    n_candidates, n_validation : int
        Pool size and number of validation poses.
    n_random : int
        Random N-pose sets the plan is compared with (and per point of the curve).
    counts : sequence of int, optional
        Pose counts of the curve (default: ten counts from the smallest that can
        identify everything to about 2 N, and N).
    method : {"greedy", "exchange"}
        Of the selector.

    Returns
    -------
    CampaignPlan

    Raises
    ------
    PlanError
        ``n`` too small to identify the parameters, or larger than the pool.
    kincal.simulation.configurations.ConfigurationError
        Too few valid configurations in the workcell.
    """
    robot = load_robot(robot)
    groups = parse_groups(identify)
    noise_model = parse_noise(noise)
    streams, seed = spawn_streams(rng, STREAMS)
    n = int(n)
    workcell = workcell or default_workcell(robot)
    coverage = coverage_region(robot, coverage)
    if n_candidates < n:
        raise PlanError(f"the candidate pool ({n_candidates}) must be at least the number of poses ({n})")
    pool = random_configurations(robot, n_candidates, streams["candidates"], workcell=workcell, coverage=coverage)
    validation = random_configurations(robot, n_validation, streams["validation"], workcell=workcell,
                                       coverage=coverage)
    Jw, names = whitened_jacobian(robot, pool, identify=groups, noise=noise_model, workcell=workcell)
    red = observability.reduction(Jw, names)
    blocks = red.apply(Jw)
    Jv = CalibrationModel(robot, validation, identify=groups).jacobian()
    Av = red.apply(Jv)  # validation blocks in the pool's reduced coordinates [mm per scaled unit]
    G = np.einsum("kia,kib->ab", Av, Av) / Av.shape[0]
    n_min = math.ceil(red.rank / 3)
    if n < n_min:
        raise PlanError(f"{n} poses give {3 * n} equations for {red.rank} identifiable parameter directions of "
                        f"{', '.join(groups)}: plan at least {n_min} poses (three to five times more is usual)")
    chosen = observability.select_from_blocks(blocks, n, index="V", method=method, rng=streams["selection"],
                                              reduction_=red, G=G).indices
    order = order_poses(pool[chosen])
    joints = pool[chosen][order]
    predicted = predicted_error(robot, joints, validation, identify=groups, noise=noise_model, workcell=workcell)
    def random_floors(count):  # floors of n_random random sets of ``count`` poses: median, p10, p90 [mm]
        sets = np.stack([streams["random_sets"].choice(n_candidates, count, replace=False) for _ in range(n_random)])
        floors = _floors(blocks, sets, G)
        return floors, {"median_mm": float(np.median(floors)), "p10_mm": float(np.percentile(floors, 10)),
                        "p90_mm": float(np.percentile(floors, 90))}

    floors, spread = random_floors(n)
    finite = floors[np.isfinite(floors)]
    random = {"n_sets": int(n_random), "median_mm": spread["median_mm"],
              "mean_mm": float(finite.mean()) if finite.size else math.inf, "p10_mm": spread["p10_mm"],
              "p90_mm": spread["p90_mm"], "deficient": int(np.sum(~np.isfinite(floors)))}
    # The curve: one greedy run to the largest count gives every smaller count as a prefix.
    counts = counts if counts is not None else _default_counts(n, n_min, n_candidates)
    counts = sorted({int(c) for c in counts})
    if counts[0] < n_min or counts[-1] > n_candidates:
        raise PlanError(f"curve counts must lie in {n_min}..{n_candidates}, got {counts[0]}..{counts[-1]}")
    greedy = observability.select_from_blocks(blocks, counts[-1], index="V", method="greedy",
                                              rng=streams["selection"], reduction_=red, G=G).indices
    curve = [{"n_poses": count, "planned_mm": float(_floors(blocks, greedy[None, :count], G)[0]),
              **{f"random_{k}": v for k, v in random_floors(count)[1].items()}} for count in counts]
    planned_model = CalibrationModel(robot, joints, identify=groups)
    selection = select_parameters(planned_model.jacobian(), names, tiers=priority_tiers(planned_model))
    steps = np.abs(np.diff(joints, axis=0)).max(axis=1) if n > 1 else np.zeros(0)
    settings = {"seed": seed, "n_candidates": int(n_candidates), "n_validation": int(n_validation),
                "identify": list(groups), "noise": noise_model.spec, "coverage": coverage.describe(),
                "selection": f"kincal.analysis.observability.select_from_blocks, index V (predicted validation error), {method}",
                "prediction": "kincal.analysis.metrics.noise_floor (first order, efficient estimator), whitened by the noise"}
    return CampaignPlan(robot=robot, joints=joints, validation_joints=validation, predicted=predicted,
                        random=random, curve=curve,
                        parameters={"identified": list(selection.selected_names), "fixed": list(selection.fixed_names),
                                    "identifiable_directions": int(red.rank)},
                        joint_travel=float(steps.sum()), workcell=workcell, settings=settings)
